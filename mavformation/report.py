"""Metrics and the report JSON, shared by ``simulate`` and (later) ``run``.

A :class:`Recorder` is fed one observation per tick (positions, the target
position it is judged against, the yaw-rate components) and keeps only what the
report and the plots need: whole-run extremes, the final window, and a
decimated history. It may also be fed the target's own reports (or, offline, its
true track): the final window's ranges are then judged against those too, so a
wrong estimate cannot hide behind ranges measured from itself.
"""
from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal, SupportsFloat

import numpy as np

from .laws.geometry import TWO_PI, separation_angle_rad, wrap_pi
from .mission import Mission, Tolerances
from .plan import Plan
from .step import YawRates

REPORT_VERSION = 2  # 2: initial, range_error_vs_reports_m, target_estimate_vs_reports_m, range_verdict

# which series a report's range verdict judges (its "range_verdict")
VERDICT_ESTIMATE: Final = "estimate"
VERDICT_REPORTS: Final = "reports (tolerance + 2 noise_m)"
VERDICT_TRUTH: Final = "truth"
RangeVerdict = Literal["estimate", "reports (tolerance + 2 noise_m)", "truth"]
ReportMode = Literal["simulate", "sitl", "companion", "replay"]  # who flew it: a report's "mode"


def min_separation_m(x_m: np.ndarray, y_m: np.ndarray) -> float:
    """Closest distance between any two vehicles now."""
    return float(_min_separation_rows(np.asarray(x_m)[None, :], np.asarray(y_m)[None, :])[0])


_PAIRS: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    if n not in _PAIRS:
        _PAIRS[n] = np.triu_indices(n, 1)
    return _PAIRS[n]


# above this many vehicles a tick's closest pair comes from a k-d tree: at 250, 0.15 ms a tick
# where all 31,125 pairs took 2.3 ms (the same distances, measured); and the recorder finds it
# as each tick comes, not for a whole block at once (a 0.3 s stall every block)
SEPARATION_TREE_FROM = 64


def _min_separation_rows(x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """Closest distance between any two vehicles, for each row (tick) of (ticks, n) arrays."""
    ticks, n = x_m.shape
    if n < 2:
        return np.full(ticks, np.inf)
    if n <= SEPARATION_TREE_FROM:
        i, j = _pairs(n)
        return np.sqrt(((x_m[:, i] - x_m[:, j]) ** 2 + (y_m[:, i] - y_m[:, j]) ** 2).min(axis=1))
    return np.array([_nearest_pair_m(x_m[r], y_m[r]) for r in range(ticks)])


def warm_up(vehicles: int) -> None:
    """Import what a recorder of this many vehicles will need, before the flight: scipy's
    import takes 1-2 s, a stall no tick should meet."""
    if vehicles > SEPARATION_TREE_FROM:
        import scipy.spatial  # noqa: F401


def _nearest_pair_m(x_m: np.ndarray, y_m: np.ndarray) -> float:
    """The closest pair's distance from a k-d tree: O(n log n) where all pairs are O(n^2)."""
    from scipy.spatial import cKDTree
    xy = np.column_stack((x_m, y_m))
    dist, _ = cKDTree(xy).query(xy, k=2)
    return float(dist[:, 1].min())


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
    total_rps: list = field(default_factory=list)  # the sum (19) asked for, before the roll limit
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
        # each vehicle's own target position (the same column n times with one target)
        self._tx, self._ty = np.zeros((self._block, n)), np.zeros((self._block, n))
        self._sat = np.zeros((self._block, n), dtype=bool)
        self._sep_each_tick = n > SEPARATION_TREE_FROM
        self._sep = np.zeros(self._block)
        self._fill = 0
        # the final window's samples; judged against the target's reports at report time
        # (a report after a sample may arrive after its block was flushed). A mission with
        # phases keeps the last window_s of the phase flying, as its end is not known ahead.
        self._window = _Window(None if mission.phases else self.window_start_s, self._span_s(mission))
        self.phases: list[dict] = []  # the phases flown before this one, each judged on its own window
        self.phase_name = mission.phases[0].name if mission.phases else ""
        self._phase_from_s = 0.0
        self._tracks = [_Track(1.0 / t.measurement.rate_hz) for t in mission.all_targets]  # what each reported
        self.loitering: dict[int, float] = {}  # lost target -> when its group began to circle its last estimate
        self._reports_truth = False
        self.initial: dict | None = None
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

    def set_plan(self, plan: Plan, engaged_at_s: float | None = None) -> None:
        """Judge links as ``plan`` orders them from now on (it changes when the formation engages)."""
        self._flush()
        self.engaged_at_s = engaged_at_s
        self._window.links_changed()
        self._configure(plan)

    def observe_target_report(self, t_s: float, x_m: float, y_m: float, target: int = 0) -> None:
        """One position a target reported: ``t_s`` on this recorder's clock, x/y in the local frame."""
        tr = self._tracks[target]
        tr.t.append(float(t_s))
        tr.x.append(float(x_m))
        tr.y.append(float(y_m))

    def last_target_report(self, target: int = 0) -> tuple[float, float, float] | None:
        """(t_s, x_m, y_m) of the newest position a target reported, or None (the live map)."""
        tr = self._tracks[target]
        if not tr.t:
            return None
        return tr.t[-1], tr.x[-1], tr.y[-1]

    def observe_target_track(self, t_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, target: int = 0) -> None:
        """A target's true positions (offline, noise-free): judged like reports, named "truth"."""
        self._reports_truth = True
        tr = self._tracks[target]
        tr.t.extend(np.asarray(t_s, dtype=float).tolist())
        tr.x.extend(np.asarray(x_m, dtype=float).tolist())
        tr.y.extend(np.asarray(y_m, dtype=float).tolist())

    def loiter(self, target: int, t_s: float) -> None:
        """Target ``target`` was lost and its group circles its last estimate from ``t_s``: its
        reports no longer judge that group, and the verdict names the loss."""
        self.loitering[target] = t_s

    def set_initial(self, initial: dict) -> None:
        """The state at the first tick (see :func:`initial_state`), carried into the report."""
        self.initial = initial

    def observe(self, t_s: float, x_m: np.ndarray, y_m: np.ndarray, heading_rad: np.ndarray,
                target_x_m: float | np.ndarray, target_y_m: float | np.ndarray, rates: YawRates,
                saturated: np.ndarray) -> None:
        """One tick: positions, the target position they are judged against (each vehicle's
        own, as an array, with several targets), yaw rates."""
        k = self._fill
        self._t[k] = t_s
        self._x[k], self._y[k], self._psi[k] = x_m, y_m, heading_rad
        self._tx[k], self._ty[k] = target_x_m, target_y_m
        self._sat[k] = saturated
        if self._sep_each_tick:
            self._sep[k] = self._separation_rows(self._x[k:k + 1], self._y[k:k + 1])[0]
        if self.ticks % self.record_every == 0:  # history rows: a few per second
            self.history.formation_rps.append(rates.formation_rps.copy())
            self.history.avoidance_rps.append(rates.avoidance_rps.copy())
            self.history.total_rps.append(rates.total_rps.copy())
        self.ticks += 1
        self._fill += 1
        if self._fill == self._block:
            self._flush()

    def observe_ticks(self, t_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, heading_rad: np.ndarray,
                      target_x_m: np.ndarray, target_y_m: np.ndarray, formation_rps: np.ndarray,
                      avoidance_rps: np.ndarray, total_rps: np.ndarray, saturated: np.ndarray) -> None:
        """Many ticks at once, one per row in time order: what ``observe`` on each would keep
        (the batched simulator's feed; a call per tick per seed would cost more than the flight)."""
        done = 0
        while done < len(t_s):
            k = min(self._block - self._fill, len(t_s) - done)
            rows, buf = slice(done, done + k), slice(self._fill, self._fill + k)
            # one target for all the vehicles: the same column n times, as observe keeps it
            self._t[buf], self._tx[buf], self._ty[buf] = t_s[rows], target_x_m[rows, None], target_y_m[rows, None]
            self._x[buf], self._y[buf], self._psi[buf] = x_m[rows], y_m[rows], heading_rad[rows]
            self._sat[buf] = saturated[rows]
            if self._sep_each_tick:
                self._sep[buf] = self._separation_rows(self._x[buf], self._y[buf])
            kept = done + np.nonzero((self.ticks + np.arange(k)) % self.record_every == 0)[0]
            self.history.formation_rps.extend(formation_rps[kept])
            self.history.avoidance_rps.extend(avoidance_rps[kept])
            self.history.total_rps.extend(total_rps[kept])
            self.ticks += k
            self._fill += k
            done += k
            if self._fill == self._block:
                self._flush()

    def _flush(self) -> None:
        """Metrics of the buffered ticks, all at once."""
        m = self._fill
        if m == 0:
            return
        b = self._measure(m)
        k = int(np.argmin(b.sep))
        if b.sep[k] < self._min_sep:
            self._min_sep, self._min_sep_t = float(b.sep[k]), float(b.t[k])
        self._saturated += self._sat[:m].sum(axis=0)
        self._judge(b)
        self._keep_window(b, m)
        self._keep_history(b, m)
        self._final = (float(b.t[-1]), b.x[-1].copy(), b.y[-1].copy(), self._psi[m - 1].copy(),
                       float(self._tx[m - 1, 0]), float(self._ty[m - 1, 0]), b.rng[-1].copy(), b.bearing[-1].copy())
        self._fill = 0

    def _measure(self, m: int) -> "_Block":
        """The geometry of the first ``m`` buffered ticks, as the current plan orders the links."""
        plan = self.plan
        t, x, y = self._t[:m], self._x[:m], self._y[:m]
        dx, dy = x - self._tx[:m], y - self._ty[:m]
        rng = np.hypot(dx, dy)
        act = plan.active
        # a lost vehicle's last report is not where it is: it is judged by nothing
        range_err = np.where(act, np.abs(rng - plan.orbit_m), np.nan)
        bearing = np.arctan2(dx, dy)
        i, j = plan.link_seeker, plan.link_sought
        angle = separation_angle_rad(bearing[:, i], bearing[:, j])
        dist = np.hypot(x[:, j] - x[:, i], y[:, j] - y[:, i])
        sep = self._sep[:m].copy() if self._sep_each_tick else self._separation_rows(x, y)
        return _Block(t, x, y, rng, range_err, bearing, angle, dist, sep)

    def _separation_rows(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Each row's closest pair of active vehicles (within one altitude band, with layering)."""
        plan, act = self.plan, self.plan.active
        if plan.avoidance.vertical_separation_m is not None:  # layering: same-band pairs only
            sep = np.full(len(x), np.inf)
            for band in np.unique(plan.band[act]):
                cols = act & (plan.band == band)
                sep = np.minimum(sep, _min_separation_rows(x[:, cols], y[:, cols]))
            return sep
        return _min_separation_rows(x, y) if act.all() else _min_separation_rows(x[:, act], y[:, act])

    def _judge(self, b: "_Block") -> None:
        """Which ticks are inside every tolerance: what the settle time is read from."""
        plan = self.plan
        ok = np.where(plan.active, b.range_err, 0.0).max(axis=1) <= self._tol_range
        if plan.links and self.engaged_at_s is None:
            ok[:] = False  # a formation not yet engaged is not settled
        if len(self._angle_idx):
            ok &= np.abs(wrap_pi(b.angle[:, self._angle_idx] - self._intended_angle)).max(axis=1) <= self._tol_angle
        if len(self._dist_idx):
            ok &= np.abs(b.dist[:, self._dist_idx] - self._intended_dist).max(axis=1) <= self._tol_dist
        for chk in plan.balanced:
            bb = np.sort(b.bearing[:, chk.members] % TWO_PI, axis=1)
            gaps = np.diff(np.concatenate((bb, bb[:, :1] + TWO_PI), axis=1), axis=1)
            ok &= np.abs(gaps - TWO_PI / len(chk.members)).max(axis=1) <= self._tol_angle
        bad = np.nonzero(~ok)[0]
        if len(bad):
            self._last_bad_t = float(b.t[bad[-1]])
        self._ever_ok |= bool(ok.any())
        self._last_ok = bool(ok[-1])

    def _keep_window(self, b: "_Block", m: int) -> None:
        """The block's ticks inside the final window, kept for the report's statistics."""
        win = self._window.takes(b.t)
        if not win.any():
            return
        self._window.add({
            "t": b.t[win].copy(), "range": b.range_err[win], "angle": b.angle[win], "dist": b.dist[win],
            "x": b.x[win].copy(), "y": b.y[win].copy(),
            "tx": self._tx[:m][win], "ty": self._ty[:m][win],
            # rho_d, NaN for a vehicle judged by nothing
            "orbit": np.broadcast_to(np.where(self.plan.active, self.plan.orbit_m, np.nan), b.x[win].shape).copy(),
            **{f"rel{c}": (b.bearing[win][:, chk.members] - b.bearing[win][:, chk.members[:1]]) % TWO_PI
               for c, chk in enumerate(self.plan.balanced)}})

    def _keep_history(self, b: "_Block", m: int) -> None:
        """Every ``record_every``-th tick of the block into the history, counted over the whole run."""
        first = self.ticks - m  # tick number of the block's first row
        rows = np.nonzero((np.arange(first, first + m) % self.record_every) == 0)[0]
        h = self.history
        h.t_s.extend(b.t[rows].tolist())
        h.x_m.extend(b.x[rows].copy())
        h.y_m.extend(b.y[rows].copy())
        h.target_x_m.extend(self._tx[rows, 0].tolist())  # the first vehicle's target (plots, map)
        h.target_y_m.extend(self._ty[rows, 0].tolist())
        h.range_m.extend(b.rng[rows])
        h.min_separation_m.extend(b.sep[rows].tolist())

    def settle_time_s(self) -> float | None:
        self._flush()
        if not self._ever_ok or not self._last_ok:
            return None
        if self._last_bad_t is None:
            return self._phase_from_s
        return self._last_bad_t + self.mission.step_s

    def _vs_reports(self, w: "_Window") -> tuple[dict | None, dict | None, RangeVerdict]:
        """Over the final window: each range error |rho - rho_d| with rho measured from the target's
        reports (interpolated at the sample's time), the estimate's distance from them, and the
        series the verdict uses (the reports if they cover any sample, else the estimate)."""
        t = w.column("t")
        if t is None:
            return None, None, VERDICT_ESTIMATE
        ids, est_parts = self.plan.ids, []
        per_vehicle: dict[int, dict[str, float | None]] = {}
        wx, wy, orbit, wtx, wty = (w.column(key) for key in ("x", "y", "orbit", "tx", "ty"))  # once, not per target
        for k, tr in enumerate(self._tracks):
            cols = np.nonzero(self.plan.target_of == k)[0]
            if not len(cols) or not tr.t or k in self.loitering:
                continue
            rx, ry, covered = interpolate_track(t, np.array(tr.t), np.array(tr.x), np.array(tr.y), tr.period_s)
            if not covered.any():
                continue
            rx, ry = rx[covered], ry[covered]
            x, y = wx[covered][:, cols], wy[covered][:, cols]
            err = np.abs(np.hypot(x - rx[:, None], y - ry[:, None]) - orbit[covered][:, cols])
            # the estimate of target k, as its first vehicle flew by it
            est_parts.append(np.hypot(wtx[covered][:, cols[0]] - rx, wty[covered][:, cols[0]] - ry))
            for c, col in enumerate(cols.tolist()):
                per_vehicle[col] = {"max": _nan_stat(np.nanmax, err[:, c]), "mean": _nan_stat(np.nanmean, err[:, c])}
        if not est_parts:
            return None, None, VERDICT_ESTIMATE
        est = np.concatenate(est_parts)
        ranges = {str(vid): per_vehicle.get(k, {"max": None, "mean": None}) for k, vid in enumerate(ids)}
        return ranges, {"max": _round(est.max()), "mean": _round(est.mean())}, (
            VERDICT_TRUTH if self._reports_truth else VERDICT_REPORTS)

    def report(self, mode: ReportMode, extra: dict | None = None) -> dict:
        self._flush()
        m, plan = self.mission, self.plan
        if self.ticks == 0:
            raise RuntimeError("no tick was observed")
        end_s = round(self._final[0] + m.step_s, 6)
        if m.phases:
            self._window.cut(end_s - m.window_s)
        report = {
            "version": REPORT_VERSION,
            "mission": m.name,
            "mode": mode,
            "duration_s": end_s,
            "window_s": m.window_s,
            "vehicles": [{"id": v.id, "orbit_m": v.orbit_m, "airspeed_mps": v.airspeed_mps}
                         for v in m.vehicles],
            **self._judged(),
            "engaged_at_s": _round(self.engaged_at_s),
            "min_separation_m": _round(self._min_sep),
            "min_separation_t_s": _round(self._min_sep_t),
            "settle_time_s": _round(self.settle_time_s()),
            "saturated_share": {str(vid): _round(self._saturated[k] / max(self.ticks, 1))
                                for k, vid in enumerate(plan.ids)},
            "pursuit_order": {name: list(order) for name, order in plan.layer_orders.items()},
            "initial": self.initial,
            "final": self._final_block(),
        }
        sep_v = m.avoidance.vertical_separation_m
        if sep_v is not None:  # only with layering on: the default report keeps its keys
            report["min_separation_pairs"] = (f"same altitude band only (bands more than {sep_v:g} m apart "
                                              "vertically are not counted)")
        if m.avoidance.filter != "none":
            report["avoidance_filter"] = m.avoidance.filter
        if self.loitering:
            report["targets_loitered"] = {m.all_targets[k].name: _round(t) for k, t in self.loitering.items()}
        if m.phases:  # each phase judged on its own window; the top level repeats the last
            report["phase"] = self.phase_name
            report["phases"] = [*self.phases, self._phase_summary(end_s, "mission end")]
        if extra:
            report.update(extra)
        return report

    def _judged(self, window: "_Window | None" = None) -> dict:
        """What :func:`formation_problems` reads, over ``window`` (the report's, as it is now)."""
        plan, w = self.plan, window or self._window
        vs_reports, estimate_vs_reports, verdict = self._vs_reports(w)
        win_range = w.column("range", np.zeros((1, plan.n)))
        return {
            # None for a vehicle lost before the final window
            "range_error_m": {str(vid): {"max": _nan_stat(np.nanmax, win_range[:, k]),
                                         "mean": _nan_stat(np.nanmean, win_range[:, k])}
                              for k, vid in enumerate(plan.ids)},
            # the same, with rho measured from the target's own reports (simulate: its true track)
            "range_error_vs_reports_m": vs_reports,
            "target_estimate_vs_reports_m": estimate_vs_reports,
            "range_verdict": verdict,  # which of the two formation_problems judges
            "links": self._link_rows(w),
            "balanced_layers": self._layer_rows(w),
        }

    def _phase_summary(self, end_s: float, ended_by: str) -> dict:
        return {"name": self.phase_name, "from_s": _round(self._phase_from_s), "to_s": _round(end_s),
                "ended_by": ended_by, "orbits_m": {str(vid): float(r) for vid, r in zip(self.plan.ids, self.plan.orbit_m)},
                "engaged_at_s": _round(self.engaged_at_s), "settle_time_s": _round(self.settle_time_s()),
                "pursuit_order": {name: list(order) for name, order in self.plan.layer_orders.items()},
                **self._judged()}

    def end_phase(self, t_end_s: float, ended_by: str, judged_s: float) -> None:
        """Judge the phase flown so far on its own last ``judged_s``; the next starts judging afresh."""
        self._flush()
        self._window.cut(t_end_s - judged_s)
        self.phases.append(self._phase_summary(t_end_s, ended_by))
        self._window = _Window(None, self._span_s(self.mission))
        self._last_bad_t, self._ever_ok, self._last_ok = None, False, False
        self._phase_from_s, self.engaged_at_s = t_end_s, None

    @staticmethod
    def _span_s(mission: Mission) -> float:
        """How much a rolling window keeps: the report's window, and the longest hold a phase waits for."""
        return max([mission.window_s, *(p.settled_for_s for p in mission.phases if p.start == "settled")])

    def begin_phase(self, name: str, mission: Mission, plan: Plan) -> None:
        """Phase ``name`` flies from now: ``mission`` as it flies it (its orbits), ``plan`` before engaging."""
        self.phase_name, self.mission = name, mission
        self._configure(plan)

    def holds_over(self, t_s: float, span_s: float) -> bool:
        """Whether the formation, engaged for at least ``span_s``, would pass its verdict
        (:func:`formation_problems`) on the last ``span_s`` before ``t_s``: a phase has settled."""
        self._flush()
        if self.engaged_at_s is None or self.engaged_at_s > t_s - span_s + 1e-9:
            return False
        return not formation_problems(self._judged(self._window.since(t_s - span_s)), self.mission)

    def _link_rows(self, w: "_Window") -> list[dict]:
        """Each link's angle and distance over the window, beside its set-points, and the worst
        live value of each: the largest |wrap(angle - intended)| and |distance - intended| of a tick."""
        plan = self.plan
        win_angle = w.column("angle", np.zeros((1, len(plan.links))))
        win_dist = w.column("dist", np.zeros((1, len(plan.links))))
        nan_if_none = lambda v: np.nan if v is None else float(v)
        intended_angle = np.radians([nan_if_none(link.intended_angle_deg) for link in plan.links])
        intended_dist = np.array([nan_if_none(link.intended_distance_m) for link in plan.links])
        off_deg = np.degrees(np.abs(wrap_pi(win_angle - intended_angle)).max(axis=0, initial=0.0))
        off_m = np.abs(win_dist - intended_dist).max(axis=0, initial=0.0)
        return [{"from": link.seeker_id, "to": link.sought_id, "layer": link.layer, "law": link.law,
                 "angle_deg": circular_stats_deg(win_angle[:, k]),
                 "distance_m": _stats(win_dist[:, k]),
                 "intended_angle_deg": _round(link.intended_angle_deg),
                 "intended_distance_m": _round(link.intended_distance_m),
                 "worst_off_deg": _round(off_deg[k]), "worst_off_m": _round(off_m[k]),
                 "check": link.check}
                for k, link in enumerate(plan.links)]

    def _layer_rows(self, w: "_Window") -> list[dict]:
        """Each balanced layer's mean shape over the window (members in bearing order, gaps), and
        its live gaps: each tick's members sorted by bearing, the gaps between them, their extremes
        and their worst error off 360/n over the window's ticks."""
        plan = self.plan
        layers = []
        for k, chk in enumerate(plan.balanced):
            n = len(chk.members)
            rel = w.column(f"rel{k}", np.zeros((1, n)))  # bearings from the first member's, [0, 2 pi)
            mean_rel = np.angle(np.mean(np.exp(1j * rel), axis=0)) % TWO_PI  # the mean shape
            order = np.argsort(mean_rel)
            gaps = np.diff(np.append(mean_rel[order], TWO_PI))
            live = np.sort(rel, axis=1)  # per tick: the first member at 0, the others around from it
            live_gaps = np.diff(np.concatenate((live, np.full((len(live), 1), TWO_PI)), axis=1), axis=1)
            layers.append({"name": chk.layer, "members": [plan.ids[m] for m in chk.members[order]],
                           "gaps_deg": [_round(np.degrees(g)) for g in gaps],
                           "gap_error_deg": _round(np.degrees(np.abs(gaps - TWO_PI / n).max())),
                           "live_gap_error_deg": _round(np.degrees(np.abs(live_gaps - TWO_PI / n).max())),
                           "live_gaps_deg": {"min": _round(np.degrees(live_gaps.min())),
                                             "max": _round(np.degrees(live_gaps.max()))}})
        return layers

    def _final_block(self) -> dict:
        """Where the target and every vehicle were at the last tick."""
        _, x, y, psi, tx, ty, rng, bearing = self._final
        return {
            "target": {"x_m": _round(tx), "y_m": _round(ty)},
            "vehicles": [{"id": vid, "x_m": _round(x[k]), "y_m": _round(y[k]),
                          "heading_deg": _round(np.degrees(psi[k]) % 360.0),
                          "range_m": _round(rng[k]),
                          "bearing_deg": _round(np.degrees(bearing[k]) % 360.0)}
                         for k, vid in enumerate(self.plan.ids)],
        }


@dataclass
class _Track:
    """What one target reported (or, offline, its true track), on the recorder's clock."""
    period_s: float
    t: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)


class _Window:
    """The ticks a report's statistics are taken over, block by block: from a fixed start (the
    final window), or the newest ``span_s`` (rolling: a phase, whose end is not known ahead).

    The links' columns (angle, dist, rel*) start again when the plan's links change.
    """
    LINK_COLUMNS = ("angle", "dist")

    def __init__(self, start_s: float | None, span_s: float):
        self.start_s, self.span_s = start_s, span_s
        self.blocks: list[dict[str, np.ndarray]] = []

    def takes(self, t_s: np.ndarray) -> np.ndarray:
        """Which of a block's ticks belong to the window."""
        if self.start_s is None:
            return np.ones(len(t_s), dtype=bool)
        return t_s >= self.start_s - 1e-9

    def add(self, block: dict[str, np.ndarray]) -> None:
        self.blocks.append(block)
        if self.start_s is None:  # rolling: blocks wholly older than the span are dropped
            newest = float(block["t"][-1])
            while len(self.blocks) > 1 and float(self.blocks[0]["t"][-1]) < newest - self.span_s - 1e-9:
                self.blocks.pop(0)

    def links_changed(self) -> None:
        for b in self.blocks:
            for key in [k for k in b if k in self.LINK_COLUMNS or k.startswith("rel")]:
                del b[key]

    def since(self, from_s: float) -> "_Window":
        """A rolling window of this one's ticks at or after ``from_s``."""
        out = _Window(None, self.span_s)
        for b in self.blocks:
            keep = b["t"] >= from_s - 1e-9
            if keep.any():
                out.blocks.append({k: v[keep] for k, v in b.items()})
        return out

    def cut(self, from_s: float) -> None:
        """Only the ticks at or after ``from_s`` from now on."""
        self.blocks = self.since(from_s).blocks

    def column(self, key: str, default: Any = None) -> Any:
        """One series over the window, ticks first (``default`` if no block holds it)."""
        parts = [b[key] for b in self.blocks if key in b]
        return np.concatenate(parts) if parts else default


@dataclass(frozen=True)
class _Block:
    """A block of buffered ticks measured: (ticks,) or (ticks, vehicles) or (ticks, links) arrays."""
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    rng: np.ndarray          # range to the target
    range_err: np.ndarray    # |range - orbit|, NaN for a lost vehicle
    bearing: np.ndarray      # from the target
    angle: np.ndarray        # each link's separation angle at the target
    dist: np.ndarray         # each link's distance
    sep: np.ndarray          # closest pair of active vehicles


def interpolate_track(t_s: np.ndarray, track_t_s: np.ndarray, track_x_m: np.ndarray,
                      track_y_m: np.ndarray, hold_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x_m, y_m, covered) of a time-stamped track, linear in time at ``t_s``.

    Covered: from the track's first point to ``hold_s`` after its last, where it is
    extrapolated along its last two points; x and y are NaN elsewhere. Points are
    taken in time order; of two at the same time, the later received counts.
    """
    t_s = np.asarray(t_s, dtype=float)
    nan = np.full(t_s.shape, np.nan)
    if len(track_t_s) == 0:
        return nan, nan.copy(), np.zeros(t_s.shape, dtype=bool)
    order = np.argsort(track_t_s, kind="stable")
    tt, xx, yy = (np.asarray(a, dtype=float)[order] for a in (track_t_s, track_x_m, track_y_m))
    last = np.append(tt[1:] != tt[:-1], True)
    tt, xx, yy = tt[last], xx[last], yy[last]
    x, y = np.interp(t_s, tt, xx), np.interp(t_s, tt, yy)
    after = t_s > tt[-1]
    if len(tt) > 1 and after.any():
        ahead = (t_s[after] - tt[-1]) / (tt[-1] - tt[-2])
        x[after] = xx[-1] + (xx[-1] - xx[-2]) * ahead
        y[after] = yy[-1] + (yy[-1] - yy[-2]) * ahead
    covered = (t_s >= tt[0]) & (t_s <= tt[-1] + hold_s + 1e-9)
    return np.where(covered, x, np.nan), np.where(covered, y, np.nan), covered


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


def _nan_stat(f: Callable[[np.ndarray], Any], values: np.ndarray) -> float | None:
    finite = values[np.isfinite(values)]
    return _round(f(finite)) if len(finite) else None


def _round(value: SupportsFloat | None, digits: int = 4) -> float | None:
    if value is None:
        return None
    value = float(value)
    return round(value, digits) if np.isfinite(value) else None


def formation_problems(report: dict, mission: Mission) -> list[str]:
    """What keeps a report's final window from the mission's intended geometry.

    Empty when, over the final window, every range error, every link's angle or
    distance and every balanced layer's gaps are within the mission's tolerances at
    every tick: each is judged by its worst live value (a link's ``worst_off_deg`` or
    ``worst_off_m``, a layer's ``live_gap_error_deg``), not by the window's mean, so a
    formation that swings about its set-points by more than the tolerance fails even
    when the swing averages out. A moving target makes the geometry ripple with the
    orbit period (CONVENTIONS.md trap 5): a mission's tolerances say how much it
    holds. Ranges are judged on the series ``range_verdict`` names (see
    :func:`judged_ranges`). One line per problem, with the worst value and the tolerance.
    """
    loitered = [f"target {name} lost at {t:g} s: its group circled its last estimate"
                for name, t in (report.get("targets_loitered") or {}).items()]
    if loitered:
        return loitered + formation_problems({**report, "targets_loitered": None}, mission)
    if report.get("phases"):  # every phase on its own window (the top level repeats the last)
        return [f"phase {ph['name']}: {p}" for ph in report["phases"]
                for p in formation_problems({**ph, "phases": None}, mission)]
    problems = []
    errors, allowed_m, against = judged_ranges(report, mission)
    for vid, err in errors.items():
        if err["max"] is not None and err["max"] > allowed_m:
            problems.append(f"vehicle {vid}: range error up to {err['max']:.2f} m > {allowed_m:g} m{against}")
    problems += [p for link in report["links"] if (p := _link_problem(link, mission.tolerances))]
    tol_deg = mission.tolerances.angle_deg
    for layer in report["balanced_layers"]:
        worst = layer["live_gap_error_deg"]
        if worst is None or worst > tol_deg:
            live, n = layer["live_gaps_deg"], len(layer["members"])
            problems.append(f"layer {layer['name']}: worst live gap {_or_none(worst, 1)} deg off 360/{n} "
                            f"> {tol_deg:g} deg (live gaps {_or_none(live['min'], 1)}-{_or_none(live['max'], 1)} "
                            f"deg; mean gaps off by {_or_none(layer['gap_error_deg'], 1)} deg)")
    return problems


def _link_problem(link: dict, tol: Tolerances) -> str | None:
    """A link's problem line if its worst live angle (distance) is off its set-point by more than
    the tolerance, else None."""
    name = f"link {link['from']}->{link['to']} ({link['layer']})"
    if link["check"] == "angle":
        worst = link["worst_off_deg"]
        if worst is None or worst > tol.angle_deg:
            return (f"{name}: worst live angle {_or_none(worst, 1)} deg off {link['intended_angle_deg']:.1f} deg "
                    f"> {tol.angle_deg:g} deg (mean {_or_none(link['angle_deg']['mean'], 1)} deg)")
    elif link["check"] == "distance":
        worst = link["worst_off_m"]
        if worst is None or worst > tol.distance_m:
            return (f"{name}: worst live distance {_or_none(worst, 2)} m off {link['intended_distance_m']:.2f} m "
                    f"> {tol.distance_m:g} m (mean {_or_none(link['distance_m']['mean'], 2)} m)")
    return None


def _or_none(value: float | None, digits: int) -> str:
    """A judged value as the verdict prints it: none over the window says so."""
    return "none" if value is None else f"{value:.{digits}f}"


def judged_ranges(report: dict, mission: Mission) -> tuple[dict, float, str]:
    """(range errors, allowed error in m, a note naming the series) that a report's verdict uses.

    Against the target's reports: the tolerance plus 2 x the reports' noise_m, as a
    report's own noise moves the range measured from it. Against the truth: the
    tolerance. Against the estimate (no reports series): the tolerance.
    """
    verdict = report.get("range_verdict", VERDICT_ESTIMATE)
    series = report.get("range_error_vs_reports_m")
    tol_m = mission.tolerances.range_m
    if verdict == VERDICT_REPORTS and series:  # several targets: the noisiest one's allowance
        noise_m = max(t.measurement.noise_m for t in mission.all_targets)
        return series, tol_m + 2.0 * noise_m, " (vs the target's reports)"
    if verdict == VERDICT_TRUTH and series:
        return series, tol_m, " (vs the true target)"
    return report["range_error_m"], tol_m, ""


@dataclass(frozen=True)
class VehicleState:
    """One vehicle as it was at the first tick (x east, y north, compass heading)."""
    id: int
    x_m: float
    y_m: float
    heading_deg: float
    airspeed_mps: float | None
    alt_m: float | None


@dataclass(frozen=True)
class InitialState:
    """A report's ``initial`` block: the state when the controller (or simulate) took over."""
    vehicles: tuple[VehicleState, ...]
    target_x_m: float  # the target estimate at that tick
    target_y_m: float
    target_motion_t_s: float | None  # how far into the mission's target motion; None if unknown

    def to_json(self) -> dict:
        return {"t_s": 0.0, "vehicles": [dict(v.__dict__) for v in self.vehicles],
                "target": {"x_m": self.target_x_m, "y_m": self.target_y_m},
                "target_motion_t_s": self.target_motion_t_s}


def initial_state(ids: Sequence[int], x_m: np.ndarray, y_m: np.ndarray, heading_rad: np.ndarray,
                  airspeed_mps: np.ndarray, alt_m: np.ndarray, target_x_m: float, target_y_m: float,
                  target_motion_t_s: float | None = None) -> dict:
    """The report's ``initial`` block from the first tick's arrays (indexed like ``ids``).

    Unrounded, so that ``simulate --starts-from`` starts where the report says; only
    headings are rounded, to 1e-9 deg, so that a start given in degrees reads back as given.
    """
    vehicles = tuple(VehicleState(int(vid), float(x_m[k]), float(y_m[k]),
                                  round(float(np.degrees(heading_rad[k]) % 360.0), 9) % 360.0,
                                  _finite_or_none(airspeed_mps[k]), _finite_or_none(alt_m[k]))
                     for k, vid in enumerate(ids))
    motion_t = None if target_motion_t_s is None else float(target_motion_t_s)
    return InitialState(vehicles, float(target_x_m), float(target_y_m), motion_t).to_json()


def _finite_or_none(value: SupportsFloat) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


class ReportError(ValueError):
    """A report file problem: ``file: field: what was expected``."""

    def __init__(self, source: str, field_path: str, message: str):
        where = f"{field_path}: " if field_path else ""
        super().__init__(f"{source}: {where}{message}")


def load_initial(path: str | Path, mission: Mission) -> InitialState:
    """The ``initial`` block of the report at ``path``, checked against ``mission``'s vehicles.

    Raises :class:`ReportError` naming the file, the field and what was expected.
    """
    source = str(path)
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise ReportError(source, "", f"cannot read the file ({exc.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ReportError(source, "", f"not valid JSON ({exc}); expected a report written by "
                          "simulate or run --report") from None
    if not isinstance(data, dict):
        raise ReportError(source, "", f"expected a report (a JSON object), got {type(data).__name__}")
    block = data.get("initial")
    if not isinstance(block, dict):
        raise ReportError(source, "initial", "missing; expected the state at the first tick "
                          f"(reports of version {REPORT_VERSION} or later record it)" if block is None
                          else f"expected an object, got {type(block).__name__}")
    return _parse_initial(source, block, mission)


def _parse_initial(source: str, block: dict, mission: Mission) -> InitialState:
    rows = block.get("vehicles")
    if not isinstance(rows, list) or not rows:
        raise ReportError(source, "initial.vehicles", "expected a non-empty list of vehicles")
    specs = {v.id: v for v in mission.vehicles}
    vehicles: list[VehicleState] = []
    for i, row in enumerate(rows):
        where = f"initial.vehicles[{i}]"
        if not isinstance(row, dict):
            raise ReportError(source, where, f"expected an object, got {type(row).__name__}")
        vid = row.get("id")
        if isinstance(vid, bool) or not isinstance(vid, int) or vid not in specs:
            raise ReportError(source, f"{where}.id", f"{vid!r} is not a vehicle id of mission {mission.name} "
                              f"(vehicles: {', '.join(map(str, specs))})")
        if any(v.id == vid for v in vehicles):
            raise ReportError(source, f"{where}.id", f"vehicle {vid} is listed twice")
        spec = specs[vid]
        vehicles.append(VehicleState(
            vid, _number(source, row, where, "x_m"), _number(source, row, where, "y_m"),
            _number(source, row, where, "heading_deg"),
            _number(source, row, where, "airspeed_mps", spec.airspeed_mps),
            _number(source, row, where, "alt_m", spec.altitude_m)))
    missing = [vid for vid in specs if all(v.id != vid for v in vehicles)]
    if missing:
        raise ReportError(source, "initial.vehicles", f"no state for vehicle(s) {', '.join(map(str, missing))} "
                          f"of mission {mission.name}; expected one entry per vehicle")
    target = block.get("target")
    if not isinstance(target, dict):
        raise ReportError(source, "initial.target", "missing; expected {x_m, y_m}, the target estimate "
                          "at the first tick")
    motion_t = _number(source, block, "initial", "target_motion_t_s", None)
    if motion_t is not None and motion_t < 0:
        raise ReportError(source, "initial.target_motion_t_s", f"expected a number >= 0 or null, got {motion_t:g}")
    order = {vid: k for k, vid in enumerate(specs)}  # the mission's order
    return InitialState(tuple(sorted(vehicles, key=lambda v: order[v.id])),
                        _number(source, target, "initial.target", "x_m"),
                        _number(source, target, "initial.target", "y_m"), motion_t)


def _number(source: str, row: dict, where: str, key: str, default: Any = ...) -> Any:
    """``row[key]`` as a finite float; ``default`` when absent or null, if one is given."""
    value = row.get(key)
    if value is None and default is not ...:
        return default
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ReportError(source, f"{where}.{key}", f"expected a number, got {value!r}")
    return float(value)


def write_report(report: dict, path: str | Path) -> None:
    """Write atomically: a failed run never leaves half a report."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(report, indent=2) + "\n")
    tmp.replace(path)
