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

from .laws.geometry import TWO_PI, compass_bearing_rad, wrap_pi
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
        d2 = (x_m[:, None] - x_m[None, :]) ** 2 + (y_m[:, None] - y_m[None, :]) ** 2
        np.fill_diagonal(d2, np.inf)
        return float(np.sqrt(d2.min()))
    from scipy.spatial import cKDTree
    dist, _ = cKDTree(np.column_stack((x_m, y_m))).query(np.column_stack((x_m, y_m)), k=2)
    return float(dist[:, 1].min())


@dataclass
class History:
    """Decimated time series for plots: arrays are (samples, vehicles) or (samples, links)."""
    t_s: list = field(default_factory=list)
    x_m: list = field(default_factory=list)
    y_m: list = field(default_factory=list)
    target_x_m: list = field(default_factory=list)
    target_y_m: list = field(default_factory=list)
    range_m: list = field(default_factory=list)
    link_angle_deg: list = field(default_factory=list)
    link_distance_m: list = field(default_factory=list)
    formation_rps: list = field(default_factory=list)
    avoidance_rps: list = field(default_factory=list)
    min_separation_m: list = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.__dict__.items()}


class Recorder:
    def __init__(self, mission: Mission, plan: Plan, record_every: int = 1):
        self.mission, self.plan = mission, plan
        self.window_start_s = mission.duration_s - mission.window_s
        self.record_every = max(1, record_every)
        self.ticks = 0
        self.history = History()
        tol = mission.tolerances
        self._tol_range, self._tol_angle, self._tol_dist = tol.range_m, np.radians(tol.angle_deg), tol.distance_m
        self.engaged_at_s: float | None = None
        self.set_plan(plan)
        self._win_range: list[np.ndarray] = []
        self._win_angle: list[np.ndarray] = []
        self._win_dist: list[np.ndarray] = []
        # balanced layers: members' bearings relative to the layer's first member
        self._win_rel: list[list[np.ndarray]] = [[] for _ in plan.balanced]
        self._min_sep = float("inf")
        self._min_sep_t = 0.0
        self._last_bad_t: float | None = None
        self._ever_ok = False
        self._saturated = np.zeros(plan.n)
        self._last = None

    def set_plan(self, plan: Plan, engaged_at_s: float | None = None) -> None:
        """Judge links as ``plan`` orders them (it changes when the formation engages)."""
        self.plan = plan
        self.engaged_at_s = engaged_at_s
        checks = [l.check for l in plan.links]
        self._angle_links = np.array([c == "angle" for c in checks], dtype=bool)
        self._dist_links = np.array([c == "distance" for c in checks], dtype=bool)
        self._intended_angle = np.radians([l.intended_angle_deg or 0.0 for l in plan.links])
        self._intended_dist = np.array([l.intended_distance_m or 0.0 for l in plan.links])

    def observe(self, t_s: float, x_m: np.ndarray, y_m: np.ndarray, heading_rad: np.ndarray,
                target_x_m: float, target_y_m: float, rates: YawRates,
                saturated: np.ndarray) -> None:
        plan = self.plan
        rng = np.hypot(x_m - target_x_m, y_m - target_y_m)
        range_err = np.abs(rng - plan.orbit_m)
        bearing = compass_bearing_rad(target_x_m, target_y_m, x_m, y_m)
        i, j = plan.link_seeker, plan.link_sought
        angle = (bearing[j] - bearing[i]) % TWO_PI
        dist = np.hypot(x_m[j] - x_m[i], y_m[j] - y_m[i])
        sep = min_separation_m(x_m, y_m)
        if sep < self._min_sep:
            self._min_sep, self._min_sep_t = sep, t_s
        self._saturated += saturated

        ok = bool(range_err.max() <= self._tol_range) and (self.engaged_at_s is not None or not plan.links)
        if ok and self._angle_links.any():
            ok = bool(np.all(np.abs(wrap_pi(angle - self._intended_angle))[self._angle_links] <= self._tol_angle))
        if ok and self._dist_links.any():
            ok = bool(np.all(np.abs(dist - self._intended_dist)[self._dist_links] <= self._tol_dist))
        if ok:
            for chk in plan.balanced:
                if balanced_gap_error_rad(bearing[chk.members]) > self._tol_angle:
                    ok = False
                    break
        if not ok:
            self._last_bad_t = t_s
        self._ever_ok |= ok
        self._last_ok = ok

        if t_s >= self.window_start_s - 1e-9:
            self._win_range.append(range_err)
            self._win_angle.append(angle)
            self._win_dist.append(dist)
            for k, chk in enumerate(plan.balanced):
                self._win_rel[k].append((bearing[chk.members] - bearing[chk.members[0]]) % TWO_PI)
        if self.ticks % self.record_every == 0:
            h = self.history
            h.t_s.append(t_s)
            h.x_m.append(x_m.copy())
            h.y_m.append(y_m.copy())
            h.target_x_m.append(target_x_m)
            h.target_y_m.append(target_y_m)
            h.range_m.append(rng)
            h.link_angle_deg.append(np.degrees(angle))
            h.link_distance_m.append(dist)
            h.formation_rps.append(rates.formation_rps.copy())
            h.avoidance_rps.append(rates.avoidance_rps.copy())
            h.min_separation_m.append(sep)
        self.ticks += 1
        self._last = (t_s, x_m.copy(), y_m.copy(), heading_rad.copy(), target_x_m, target_y_m, rng, bearing)

    def settle_time_s(self) -> float | None:
        if not self._ever_ok or not self._last_ok:
            return None
        if self._last_bad_t is None:
            return 0.0
        return self._last_bad_t + self.mission.step_s

    def report(self, mode: str, extra: dict | None = None) -> dict:
        m, plan = self.mission, self.plan
        if self._last is None:
            raise RuntimeError("no tick was observed")
        t_s, x, y, psi, tx, ty, rng, bearing = self._last
        win_range = np.array(self._win_range) if self._win_range else np.zeros((1, plan.n))
        win_angle = np.array(self._win_angle) if self._win_angle else np.zeros((1, len(plan.links)))
        win_dist = np.array(self._win_dist) if self._win_dist else np.zeros((1, len(plan.links)))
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
            rel = np.array(self._win_rel[k]) if self._win_rel[k] else np.zeros((1, len(chk.members)))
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
            "range_error_m": {str(vid): {"max": _round(win_range[:, k].max()),
                                         "mean": _round(win_range[:, k].mean())}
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


def balanced_gap_error_rad(bearing_rad: np.ndarray) -> float:
    """Largest deviation of the gaps between angular neighbours from 2 pi / n."""
    b = np.sort(bearing_rad % TWO_PI)
    gaps = np.diff(np.append(b, b[0] + TWO_PI))
    return float(np.abs(gaps - TWO_PI / len(b)).max())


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
        if err["max"] > tol.range_m:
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
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(report, indent=2) + "\n")
    tmp.replace(path)
