"""Metrics and the report JSON, shared by ``simulate`` and (later) ``run``.

A :class:`Recorder` is fed one observation per tick (positions, the target
position it is judged against, the yaw-rate components) and keeps only what the
report and the plots need: whole-run extremes, the final window, and a
decimated history.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .laws.geometry import TWO_PI, separation_angle_rad, wrap_pi
from .mission import Mission
from .plan import Plan
from .step import DENSE_PAIRS_MAX, YawRates

REPORT_VERSION = 1


def min_separation_m(x_m: np.ndarray, y_m: np.ndarray) -> float:
    """Closest distance between any two vehicles now."""
    n = len(x_m)
    if n < 2:
        return float("inf")
    if n <= DENSE_PAIRS_MAX:
        i, j = _pairs(n)
        return float(np.sqrt(((x_m[i] - x_m[j]) ** 2 + (y_m[i] - y_m[j]) ** 2).min()))
    from scipy.spatial import cKDTree
    dist, _ = cKDTree(np.column_stack((x_m, y_m))).query(np.column_stack((x_m, y_m)), k=2)
    return float(dist[:, 1].min())


_PAIRS: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    if n not in _PAIRS:
        _PAIRS[n] = np.triu_indices(n, 1)
    return _PAIRS[n]


def _min_separation_rows(x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """Closest distance between any two vehicles, for each row (tick) of (ticks, n) arrays."""
    ticks, n = x_m.shape
    if n < 2:
        return np.full(ticks, np.inf)
    if n <= DENSE_PAIRS_MAX:
        i, j = _pairs(n)
        return np.sqrt(((x_m[:, i] - x_m[:, j]) ** 2 + (y_m[:, i] - y_m[:, j]) ** 2).min(axis=1))
    return np.array([min_separation_m(x_m[r], y_m[r]) for r in range(ticks)])


@dataclass
class History:
    """Decimated time series for plots: arrays are (samples, vehicles) or (samples, links).

    Link series are not stored: ``arrays(plan)`` derives them from the positions for
    the links of the plan given (the final one), so that a plan changing mid-run (the
    formation engaging, a vehicle lost) still gives one column per link.
    """
    t_s: list = field(default_factory=list)
    x_m: list = field(default_factory=list)
    y_m: list = field(default_factory=list)
    target_x_m: list = field(default_factory=list)
    target_y_m: list = field(default_factory=list)
    range_m: list = field(default_factory=list)
    formation_rps: list = field(default_factory=list)
    avoidance_rps: list = field(default_factory=list)
    min_separation_m: list = field(default_factory=list)

    def arrays(self, plan: Plan) -> dict[str, np.ndarray]:
        out = {k: np.asarray(v) for k, v in self.__dict__.items()}
        x, y = out["x_m"].reshape(-1, plan.n), out["y_m"].reshape(-1, plan.n)
        tx, ty = out["target_x_m"][:, None], out["target_y_m"][:, None]
        bearing = np.arctan2(x - tx, y - ty)
        i, j = plan.link_seeker, plan.link_sought
        out["link_angle_deg"] = np.degrees(separation_angle_rad(bearing[:, i], bearing[:, j]))
        out["link_distance_m"] = np.hypot(x[:, j] - x[:, i], y[:, j] - y[:, i])
        return out


class Recorder:
    """Judges a run tick by tick, in blocks.

    ``observe`` only copies a tick into a block buffer; every ``block`` ticks the
    metrics are computed for the whole block at once, vectorised over time, so
    the per-tick cost stays a few array copies whatever is measured.
    """

    def __init__(self, mission: Mission, plan: Plan, record_every: int = 1, block: int = 256):
        self.mission, self.plan = mission, plan
        self.window_start_s = mission.duration_s - mission.window_s
        self.record_every = max(1, record_every)
        self.ticks = 0
        self.history = History()
        tol = mission.tolerances
        self._tol_range, self._tol_angle, self._tol_dist = tol.range_m, np.radians(tol.angle_deg), tol.distance_m
        n = plan.n
        # keep a block of pairwise distances within ~4 M floats for the dense closest-pair search
        self._block = max(8, min(block, 4_000_000 // max(n * (n - 1) // 2, 1)))
        self._t = np.zeros(self._block)
        self._x, self._y, self._psi = (np.zeros((self._block, n)) for _ in range(3))
        self._tx, self._ty = np.zeros(self._block), np.zeros(self._block)
        self._sat = np.zeros((self._block, n), dtype=bool)
        self._fill = 0
        self._win_range: list[np.ndarray] = []
        self._win_angle: list[np.ndarray] = []
        self._win_dist: list[np.ndarray] = []
        self._win_rel: list[list[np.ndarray]] = []
        self._min_sep = float("inf")
        self._min_sep_t = 0.0
        self._last_bad_t: float | None = None
        self._ever_ok = False
        self._last_ok = False
        self._saturated = np.zeros(n)
        self.engaged_at_s: float | None = None
        self._configure(plan)

    def _configure(self, plan: Plan) -> None:
        self.plan = plan
        checks = [l.check for l in plan.links]
        self._angle_idx = np.array([k for k, c in enumerate(checks) if c == "angle"], dtype=np.intp)
        self._dist_idx = np.array([k for k, c in enumerate(checks) if c == "distance"], dtype=np.intp)
        self._intended_angle = np.radians([plan.links[k].intended_angle_deg for k in self._angle_idx])
        self._intended_dist = np.array([plan.links[k].intended_distance_m for k in self._dist_idx])
        self._win_rel = [[] for _ in plan.balanced]

    def set_plan(self, plan: Plan, engaged_at_s: float | None = None) -> None:
        """Judge links as ``plan`` orders them from now on (it changes when the formation engages)."""
        self._flush()
        self.engaged_at_s = engaged_at_s
        self._win_angle, self._win_dist = [], []
        self._configure(plan)

    def observe(self, t_s: float, x_m: np.ndarray, y_m: np.ndarray, heading_rad: np.ndarray,
                target_x_m: float, target_y_m: float, rates: YawRates,
                saturated: np.ndarray) -> None:
        """One tick: positions, the target position they are judged against, yaw rates."""
        k = self._fill
        self._t[k] = t_s
        self._x[k], self._y[k], self._psi[k] = x_m, y_m, heading_rad
        self._tx[k], self._ty[k] = target_x_m, target_y_m
        self._sat[k] = saturated
        if self.ticks % self.record_every == 0:  # history rows: a few per second
            self.history.formation_rps.append(rates.formation_rps.copy())
            self.history.avoidance_rps.append(rates.avoidance_rps.copy())
        self.ticks += 1
        self._fill += 1
        if self._fill == self._block:
            self._flush()

    def _flush(self) -> None:
        """Metrics of the buffered ticks, all at once."""
        m = self._fill
        if m == 0:
            return
        plan = self.plan
        t, x, y = self._t[:m], self._x[:m], self._y[:m]
        dx, dy = x - self._tx[:m, None], y - self._ty[:m, None]
        rng = np.hypot(dx, dy)
        act = plan.active
        # a lost vehicle's last report is not where it is: it is judged by nothing
        range_err = np.where(act, np.abs(rng - plan.orbit_m), np.nan)
        bearing = np.arctan2(dx, dy)
        i, j = plan.link_seeker, plan.link_sought
        angle = separation_angle_rad(bearing[:, i], bearing[:, j])
        dist = np.hypot(x[:, j] - x[:, i], y[:, j] - y[:, i])
        sep = _min_separation_rows(x, y) if act.all() else _min_separation_rows(x[:, act], y[:, act])
        k = int(np.argmin(sep))
        if sep[k] < self._min_sep:
            self._min_sep, self._min_sep_t = float(sep[k]), float(t[k])
        self._saturated += self._sat[:m].sum(axis=0)

        ok = np.where(act, range_err, 0.0).max(axis=1) <= self._tol_range
        if plan.links and self.engaged_at_s is None:
            ok[:] = False  # a formation not yet engaged is not settled
        if len(self._angle_idx):
            ok &= np.abs(wrap_pi(angle[:, self._angle_idx] - self._intended_angle)).max(axis=1) <= self._tol_angle
        if len(self._dist_idx):
            ok &= np.abs(dist[:, self._dist_idx] - self._intended_dist).max(axis=1) <= self._tol_dist
        for chk in plan.balanced:
            b = np.sort(bearing[:, chk.members] % TWO_PI, axis=1)
            gaps = np.diff(np.concatenate((b, b[:, :1] + TWO_PI), axis=1), axis=1)
            ok &= np.abs(gaps - TWO_PI / len(chk.members)).max(axis=1) <= self._tol_angle
        bad = np.nonzero(~ok)[0]
        if len(bad):
            self._last_bad_t = float(t[bad[-1]])
        self._ever_ok |= bool(ok.any())
        self._last_ok = bool(ok[-1])

        win = t >= self.window_start_s - 1e-9
        if win.any():
            self._win_range.append(range_err[win])
            self._win_angle.append(angle[win])
            self._win_dist.append(dist[win])
            for c, chk in enumerate(plan.balanced):
                rel = (bearing[win][:, chk.members] - bearing[win][:, chk.members[:1]]) % TWO_PI
                self._win_rel[c].append(rel)
        first = self.ticks - m  # tick number of the block's first row
        rows = np.nonzero((np.arange(first, first + m) % self.record_every) == 0)[0]
        h = self.history
        h.t_s.extend(t[rows].tolist())
        h.x_m.extend(x[rows].copy())
        h.y_m.extend(y[rows].copy())
        h.target_x_m.extend(self._tx[rows].tolist())
        h.target_y_m.extend(self._ty[rows].tolist())
        h.range_m.extend(rng[rows])
        h.min_separation_m.extend(sep[rows].tolist())
        self._final = (float(t[-1]), x[-1].copy(), y[-1].copy(), self._psi[m - 1].copy(),
                       float(self._tx[m - 1]), float(self._ty[m - 1]), rng[-1].copy(), bearing[-1].copy())
        self._fill = 0

    def settle_time_s(self) -> float | None:
        self._flush()
        if not self._ever_ok or not self._last_ok:
            return None
        if self._last_bad_t is None:
            return 0.0
        return self._last_bad_t + self.mission.step_s

    def report(self, mode: str, extra: dict | None = None) -> dict:
        self._flush()
        m, plan = self.mission, self.plan
        if self.ticks == 0:
            raise RuntimeError("no tick was observed")
        t_s, x, y, psi, tx, ty, rng, bearing = self._final
        win_range = np.concatenate(self._win_range) if self._win_range else np.zeros((1, plan.n))
        win_angle = np.concatenate(self._win_angle) if self._win_angle else np.zeros((1, len(plan.links)))
        win_dist = np.concatenate(self._win_dist) if self._win_dist else np.zeros((1, len(plan.links)))
        links = []
        for k, link in enumerate(plan.links):
            links.append({
                "from": link.seeker_id, "to": link.sought_id, "layer": link.layer, "law": link.law,
                "angle_deg": circular_stats_deg(win_angle[:, k]),
                "distance_m": _stats(win_dist[:, k]),
                "intended_angle_deg": _round(link.intended_angle_deg),
                "intended_distance_m": _round(link.intended_distance_m),
                "check": link.check,
            })
        layers = []
        for k, chk in enumerate(plan.balanced):
            rel = np.concatenate(self._win_rel[k]) if self._win_rel[k] else np.zeros((1, len(chk.members)))
            mean_rel = np.angle(np.mean(np.exp(1j * rel), axis=0)) % TWO_PI  # the mean shape
            order = np.argsort(mean_rel)
            gaps = np.diff(np.append(mean_rel[order], TWO_PI))
            layers.append({"name": chk.layer, "members": [plan.ids[m] for m in chk.members[order]],
                           "gaps_deg": [_round(np.degrees(g)) for g in gaps],
                           "gap_error_deg": _round(np.degrees(np.abs(gaps - TWO_PI / len(gaps)).max()))})
        report = {
            "version": REPORT_VERSION,
            "mission": m.name,
            "mode": mode,
            "duration_s": round(t_s + m.step_s, 6),
            "window_s": m.window_s,
            "vehicles": [{"id": v.id, "orbit_m": v.orbit_m, "airspeed_mps": v.airspeed_mps}
                         for v in m.vehicles],
            # None for a vehicle lost before the final window
            "range_error_m": {str(vid): {"max": _nan_stat(np.nanmax, win_range[:, k]),
                                         "mean": _nan_stat(np.nanmean, win_range[:, k])}
                              for k, vid in enumerate(plan.ids)},
            "links": links,
            "balanced_layers": layers,
            "engaged_at_s": _round(self.engaged_at_s),
            "min_separation_m": _round(self._min_sep),
            "min_separation_t_s": _round(self._min_sep_t),
            "settle_time_s": _round(self.settle_time_s()),
            "saturated_share": {str(vid): _round(self._saturated[k] / max(self.ticks, 1))
                                for k, vid in enumerate(plan.ids)},
            "pursuit_order": {name: list(order) for name, order in plan.layer_orders.items()},
            "final": {
                "target": {"x_m": _round(tx), "y_m": _round(ty)},
                "vehicles": [{"id": vid, "x_m": _round(x[k]), "y_m": _round(y[k]),
                              "heading_deg": _round(np.degrees(psi[k]) % 360.0),
                              "range_m": _round(rng[k]),
                              "bearing_deg": _round(np.degrees(bearing[k]) % 360.0)}
                             for k, vid in enumerate(plan.ids)],
            },
        }
        if extra:
            report.update(extra)
        return report


def circular_stats_deg(angle_rad: np.ndarray) -> dict:
    """Mean, min, max of angles near each other, each reported in [0, 360).

    Taken around the circular mean, so a set-point of 0 deg (a radial line) does
    not average 359 and 1 into 180.
    """
    centre = float(np.angle(np.mean(np.exp(1j * angle_rad))))
    rel = wrap_pi(angle_rad - centre)
    as_deg = lambda a: _round(np.degrees(a) % 360.0)
    return {"mean": as_deg(centre + rel.mean()), "min": as_deg(centre + rel.min()),
            "max": as_deg(centre + rel.max())}


def _stats(values: np.ndarray) -> dict:
    return {"mean": _round(values.mean()), "min": _round(values.min()), "max": _round(values.max())}


def _nan_stat(f, values: np.ndarray):
    finite = values[np.isfinite(values)]
    return _round(f(finite)) if len(finite) else None


def _round(value, digits: int = 4):
    if value is None:
        return None
    value = float(value)
    return round(value, digits) if np.isfinite(value) else None


def formation_problems(report: dict, mission: Mission) -> list[str]:
    """What keeps a report's final window from the mission's intended geometry.

    Empty when, over the final window, every range error, every link's mean angle
    or distance and every balanced layer's mean gaps are within the mission's
    tolerances. Means, because a moving target makes the geometry ripple around
    its set-points with the orbit period (CONVENTIONS.md trap 5).
    """
    tol = mission.tolerances
    problems = []
    for vid, err in report["range_error_m"].items():
        if err["max"] is not None and err["max"] > tol.range_m:
            problems.append(f"vehicle {vid}: range error up to {err['max']:.2f} m > {tol.range_m:g} m")
    for link in report["links"]:
        name = f"link {link['from']}->{link['to']} ({link['layer']})"
        if link["check"] == "angle":
            off = abs((link["angle_deg"]["mean"] - link["intended_angle_deg"] + 180.0) % 360.0 - 180.0)
            if off > tol.angle_deg:
                problems.append(f"{name}: angle {link['angle_deg']['mean']:.1f} deg, intended "
                                f"{link['intended_angle_deg']:.1f} deg")
        elif link["check"] == "distance":
            off = abs(link["distance_m"]["mean"] - link["intended_distance_m"])
            if off > tol.distance_m:
                problems.append(f"{name}: distance {link['distance_m']['mean']:.2f} m, intended "
                                f"{link['intended_distance_m']:.2f} m")
    for layer in report["balanced_layers"]:
        if layer["gap_error_deg"] > tol.angle_deg:
            problems.append(f"layer {layer['name']}: mean gaps {layer['gaps_deg']} deg, off "
                            f"360/{len(layer['members'])} by {layer['gap_error_deg']:.1f} deg")
    return problems


def write_report(report: dict, path: str | Path) -> None:
    """Write atomically: a failed run never leaves half a report."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(report, indent=2) + "\n")
    tmp.replace(path)
