"""The recorder: a run judged tick by tick, in blocks, and the decimated history for plots.

A :class:`Recorder` is fed one observation per tick (positions, the target
position it is judged against, the yaw-rate components) and keeps only what the
report and the plots need: whole-run extremes, the final window, and a
decimated history. It may also be fed the target's own reports (or, offline, its
true track): the final window's ranges are then judged against those too, so a
wrong estimate cannot hide behind ranges measured from itself. ``report`` assembles the
report's dict from :mod:`.metrics`; imports those, :mod:`.writer`'s version and modes, the
mission, the plan and the step's yaw rates.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..laws.geometry import TWO_PI, mod_two_pi, separation_angle_rad, wrap_pi
from ..mission import Mission
from ..plan import Plan
from ..step import YawRates
from .metrics import (_Block, _min_separation_rows, _round, _rounded, _Track, _Window,
                      final_block, formation_problems, layer_rows, link_rows, nan_stats_columns, ranges_vs_reports)
from .writer import REPORT_VERSION, ReportMode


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
        # each row's closest pair: numpy's here; the compiled engine puts its compiled sweep, the same
        # to the bit (compiled.separation_rows)
        self.separation_rows: Callable[[np.ndarray, np.ndarray], np.ndarray] = _min_separation_rows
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
        sep = self._separation_rows(x, y)  # the sweep above 64 vehicles: a block's rows for the cost of a few
        return _Block(t, x, y, rng, range_err, bearing, angle, dist, sep)

    def _separation_rows(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Each row's closest pair of active vehicles (within one altitude band, with layering)."""
        plan, act = self.plan, self.plan.active
        if plan.avoidance.vertical_separation_m is not None:  # layering: same-band pairs only
            sep = np.full(len(x), np.inf)
            for band in np.unique(plan.band[act]):
                cols = act & (plan.band == band)
                sep = np.minimum(sep, self.separation_rows(x[:, cols], y[:, cols]))
            return sep
        return self.separation_rows(x, y) if act.all() else self.separation_rows(x[:, act], y[:, act])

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
            bb = np.sort(mod_two_pi(b.bearing[:, chk.members]), axis=1)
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
            **{f"rel{c}": mod_two_pi(b.bearing[win][:, chk.members] - b.bearing[win][:, chk.members[:1]])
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

    def flush(self) -> float | None:
        """Every tick observed so far into the metrics and the history now (a report written while
        flying reads them); the end of the last one (its time plus a step), None before the first."""
        self._flush()
        return None if self.ticks == 0 else round(self._final[0] + self.mission.step_s, 6)

    def settle_time_s(self) -> float | None:
        self._flush()
        if not self._ever_ok or not self._last_ok:
            return None
        if self._last_bad_t is None:
            return self._phase_from_s
        return self._last_bad_t + self.mission.step_s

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
            "saturated_share": dict(zip(map(str, plan.ids), _rounded(self._saturated / max(self.ticks, 1)))),
            "pursuit_order": {name: list(order) for name, order in plan.layer_orders.items()},
            "initial": self.initial,
            "final": final_block(plan.ids, self._final),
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
        vs_reports, estimate_vs_reports, verdict = ranges_vs_reports(
            plan, self._tracks, self.loitering, self._reports_truth, w)
        win_range = w.column("range", np.zeros((1, plan.n)))
        return {
            # None for a vehicle lost before the final window
            "range_error_m": dict(zip(map(str, plan.ids), nan_stats_columns(win_range))),
            # the same, with rho measured from the target's own reports (simulate: its true track)
            "range_error_vs_reports_m": vs_reports,
            "target_estimate_vs_reports_m": estimate_vs_reports,
            "range_verdict": verdict,  # which of the two formation_problems judges
            "links": link_rows(plan, w),
            "balanced_layers": layer_rows(plan, w),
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
