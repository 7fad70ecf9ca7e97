"""Offline simulation: the kinematic model, the shared control step, noisy target reports."""
from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .estimation import TargetEstimate, TargetEstimator
from .mission import Mission, Pose
from .model import advance
from .prediction import seen
from .lifecycle import FormationLife
from .plan import Plan
from .report import History, InitialState, Recorder, initial_state
from .spawn import initial_poses
from .step import Snapshot, YawRates, step
from .target import report_noise, target_started_at, target_truth


Outage = tuple[int, float, float]  # (sysid, from s, until s)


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
              speed: np.ndarray, est: TargetEstimate, t: float) -> YawRates | None:
        """The yaw rates through the gaps at ``t``: None if nobody is silent."""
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
        out = self._one_view(plan, hx, hy, hpsi, hr, t - ht, speed, est)
        for k in quiet:  # what a silent vehicle believes of the others; itself, as it is
            fx, fy, fpsi, fr, ft = (a.copy() for a in self.frozen[k])
            fx[k], fy[k], fpsi[k], fr[k], ft[k] = x[k], y[k], psi[k], rate[k], t
            own = self._one_view(plan, fx, fy, fpsi, fr, t - ft, speed, est)
            for field in ("tracking_rps", "formation_rps", "avoidance_rps", "total_rps"):
                getattr(out, field)[k] = getattr(own, field)[k]
        return out

    def _one_view(self, plan: Plan, x: np.ndarray, y: np.ndarray, psi: np.ndarray, rate: np.ndarray,
                  age: np.ndarray, speed: np.ndarray, est: TargetEstimate) -> YawRates:
        bx, by, bpsi, fresh = seen(plan, x, y, psi, speed, rate, age, est, self.predict_s)
        return step(plan, Snapshot(bx, by, bpsi, est, fresh))


def simulate(mission: Mission, seed: int = 0, progress: bool = False,
             record_dt_s: float = 0.05, starts_from: InitialState | None = None,
             outages: Sequence[Outage] = ()) -> SimResult:
    """Fly ``mission`` offline; the same ``seed`` gives the same run, bit for bit.

    ``seed`` drives the target's measurement noise and dropouts; random starts
    come from the mission's spawn seed (see :meth:`Mission.with_seed`). With
    ``starts_from`` (a report's ``initial`` block) the run starts from that state.
    ``outages``: (sysid, from s, until s) radio gaps (see :class:`Gaps`).
    """
    mission, motion_offset_s = (mission, 0.0) if starts_from is None else starting_from(mission, starts_from)
    dt = mission.step_s
    track = _TargetTrack.of(mission, seed, motion_offset_s)
    estimator = TargetEstimator(mission.target.accel_noise_mps2, mission.target.measurement.noise_m)
    x, y, psi = initial_poses(mission, track.x[0], track.y[0])
    life = FormationLife(mission, x, y, track.x[0], track.y[0], record_every=int(round(record_dt_s / dt)))
    plan, recorder = life.plan, life.recorder
    recorder.observe_target_track(track.times_s, track.truth_x_m, track.truth_y_m)  # judge ranges on the truth too
    altitude_m = np.array([v.altitude_m for v in mission.vehicles])
    max_rate, airspeed = plan.max_yaw_rate_rps, plan.airspeed_mps
    est_pos_err: list[float] = []
    est_vel_err: list[float] = []
    gaps = Gaps(mission, plan.ids, outages) if outages else None
    command = np.zeros(len(x))

    bar = _progress(track.steps, mission.name) if progress else None
    for k, t in enumerate(track.t):
        if track.reported[k]:
            estimator.report(t, track.x[k] + track.noise_x[k], track.y[k] + track.noise_y[k])
        est = estimator.estimate(t)
        if k == 0:
            recorder.set_initial(initial_state(plan.ids, x, y, psi, airspeed, altitude_m,
                                               est.x_m, est.y_m, motion_offset_s))
        life.next_phase(x, y, est, t)
        life.try_engage(x, y, est, t)
        est_pos_err.append(math.hypot(est.x_m - track.x[k], est.y_m - track.y[k]))
        est_vel_err.append(math.hypot(est.vx_mps - track.vx[k], est.vy_mps - track.vy[k]))
        rates = life.rates(t, _step_through(gaps, x, y, psi, command, airspeed, est, t))
        command = np.minimum(np.maximum(rates.total_rps, -max_rate), max_rate)
        recorder.observe(t, x, y, psi, track.x[k], track.y[k], rates, command != rates.total_rps)
        x, y, psi = advance(x, y, psi, airspeed, command, dt)
        if bar is not None and k % 500 == 0:
            bar.update(min(500, track.steps - k))
    if bar is not None:
        bar.close()
    extra = _estimate_summary(seed, est_pos_err, est_vel_err, min(track.steps - 1, int(round(2.0 / dt))),
                              estimator.reports)
    return SimResult(recorder.report("simulate", extra), recorder.history, life.plan)


def _step_through(gaps: Gaps | None, x: np.ndarray, y: np.ndarray, psi: np.ndarray, command: np.ndarray,
                  airspeed: np.ndarray, est: TargetEstimate, t: float) -> Callable[[Plan], YawRates]:
    """The control step of one tick for any plan: through the radio gaps if there are any."""
    def rates(plan: Plan) -> YawRates:
        through = gaps.rates(plan, x, y, psi, command, airspeed, est, t) if gaps else None
        return step(plan, Snapshot(x, y, psi, est)) if through is None else through
    return rates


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
    def of(cls, mission: Mission, seed: int, motion_offset_s: float) -> "_TargetTrack":
        dt = mission.step_s
        steps = int(round(mission.duration_s / dt))
        times = np.arange(steps) * dt
        tx, ty, tvx, tvy = target_truth(mission.target, times, motion_offset_s)
        noise, reported = report_noise(mission.target.measurement, seed, steps, dt)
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
    from tqdm import tqdm  # shown only on runs long enough to need it (delay)
    return tqdm(total=total, desc=name, unit="step", delay=1.0, file=sys.stderr, leave=False)
