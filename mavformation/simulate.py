"""Offline simulation: the kinematic model, the shared control step, noisy target reports."""
from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np

from .estimation import Estimate, TargetEstimate, TargetEstimator, WindEstimator, agents_estimate, target_estimator
from .mission import Mission, Pose, Target
from .model import advance
from .prediction import seen
from .lifecycle import FormationLife
from .plan import Plan
from .report import History, InitialState, Recorder, initial_state
from .spawn import initial_poses
from .step import Snapshot, YawRates, step
from .wind import WindField
from .target import per_agent, report_noise, target_seed, target_started_at, target_truth


Outage = tuple[int, float, float]  # (sysid, from s, until s)
Engine = Literal["numpy", "compiled"]


@dataclass
class SimResult:
    report: dict[str, Any]
    history: History
    plan: Plan


def starting_from(mission: Mission, initial: InitialState) -> tuple[Mission, float]:
    """(``mission`` with the vehicles and the target started as ``initial`` says, target motion offset s).

    The target starts at the initial estimate, ``target_motion_t_s`` into its motion
    (0 if unknown); airspeeds and altitudes stay the mission's (the model flies those).
    """
    starts = {v.id: Pose(v.x_m, v.y_m, v.heading_deg) for v in initial.vehicles}
    vehicles = tuple(replace(v, start=starts[v.id]) for v in mission.vehicles)
    offset_s = initial.target_motion_t_s or 0.0
    target = target_started_at(mission.target, initial.target_x_m, initial.target_y_m, offset_s)
    return replace(mission, vehicles=vehicles, target=target), offset_s


class Gaps:
    """Radio outages (sysid, from s, until s): a silent vehicle is heard by nobody and hears
    nobody; each side flies on what it last heard, as ``mission.predict_neighbours_s`` says
    (the companion case: every vehicle knows its own state)."""

    def __init__(self, mission: Mission, ids: tuple[int, ...], outages: Sequence[Outage]):
        index = {vid: k for k, vid in enumerate(ids)}
        for vid, _, _ in outages:
            if vid not in index:
                raise ValueError(f"outage of vehicle {vid}: not a vehicle of {mission.source}")
        self.outages = [(index[vid], t0, t1) for vid, t0, t1 in outages]
        self.predict_s = mission.predict_neighbours_s
        n = len(ids)
        self.heard = [np.zeros(n) for _ in range(5)]  # x, y, psi, rate, t: as last heard by the others
        self.frozen: dict[int, list[np.ndarray]] = {}  # silent vehicle -> all it heard last

    def silent(self, t: float) -> list[int]:
        return [k for k, t0, t1 in self.outages if t0 <= t < t1]

    def rates(self, plan: Plan, x: np.ndarray, y: np.ndarray, psi: np.ndarray, rate: np.ndarray,
              speed: np.ndarray, est: Estimate, t: float, wind: tuple[float, float] | None = None) -> YawRates | None:
        """The yaw rates through the gaps at ``t``: None if nobody is silent. ``wind``: as estimated,
        for the standoff law (None: the paper's, which knows none); it carries the arcs too."""
        quiet = self.silent(t)
        hx, hy, hpsi, hr, ht = self.heard
        loud = np.ones(len(x), dtype=bool)
        loud[quiet] = False
        for arr, now in zip(self.heard, (x, y, psi, rate, np.full(len(x), t))):
            arr[loud] = now[loud]
        for k in list(self.frozen):
            if k not in quiet:
                del self.frozen[k]
        for k in quiet:
            self.frozen.setdefault(k, [a.copy() for a in (x, y, psi, rate)] + [np.full(len(x), t)])
        if not quiet:
            return None
        out = self._one_view(plan, hx, hy, hpsi, hr, t - ht, speed, est, wind)
        for k in quiet:  # what a silent vehicle believes of the others; itself, as it is
            fx, fy, fpsi, fr, ft = (a.copy() for a in self.frozen[k])
            fx[k], fy[k], fpsi[k], fr[k], ft[k] = x[k], y[k], psi[k], rate[k], t
            own = self._one_view(plan, fx, fy, fpsi, fr, t - ft, speed, est, wind)
            for field in ("tracking_rps", "formation_rps", "avoidance_rps", "total_rps"):
                getattr(out, field)[k] = getattr(own, field)[k]
        return out

    def _one_view(self, plan: Plan, x: np.ndarray, y: np.ndarray, psi: np.ndarray, rate: np.ndarray,
                  age: np.ndarray, speed: np.ndarray, est: Estimate, wind: tuple[float, float] | None) -> YawRates:
        bx, by, bpsi, fresh = seen(plan, x, y, psi, speed, rate, age, est, self.predict_s,
                                   (0.0, 0.0) if wind is None else wind)
        if wind is None:
            return step(plan, Snapshot(bx, by, bpsi, est, fresh))
        return step(plan, Snapshot(bx, by, bpsi, est, fresh, airspeed_mps=speed, wind_e_mps=wind[0],
                                   wind_n_mps=wind[1]))


def simulate(mission: Mission, seed: int = 0, progress: bool = False,
             record_dt_s: float = 0.05, starts_from: InitialState | None = None,
             outages: Sequence[Outage] = (), engine: Engine = "numpy") -> SimResult:
    """Fly ``mission`` offline; the same ``seed`` gives the same run, bit for bit.

    ``seed`` drives the target's measurement noise and dropouts; random starts
    come from the mission's spawn seed (see :meth:`Mission.with_seed`). With
    ``starts_from`` (a report's ``initial`` block) the run starts from that state.
    ``outages``: (sysid, from s, until s) radio gaps (see :class:`Gaps`).
    ``engine``: "compiled" flies the loop as machine code (compiled.py; numba, the extra "fast").
    """
    if engine == "compiled":
        _check_compiled(mission, bool(outages))
    mission, motion_offset_s = (mission, 0.0) if starts_from is None else starting_from(mission, starts_from)
    dt = mission.step_s
    vehicle_gaps, target_gaps = _split_outages(mission, outages)
    targets = _Targets(mission, seed, motion_offset_s, target_gaps)
    track = targets.tracks[0]
    start_x, start_y = per_agent([tr.x[0] for tr in targets.tracks], [tr.y[0] for tr in targets.tracks],
                                 np.array(mission.target_of()))
    x, y, psi = initial_poses(mission, start_x, start_y)
    life = FormationLife(mission, x, y, start_x, start_y, record_every=int(round(record_dt_s / dt)),
                         record_block=1024 if engine == "compiled" else 256)  # fed in runs of ticks: fewer flushes
    plan, recorder = life.plan, life.recorder
    for j, tr in enumerate(targets.tracks):  # judge ranges on the truth too
        recorder.observe_target_track(tr.times_s, tr.truth_x_m, tr.truth_y_m, target=j)
    altitude_m = np.array([v.altitude_m for v in mission.vehicles])
    gaps = Gaps(mission, plan.ids, vehicle_gaps) if vehicle_gaps else None
    air = _Air(mission, track.steps)

    bar = _progress(track.steps, mission.name) if progress else None
    if engine == "compiled":
        _fly_compiled(mission, life, targets, x, y, psi, altitude_m, motion_offset_s, bar, air)
    else:
        _fly_numpy(mission, life, targets, gaps, air, x, y, psi, altitude_m, motion_offset_s, bar)
    if bar is not None:
        bar.close()
    extra = _summary(seed, targets, air, plan.ids, track.steps, dt)
    if engine == "compiled":
        extra["engine"] = "compiled"
    return SimResult(recorder.report("simulate", extra), recorder.history, life.plan)


def _fly_numpy(mission: Mission, life: FormationLife, targets: "_Targets", gaps: Gaps | None, air: "_Air",
               x: np.ndarray, y: np.ndarray, psi: np.ndarray, altitude_m: np.ndarray, motion_offset_s: float,
               bar: Any) -> None:
    """The offline loop, a tick a step: estimate, the formation's life, step (19), the roll limit,
    record, and every vehicle advanced by the exact-arc model (in the wind, if any)."""
    plan, recorder, dt = life.plan, life.recorder, mission.step_s
    max_rate, airspeed = plan.max_yaw_rate_rps, plan.airspeed_mps
    command = np.zeros(len(x))
    track = targets.tracks[0]
    for k, t in enumerate(track.t):
        est = targets.estimate(k, t, life, x, y)
        if k == 0:
            first = targets.estimators[0].estimate(t)
            recorder.set_initial(initial_state(plan.ids, x, y, psi, airspeed, altitude_m,
                                               first.x_m, first.y_m, motion_offset_s))
        life.next_phase(x, y, est, t)
        life.try_engage(x, y, est, t)
        rates = life.rates(t, _step_through(gaps, x, y, psi, command, air.speed_mps, est, t, air.sensed(k, t, psi)))
        if air.flies_airspeed:
            max_rate = life.plan.turn_accel_mps2 / air.speed_mps  # the roll limit at the airspeed flown
        command = np.minimum(np.maximum(rates.total_rps, -max_rate), max_rate)
        truth_x, truth_y = per_agent(*targets.judged_at(k, life), life.plan.target_of)
        recorder.observe(t, x, y, psi, truth_x, truth_y, rates, command != rates.total_rps)
        x, y, psi = advance(x, y, psi, air.speed_mps, command, dt, *air.at(k))
        air.follow(rates.airspeed_cmd_mps, life.plan)
        if bar is not None and k % 500 == 0:
            bar.update(min(500, track.steps - k))


def _summary(seed: int, targets: "_Targets", air: "_Air", ids: tuple[int, ...], steps: int, dt: float) -> dict:
    """What simulate reports beside the recorder's judgement: the estimate's errors after its
    first 2 s, the air's, and the targets lost."""
    settled = min(steps - 1, int(round(2.0 / dt)))
    extra = _estimate_summary(seed, targets.pos_err, targets.vel_err, settled,
                              sum(e.reports for e in targets.estimators))
    extra.update(air.summary(ids, settled))
    if targets.lost_at_s:
        extra["targets_lost"] = targets.lost_at_s
    return extra


class EngineError(ValueError):
    """The engine asked for cannot fly this run (a one-line reason)."""


def _check_compiled(mission: Mission, outages: bool) -> None:
    """Raise :class:`EngineError` if the compiled engine cannot fly ``mission`` here."""
    from importlib.util import find_spec
    if find_spec("numba") is None:
        raise EngineError("needs numba: pip install 'mavformation[fast]'")
    from .compiled import unsupported
    why = unsupported(mission, outages)
    if why is not None:
        raise EngineError(f"{mission.source}: the compiled engine does not fly {why}; the numpy engine does")


def _fly_compiled(mission: Mission, life: FormationLife, targets: "_Targets", x: np.ndarray, y: np.ndarray,
                  psi: np.ndarray, altitude_m: np.ndarray, motion_offset_s: float, bar: Any, air: "_Air") -> None:
    """The loop below as compiled.py flies it: one target, no gaps, no phases, the paper's law;
    the same records (the target estimate's errors, the initial state) kept on the way, and the
    same wind on each tick (``air``'s truth)."""
    from .compiled import Estimates, cold, fly
    if bar is not None and cold():  # a minute without a word would look like a hang
        print("compiling the loop for this machine, once (about a minute)...", file=sys.stderr, flush=True)
    track = targets.tracks[0]
    estimator = targets.estimators[0]
    assert isinstance(estimator, TargetEstimator)  # compiled.unsupported refuses the manoeuvre filter
    estimates = Estimates(track, estimator)
    first = estimates.upto(1)[0]
    plan = life.plan
    life.recorder.set_initial(initial_state(plan.ids, x, y, psi, plan.airspeed_mps, altitude_m,
                                            float(first[0]), float(first[1]), motion_offset_s))
    wind = None if air.calm else (np.asarray(air.east, dtype=float), np.asarray(air.north, dtype=float))
    fly(mission, life, x, y, psi, track.times_s, estimates, track.truth_x_m, track.truth_y_m,
        None if bar is None else lambda k: bar.update(k - bar.n), wind)
    err = estimates.rows - np.column_stack((track.x, track.y, track.vx, track.vy))
    targets.pos_err.extend(map(math.hypot, err[:, 0].tolist(), err[:, 1].tolist()))
    targets.vel_err.extend(map(math.hypot, err[:, 2].tolist(), err[:, 3].tolist()))


def _split_outages(mission: Mission, outages: Sequence[Outage]) -> tuple[list[Outage], list[Outage]]:
    """(the vehicles' radio gaps, the targets' report gaps)."""
    targets = {t.sysid for t in mission.all_targets}
    return [o for o in outages if o[0] not in targets], [o for o in outages if o[0] in targets]


class _Targets:
    """Every target's true track and reports, each one's estimator, and the lost-target rule.

    The first target's noise comes from ``seed`` itself (a one-target mission flies as it
    always did); target k's from ``[seed, k]``. A target whose reports stop for its
    ``lost_after_s`` is lost, and its group follows its ``on_lost`` rule (lifecycle.py);
    with one target there is no other group to join, and the estimate is flown on.
    """

    def __init__(self, mission: Mission, seed: int, motion_offset_s: float, gaps: Sequence[Outage]):
        self.mission = mission
        self.tracks = [_TargetTrack.of(mission, t, target_seed(seed, j), motion_offset_s if j == 0 else 0.0)
                       for j, t in enumerate(mission.all_targets)]
        self.estimators = [target_estimator(t.model, t.accel_noise_mps2, t.measurement.noise_m)
                           for t in mission.all_targets]
        self.gaps = [[(t0, t1) for sysid, t0, t1 in gaps if sysid == t.sysid] for t in mission.all_targets]
        self.last_report_s = [0.0] * len(self.tracks)
        self.lost_at_s: dict[str, float] = {}
        self.pos_err: list[float] = []
        self.vel_err: list[float] = []

    def judged_at(self, k: int, life: FormationLife) -> tuple[list[float], list[float]]:
        """Where each target truly is at tick ``k`` (a loitering group's: the point it circles)."""
        held = life.held
        if not held:
            return [tr.x[k] for tr in self.tracks], [tr.y[k] for tr in self.tracks]
        xs = [held[j].x_m if j in held else tr.x[k] for j, tr in enumerate(self.tracks)]
        ys = [held[j].y_m if j in held else tr.y[k] for j, tr in enumerate(self.tracks)]
        return xs, ys

    def estimate(self, k: int, t: float, life: FormationLife, x: np.ndarray, y: np.ndarray) -> Estimate:
        """Tick ``k``: the reports that arrive, each target's estimate (held if its group loiters),
        a lost target's rule applied; what the control step is given."""
        ests = []
        for j, (tr, est) in enumerate(zip(self.tracks, self.estimators)):
            if tr.reported[k] and not (self.gaps[j] and any(t0 <= t < t1 for t0, t1 in self.gaps[j])):
                est.report(t, tr.x[k] + tr.noise_x[k], tr.y[k] + tr.noise_y[k])
                self.last_report_s[j] = t
            e = est.estimate(t)
            self.pos_err.append(math.hypot(e.x_m - tr.x[k], e.y_m - tr.y[k]))
            self.vel_err.append(math.hypot(e.vx_mps - tr.vx[k], e.vy_mps - tr.vy[k]))
            ests.append(e)
        if len(ests) == 1 and not life.held:
            return ests[0]
        self._check_lost(t, ests, life, x, y)
        return agents_estimate(life.effective(ests), life.plan.target_of)

    def _check_lost(self, t: float, ests: list[TargetEstimate], life: FormationLife, x: np.ndarray,
                    y: np.ndarray) -> None:
        for j, target in enumerate(self.mission.all_targets):
            if target.name in self.lost_at_s or t - self.last_report_s[j] < target.lost_after_s:
                continue
            self.lost_at_s[target.name] = round(t, 4)
            alive = [other.name not in self.lost_at_s for other in self.mission.all_targets]
            life.target_lost(j, alive, ests, x, y, t)


def _step_through(gaps: Gaps | None, x: np.ndarray, y: np.ndarray, psi: np.ndarray, command: np.ndarray,
                  airspeed: np.ndarray, est: Estimate, t: float,
                  wind: tuple[float, float] | None = None) -> Callable[[Plan], YawRates]:
    """The control step of one tick for any plan: through the radio gaps if there are any.
    ``wind``: the wind as estimated, for the standoff law (None: it does not fly)."""
    def rates(plan: Plan) -> YawRates:
        through = gaps.rates(plan, x, y, psi, command, airspeed, est, t, wind) if gaps else None
        if through is not None:
            return through
        if wind is None:
            return step(plan, Snapshot(x, y, psi, est))
        return step(plan, Snapshot(x, y, psi, est, airspeed_mps=airspeed, wind_e_mps=wind[0], wind_n_mps=wind[1]))
    return rates


class _Air:
    """The air a simulation flies in: the wind's truth each tick (wind.py), the airspeed each
    vehicle flies (a first-order lag of ``airframe.airspeed_tau_s`` towards the standoff law's
    command, inside its band), and the wind as the vehicles estimate it (ground less air velocity)."""

    def __init__(self, mission: Mission, steps: int):
        self.calm = mission.wind.calm
        self.standoff = mission.tracking.law == "standoff"
        self.flies_airspeed = self.standoff and any(v.airspeed_band_mps for v in mission.vehicles)
        dt = mission.step_s
        self.east, self.north = ([], []) if self.calm else (
            a.tolist() for a in WindField(mission.wind, dt).series(steps))
        self.speed_mps = np.array([v.airspeed_mps for v in mission.vehicles])
        tau = np.array([v.airframe.airspeed_tau_s for v in mission.vehicles])
        self._follow = 1.0 - np.exp(-dt / np.maximum(tau, 1e-9))
        self._estimator = WindEstimator()
        self.err: list[float] = []
        self._low = self.speed_mps.copy()
        self._high = self.speed_mps.copy()

    def at(self, k: int) -> tuple[float, float]:
        """The wind's truth at tick ``k``, east and north m/s (0, 0 in calm air: advance's own default)."""
        return (0.0, 0.0) if self.calm else (self.east[k], self.north[k])

    def sensed(self, k: int, t: float, psi: np.ndarray) -> tuple[float, float] | None:
        """The wind as estimated at tick ``k`` from each vehicle's ground and air velocity (None:
        the paper's law flies, which knows no wind)."""
        if not self.standoff:
            return None
        we, wn = self.at(k)
        v = self.speed_mps
        est = self._estimator.update(t, v * np.sin(psi) + we, v * np.cos(psi) + wn, v, psi)
        self.err.append(math.hypot(est[0] - we, est[1] - wn))
        return est

    def follow(self, command_mps: np.ndarray | None, plan: Plan) -> None:
        """Each vehicle's airspeed one tick on towards ``command_mps`` (None: held)."""
        if command_mps is None or not self.flies_airspeed:
            return
        lo = plan.airspeed_lo_mps if plan.airspeed_lo_mps is not None else plan.airspeed_mps
        hi = plan.airspeed_hi_mps if plan.airspeed_hi_mps is not None else plan.airspeed_mps
        self.speed_mps = np.clip(self.speed_mps + self._follow * (command_mps - self.speed_mps), lo, hi)
        np.minimum(self._low, self.speed_mps, out=self._low)
        np.maximum(self._high, self.speed_mps, out=self._high)

    def summary(self, ids: tuple[int, ...], settle_from: int) -> dict[str, Any]:
        """The report's wind (truth and the estimate's error) and each vehicle's airspeeds flown."""
        out: dict[str, Any] = {}
        if not self.calm:
            out["wind_truth_mps"] = {"east": {"mean": round(float(np.mean(self.east)), 4)},
                                     "north": {"mean": round(float(np.mean(self.north)), 4)}}
        if self.err[settle_from:]:
            err = np.array(self.err[settle_from:])
            out["wind_estimate_error_mps"] = {"mean": round(float(err.mean()), 4), "max": round(float(err.max()), 4)}
        if self.flies_airspeed:
            out["airspeed_flown_mps"] = {str(vid): {"min": round(float(lo), 3), "max": round(float(hi), 3)}
                                         for vid, lo, hi in zip(ids, self._low, self._high)}
        return out


@dataclass(frozen=True)
class _TargetTrack:
    """The target on every tick: its truth (arrays for the recorder, floats for the loop:
    cheaper per tick) and its reports' noise and whether each is sent."""
    times_s: np.ndarray
    truth_x_m: np.ndarray
    truth_y_m: np.ndarray
    t: list[float]
    x: list[float]
    y: list[float]
    vx: list[float]
    vy: list[float]
    noise_x: list[float]
    noise_y: list[float]
    reported: list[bool]

    @property
    def steps(self) -> int:
        return len(self.t)

    @classmethod
    def of(cls, mission: Mission, target: Target, seed: int | list[int], motion_offset_s: float) -> "_TargetTrack":
        dt = mission.step_s
        steps = int(round(mission.duration_s / dt))
        times = np.arange(steps) * dt
        tx, ty, tvx, tvy = target_truth(target, times, motion_offset_s)
        noise, reported = report_noise(target.measurement, seed, steps, dt)
        return cls(times, tx, ty, times.tolist(), tx.tolist(), ty.tolist(), tvx.tolist(), tvy.tolist(),
                   noise[:, 0].tolist(), noise[:, 1].tolist(), reported.tolist())


def _estimate_summary(seed: int, pos_err: list[float], vel_err: list[float], settle_from: int,
                      reports: int) -> dict[str, Any]:
    """The report's seed and target-estimate error, after the filter's first 2 s (``settle_from``)."""
    pos, vel = np.array(pos_err[settle_from:]), np.array(vel_err[settle_from:])
    return {"seed": seed, "target_estimate_error": {
        "position_m": {"mean": round(float(pos.mean()), 4), "max": round(float(pos.max()), 4)},
        "velocity_mps": {"mean": round(float(vel.mean()), 4), "max": round(float(vel.max()), 4)},
        "reports": reports}}


def _progress(total: int, name: str) -> Any:
    from tqdm import tqdm  # shown only on runs long enough to need it (delay), on a terminal (disable=None)
    return tqdm(total=total, desc=name, unit="step", delay=1.0, file=sys.stderr, leave=False, disable=None)
