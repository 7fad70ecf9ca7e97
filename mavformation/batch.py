"""Many seeds of one mission flown together: every seed's state on a leading array axis.

The same flight as :func:`mavformation.simulate.simulate` for each seed, bit for bit: the
one control step (step.py) on (S, n) arrays, the one filter (estimation.py) on (S,)
arrays, and each seed's own plan, engagement and recorder. This holds because numpy's
elementwise results do not depend on an array's shape, every sum is added in the single
run's order (laws/formation.py ``sum_per_agent``), and where numpy and Python's ``math``
differ in the last bit (hypot, atan2, power) the batched path calls ``math`` per element.
The wind (steady and gusts, the same truth each tick as simulate's) is flown under the paper's
law. Not batched: radio outages and ``--starts-from`` (``simulate`` flies those alone), phases,
several targets, the standoff law (its airspeed, the wind as estimated) and the manoeuvre
target filter: :class:`NotBatchable` says so, and ``sweep`` flies those seed by seed.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from .estimation import SeedEstimates, SeedEstimator
from .lifecycle import FormationLife
from .mission import Mission
from .model import advance
from .plan import LinkFamily, Plan
from .report import initial_state
from .simulate import SimResult, _Air, _estimate_summary
from .spawn import initial_poses
from .step import Snapshot, YawRates, step
from .target import report_noise, target_truth

TICKS_BUFFERED = 256  # ticks held per seed before they go to the seeds' recorders
# The recorders' block: a report does not depend on where blocks end (only on where the
# plan changes, which flushes), and at 1024 a batch's recorders cost 40 % less than at 256
RECORD_BLOCK = 1024
_LINK_FIELDS = ("seeker", "sought", "virtual", "gain", "setpoint", "cv")


class NotBatchable(ValueError):
    """Seeds whose plans (or missions) differ in more than the batched step can stack."""


def _check_like(plan: Plan, ref: Plan) -> None:
    """``plan`` stacks beside ``ref``: the same agents and laws, links differing only in whom
    they join and their set-points (what a pursuit order read at engagement changes)."""
    same = (plan.ids == ref.ids and plan.k1 == ref.k1 and plan.k2 == ref.k2 and plan.avoidance == ref.avoidance
            and all(np.array_equal(getattr(plan, f), getattr(ref, f))
                    for f in ("orbit_m", "airspeed_mps", "max_yaw_rate_rps", "active", "band"))
            and [(f.kind, len(f.seeker)) for f in plan.families] == [(f.kind, len(f.seeker)) for f in ref.families]
            and [(g.kappa, g.virtual, len(g.members)) for g in plan.all_to_all]
            == [(g.kappa, g.virtual, len(g.members)) for g in ref.all_to_all])
    if not same:
        raise NotBatchable("the seeds' plans differ in more than their links' ends and set-points")


def _stacked_scale(families: Sequence[LinkFamily]) -> np.ndarray | None:
    """Eq. (11)'s scales per seed; NaN rows for a seed whose plan has no virtual link (step.py)."""
    if all(f.virtual_scale is None for f in families):
        return None
    return np.stack([np.full(len(f.seeker), np.nan) if f.virtual_scale is None else f.virtual_scale
                     for f in families])


def _flat(rows: np.ndarray, n: int) -> np.ndarray:
    """Per-seed agent indices (S, L) into the raveled (S, n) arrays: seed s's agent k is s n + k."""
    return rows + n * np.arange(len(rows))[:, None]


def _stack_family(families: Sequence[LinkFamily], n: int) -> LinkFamily:
    """One family of every seed's plan, its arrays (S, L), its agent indices flat."""
    rows = {f: np.stack([getattr(fam, f) for fam in families]) for f in _LINK_FIELDS}
    return LinkFamily(families[0].kind, _flat(rows["seeker"], n), _flat(rows["sought"], n), rows["virtual"],
                      rows["gain"], rows["setpoint"], rows["cv"], _stacked_scale(families))


def stack_plans(plans: Sequence[Plan]) -> Plan:
    """The seeds' plans as one Plan for the batched step: link arrays (S, L), members (S, m),
    agent indices flat into the raveled (S, n) arrays (laws/geometry.py ``at``).

    What step() does not read (links for reports, layer orders) is the first seed's:
    each seed's recorder judges by its own plan.
    """
    ref = plans[0]
    for p in plans[1:]:
        _check_like(p, ref)
    families = tuple(_stack_family([p.families[k] for p in plans], ref.n) for k in range(len(ref.families)))
    groups = tuple(replace(grp, members=_flat(np.stack([p.all_to_all[k].members for p in plans]), ref.n))
                   for k, grp in enumerate(ref.all_to_all))
    return replace(ref, families=families, all_to_all=groups)


class SeedPlans:
    """Each seed's plan and all of them stacked (:func:`stack_plans`), a seed's rows
    rewritten in place when its plan changes (its formation engaging)."""

    def __init__(self, plans: Sequence[Plan]):
        self.plans = list(plans)
        self.stacked = stack_plans(self.plans)

    def set(self, seed: int, plan: Plan) -> None:
        _check_like(plan, self.plans[0])
        self.plans[seed] = plan
        for k, fam in enumerate(plan.families):
            into = self.stacked.families[k]
            if into.virtual_scale is None and fam.virtual_scale is not None:
                self.stacked = stack_plans(self.plans)  # the first virtual link: the others' NaN rows too
                return
            for f in _LINK_FIELDS:
                getattr(into, f)[seed] = getattr(fam, f)
            into.seeker[seed] += seed * plan.n  # flat, as stack_plans makes them
            into.sought[seed] += seed * plan.n
            if into.virtual_scale is not None:
                into.virtual_scale[seed] = np.nan if fam.virtual_scale is None else fam.virtual_scale
        for k, grp in enumerate(plan.all_to_all):
            self.stacked.all_to_all[k].members[seed] = grp.members + seed * plan.n


@dataclass(frozen=True)
class _Tracks:
    """The target on every tick: its truth (the same for every seed), each seed's report noise
    and whether each report is sent, (ticks, S)."""
    t: list[float]
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    noise_x: np.ndarray
    noise_y: np.ndarray
    sent: np.ndarray

    @classmethod
    def of(cls, mission: Mission, seeds: Sequence[int]) -> "_Tracks":
        dt = mission.step_s
        steps = int(round(mission.duration_s / dt))
        times = np.arange(steps) * dt
        tx, ty, tvx, tvy = target_truth(mission.target, times, 0.0)
        draws = [report_noise(mission.target.measurement, s, steps, dt) for s in seeds]
        noise = np.stack([n for n, _ in draws], axis=1)  # (ticks, S, 2)
        sent = np.stack([r for _, r in draws], axis=1)
        return cls(times.tolist(), tx, ty, tvx, tvy, np.ascontiguousarray(noise[:, :, 0]),
                   np.ascontiguousarray(noise[:, :, 1]), sent)


class _Ticks:
    """The last ticks of every seed, handed to each seed's recorder in blocks
    (:meth:`Recorder.observe_ticks`); a seed's own ticks go early when its plan changes,
    as the single run's recorder judges the ticks before engagement by the plan before."""

    def __init__(self, lives: Sequence[FormationLife], n: int, size: int = TICKS_BUFFERED):
        seeds = len(lives)
        self.lives, self.size, self.fill = lives, size, 0
        self.fed = np.zeros(seeds, dtype=np.intp)  # per seed: rows already with its recorder
        self.t, self.tx, self.ty = np.zeros(size), np.zeros(size), np.zeros(size)
        self.x, self.y, self.psi, self.u_c, self.u_a, self.u = (np.zeros((size, seeds, n)) for _ in range(6))
        self.sat = np.zeros((size, seeds, n), dtype=bool)

    def add(self, t: float, tx: float, ty: float, x: np.ndarray, y: np.ndarray, psi: np.ndarray,
            rates: YawRates, saturated: np.ndarray) -> None:
        r = self.fill
        self.t[r], self.tx[r], self.ty[r] = t, tx, ty
        self.x[r], self.y[r], self.psi[r], self.sat[r] = x, y, psi, saturated
        self.u_c[r], self.u_a[r], self.u[r] = rates.formation_rps, rates.avoidance_rps, rates.total_rps
        self.fill += 1
        if self.fill == self.size:
            self.flush()

    def feed(self, s: int) -> None:
        """Seed ``s``'s buffered ticks not yet with its recorder, to it."""
        rows = slice(int(self.fed[s]), self.fill)
        self.lives[s].recorder.observe_ticks(self.t[rows], self.x[rows, s], self.y[rows, s], self.psi[rows, s],
                                             self.tx[rows], self.ty[rows], self.u_c[rows, s], self.u_a[rows, s],
                                             self.u[rows, s], self.sat[rows, s])
        self.fed[s] = self.fill

    def flush(self) -> None:
        for s in range(len(self.lives)):
            self.feed(s)
        self.fill = 0
        self.fed[:] = 0


def _same_but_starts(mission: Mission) -> Mission:
    """What must be equal for missions to fly as one batch: all but the vehicles' starts."""
    return replace(mission, spawn=None, vehicles=tuple(replace(v, start=None) for v in mission.vehicles))


class _Flight:
    """Every seed's state between ticks: poses (S, n), the plans, the filter, the lives."""

    def __init__(self, runs: Sequence[tuple[Mission, int]], record_every: int):
        mission = self.mission = runs[0][0]
        if any(_same_but_starts(m) != _same_but_starts(mission) for m, _ in runs[1:]):
            raise NotBatchable("the missions differ in more than their vehicles' starts")
        if mission.phases or len(mission.all_targets) > 1:  # the batched tick flies one formation about one target
            raise NotBatchable("a mission with phases or several targets flies seed by seed")
        if mission.tracking.law != "paper":  # its airspeeds and wind estimate are simulate's alone
            raise NotBatchable(f"the {mission.tracking.law} range law flies seed by seed")
        if mission.target.model != "velocity":  # SeedEstimator is the constant-velocity filter
            raise NotBatchable(f"a target filter with {mission.target.model} flies seed by seed")
        self.seeds = [s for _, s in runs]
        self.track = tr = _Tracks.of(mission, self.seeds)
        tx0, ty0 = float(tr.x[0]), float(tr.y[0])
        poses = [initial_poses(m, tx0, ty0) for m, _ in runs]
        self.x, self.y, self.psi = (np.stack([p[c] for p in poses]) for c in range(3))
        self.lives = [FormationLife(m, p[0].copy(), p[1].copy(), tx0, ty0, record_every, RECORD_BLOCK)
                      for (m, _), p in zip(runs, poses)]
        for life in self.lives:  # judge ranges on the truth too
            life.recorder.observe_target_track(np.arange(len(tr.t)) * mission.step_s, tr.x, tr.y)
        self.plans = SeedPlans([life.plan for life in self.lives])
        self.engaged = np.array([life.engaged for life in self.lives])
        self.estimator = SeedEstimator(len(runs), mission.target.accel_noise_mps2, mission.target.measurement.noise_m)
        self.ticks = _Ticks(self.lives, len(mission.vehicles))
        self.est_err = np.zeros((4, len(runs), len(tr.t)))  # est - truth: x, y, vx, vy; a seed's row contiguous
        self.air = _Air(mission, len(tr.t))  # the wind's truth: the mission's own seed, every run's the same

    def start(self, est: SeedEstimates) -> None:
        """The first tick's state into every report's ``initial`` block."""
        plan, altitude = self.plans.stacked, np.array([v.altitude_m for v in self.mission.vehicles])
        for s, life in enumerate(self.lives):
            e = est.of(s)
            life.recorder.set_initial(initial_state(plan.ids, self.x[s], self.y[s], self.psi[s], plan.airspeed_mps,
                                                    altitude, e.x_m, e.y_m, 0.0))

    def try_engage(self, est: SeedEstimates, t: float) -> None:
        """Engage the seeds whose vehicles are all on their orbits now (Engagement.ready, per seed)."""
        plan = self.plans.stacked
        rng = np.hypot(self.x - est.x_m, self.y - est.y_m)
        ready = np.all((np.abs(rng - plan.orbit_m) <= self.mission.engage_within_m) | ~plan.active, axis=1)
        for s in np.nonzero(ready & ~self.engaged)[0].tolist():
            self.ticks.feed(s)  # its ticks so far are judged by the plan before
            if not self.lives[s].try_engage(self.x[s].copy(), self.y[s].copy(), est.of(s), t):
                raise RuntimeError(f"seed {self.seeds[s]}: ready here, not in its own engagement")
            self.plans.set(s, self.lives[s].plan)
            self.engaged[s] = True

    def tick(self, k: int, t: float) -> None:
        """One tick of every seed: reports, estimate, engagement, the step, the recorder, the move."""
        tr, est_err = self.track, self.est_err
        if tr.sent[k].any():
            self.estimator.report(tr.sent[k], t, tr.x[k] + tr.noise_x[k], tr.y[k] + tr.noise_y[k])
        est = self.estimator.estimate(t)
        if k == 0:
            self.start(est)
        if not self.engaged.all():
            self.try_engage(est, t)
        est_err[0, :, k], est_err[1, :, k] = est.x_m[:, 0] - tr.x[k], est.y_m[:, 0] - tr.y[k]
        est_err[2, :, k], est_err[3, :, k] = est.vx_mps[:, 0] - tr.vx[k], est.vy_mps[:, 0] - tr.vy[k]
        plan = self.plans.stacked
        rates = step(plan, Snapshot(self.x, self.y, self.psi, est), self.engaged)
        rate_max = plan.max_yaw_rate_rps
        command = np.minimum(np.maximum(rates.total_rps, -rate_max), rate_max)
        self.ticks.add(t, float(tr.x[k]), float(tr.y[k]), self.x, self.y, self.psi, rates,
                       command != rates.total_rps)
        self.x, self.y, self.psi = advance(self.x, self.y, self.psi, plan.airspeed_mps, command, self.mission.step_s,
                                           *self.air.at(k))

    def results(self) -> list[SimResult]:
        """Each seed's report, history and final plan, as its own ``simulate`` returns them."""
        self.ticks.flush()
        dt, steps = self.mission.step_s, len(self.track.t)
        settle = min(steps - 1, int(round(2.0 / dt)))
        out = []
        for s, (seed, life) in enumerate(zip(self.seeds, self.lives)):
            ex, ey, evx, evy = (self.est_err[c, s].tolist() for c in range(4))
            pos, vel = list(map(math.hypot, ex, ey)), list(map(math.hypot, evx, evy))  # math's, as simulate's
            extra = _estimate_summary(seed, pos, vel, settle, int(self.estimator.reports[s]))
            extra.update(self.air.summary(self.lives[s].plan.ids, settle))
            out.append(SimResult(life.recorder.report("simulate", extra), life.recorder.history, life.plan))
        return out


def simulate_batch(runs: Sequence[tuple[Mission, int]], record_dt_s: float = 0.05) -> list[SimResult]:
    """``simulate(m, seed=s)`` for every (m, s) of ``runs``, flown together; the same results.

    The missions may differ only in their vehicles' starts (a spawn seed); else NotBatchable.
    """
    if not runs:
        return []
    flight = _Flight(runs, record_every=int(round(record_dt_s / runs[0][0].step_s)))
    for k, t in enumerate(flight.track.t):
        flight.tick(k, t)
    return flight.results()


def simulate_seeds(mission: Mission, seeds: Sequence[int], record_dt_s: float = 0.05) -> list[SimResult]:
    """``simulate(mission.with_seed(s), seed=s)`` for every seed: random starts and noise per seed."""
    return simulate_batch([(mission.with_seed(s), s) for s in seeds], record_dt_s)
