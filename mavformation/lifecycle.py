"""The formation's life, written once for ``simulate`` and ``run``.

A plan from the first positions; tracking alone until every vehicle is on its
orbit, then the formation engages (its pursuit order read there); a re-plan
without a vehicle that is lost; the phases of a mission that changes formation in
flight; and the recorder that judges all of it. The offline loop and the
controller's tick both drive one :class:`FormationLife`.

A phase switch is bumpless: for the phase's ``transition_s`` the yaw rate flown is
blended from the old plan's to the new one's with a smoothstep weight, so the command
(and the bank set from it) moves no faster than the difference over the span.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .estimation import AgentTargets, Estimate, TargetEstimate
from .mission import Mission
from .plan import Plan, make_plan
from .report import Recorder
from .step import YawRates

PHASE_CHECK_S = 1.0  # how often a phase waiting for "settled" asks the recorder (a flush each time)
REGROUP_S = 5.0      # a group joining another target is blended over this (a phase's own transition_s if any)


def on_orbits(x_m: np.ndarray, y_m: np.ndarray, target_x_m: Any, target_y_m: Any, orbit_m: np.ndarray,
              within_m: float, active: np.ndarray) -> Any:
    """Every vehicle flying this plan within ``within_m`` of its orbit (compiled.py calls it too)."""
    rng = np.hypot(x_m - target_x_m, y_m - target_y_m)
    return np.all((np.abs(rng - orbit_m) <= within_m) | ~active)


class Engagement:
    """When the formation laws switch on: once every vehicle is on its orbit.

    Before that only tracking (and avoidance) fly, so that the pursuit order is
    read from the vehicles' places on their orbits, not from where they started.
    """

    def __init__(self, mission: Mission, from_s: float = 0.0):
        self.within_m = mission.engage_within_m
        self.engaged_at_s: float | None = None if mission.layers else from_s

    @property
    def engaged(self) -> bool:
        return self.engaged_at_s is not None

    def before(self, plan: Plan) -> Plan:
        """The plan to fly until engagement: no formation links."""
        return replace(plan, families=(), all_to_all=()) if not self.engaged else plan

    def ready(self, x_m: np.ndarray, y_m: np.ndarray, target: Estimate, plan: Plan) -> bool:
        return bool(on_orbits(x_m, y_m, target.x_m, target.y_m, plan.orbit_m, self.within_m, plan.active))

    def try_engage(self, mission: Mission, x_m: np.ndarray, y_m: np.ndarray, target: Estimate,
                   plan: Plan, t_s: float) -> Plan | None:
        """The plan to fly from now on if the formation engages now (order read here), else None."""
        if self.engaged or not self.ready(x_m, y_m, target, plan):
            return None
        self.engaged_at_s = t_s
        lost = frozenset(vid for vid, a in zip(plan.ids, plan.active) if not a)
        return make_plan(mission, x_m, y_m, target.x_m, target.y_m, without=lost,
                         target_of=tuple(int(k) for k in plan.target_of))


@dataclass(frozen=True)
class Fade:
    """A plan switched to at ``from_s``, faded in over ``span_s``."""
    plan: Plan
    from_s: float
    span_s: float

    def weight(self, t_s: float) -> float:
        """Its share at ``t_s``: smoothstep, 0 at the switch and 1 after the span."""
        a = min(max((t_s - self.from_s) / self.span_s, 0.0), 1.0) if self.span_s > 0 else 1.0
        return a * a * (3.0 - 2.0 * a)


class PhaseTrim:
    """The standoff law's phase channel made proportional-integral (``tracking.phase_trim_s``).

    Flown by airspeed, the formation term u_c is a proportional phase loop: a vehicle that flies
    1 % faster or slower than asked holds its place only where u_c makes up the 1 %, so a chain
    settles that far from its set-point. On four ArduPlane SITL (fig6-two-orbits-arduplane,
    2026-12-24) each aircraft flew 0.1-0.8 % off its commanded true airspeed (its EAS2TAS grows
    with its altitude, the mission's is one number) and the chain sat 0.9-2.1 deg wide of 38.9.
    Each vehicle's u_c, integrated over ``phase_trim_s``, becomes a trim of its rate around the
    target. It is bounded by ``TRIM_LIMIT`` of the nominal rate, and held while the vehicle's
    airspeed command is on its band's edge or its u_c is beyond that bound: a reform's large terms
    (engagement, a phase's switch) are the proportional loop's work, and integrating them left
    phases-three's last ring 2.2 deg off where it had flown 0.6 (simulate).
    """

    TRIM_LIMIT = 0.02

    def __init__(self, mission: Mission, n: int):
        self.tau_s = mission.tracking.phase_trim_s if mission.tracking.law == "standoff" else 0.0
        self.rps = np.zeros(n)
        self._t_s: float | None = None

    def flown(self, plan: Plan) -> Plan:
        """``plan`` with the trim in it (itself where there is none)."""
        return plan if self.tau_s <= 0.0 else replace(plan, phase_trim_rps=self.rps)

    def update(self, t_s: float, plan: Plan, out: YawRates) -> None:
        """Integrate this tick's u_c where the airspeed command is free to move."""
        dt = 0.0 if self._t_s is None else t_s - self._t_s
        self._t_s = t_s
        if self.tau_s <= 0.0 or dt <= 0.0 or out.airspeed_cmd_mps is None:
            return
        limit = self.TRIM_LIMIT * plan.airspeed_mps / plan.orbit_m
        free = plan.inside_band(out.airspeed_cmd_mps) & plan.active & (np.abs(out.formation_rps) < limit)
        grown = self.rps + out.formation_rps * (dt / self.tau_s)
        self.rps = np.where(free, np.clip(grown, -limit, limit), self.rps)


def blended(old: YawRates, new: YawRates, w: float) -> YawRates:
    """``old`` and ``new`` mixed, ``w`` of the new (ranges and bearings are the same in both)."""
    def mix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return (1.0 - w) * a + w * b
    safety = (new.safety_rps if old.safety_rps is None or new.safety_rps is None
              else mix(old.safety_rps, new.safety_rps))  # a filter's change on one side only: the new side's
    return replace(new, tracking_rps=mix(old.tracking_rps, new.tracking_rps),
                   formation_rps=mix(old.formation_rps, new.formation_rps),
                   avoidance_rps=mix(old.avoidance_rps, new.avoidance_rps),
                   total_rps=mix(old.total_rps, new.total_rps), safety_rps=safety)


class FormationLife:
    """Plan, engagement, phases, re-plan and recorder of one flight.

    ``plan`` is the formation as planned (all links); ``active`` the plan flown now
    (no formation links before engagement); ``flying`` the mission as the current
    phase flies it (its layers and orbits).
    """

    def __init__(self, mission: Mission, x_m: np.ndarray, y_m: np.ndarray, target_x_m: float | np.ndarray,
                 target_y_m: float | np.ndarray, record_every: int, record_block: int = 256):
        self.mission = mission
        self.phase = 0
        self.phase_from_s = 0.0
        self.flying = mission.in_phase(0)
        self.lost: frozenset[int] = frozenset()
        self.joined: dict[int, int] = {}             # a lost target -> the target its group tracks now
        self.held: dict[int, TargetEstimate] = {}    # a lost target -> its last estimate, held still (loiter)
        self.fades: list[Fade] = []  # plans still fading in, oldest first, after the one they fade from
        self._faded_from: Plan | None = None
        self._next_check_s = PHASE_CHECK_S
        self.engagement = Engagement(self.flying)
        self.plan: Plan = make_plan(self.flying, x_m, y_m, target_x_m, target_y_m)
        self.recorder = Recorder(mission, self.plan, record_every=record_every, block=record_block)
        self.active: Plan = self.engagement.before(self.plan)
        self.trim = PhaseTrim(mission, len(x_m))
        if self.engagement.engaged:  # no formation layers: tracking alone, engaged from the start
            self.recorder.set_plan(self.plan, 0.0)

    @property
    def engaged(self) -> bool:
        return self.engagement.engaged

    @property
    def phase_label(self) -> str:
        """The phase flying now, for the live view and the map ("" without phases)."""
        if not self.mission.phases:
            return ""
        return f"phase {self.mission.phases[self.phase].name} ({self.phase + 1}/{len(self.mission.phases)})"

    def with_phase(self, state: str) -> str:
        """A formation state for the live view and the map, with the phase flying, if any."""
        return f"{self.phase_label}: {state}" if self.phase_label else state

    def try_engage(self, x_m: np.ndarray, y_m: np.ndarray, target: Estimate, t_s: float) -> bool:
        """Engage now if every vehicle is on its orbit; True if it just did."""
        before = self.active
        engaged = self.engagement.try_engage(self.flying, x_m, y_m, target, self.plan, t_s)
        if engaged is None:
            return False
        self.active = self.plan = engaged
        self.recorder.set_plan(engaged, t_s)
        if self.phase > 0:  # a later phase's links fade in too
            self._fade_from(before, t_s)
        return True

    def without(self, lost: frozenset[int], x_m: np.ndarray, y_m: np.ndarray, target: Estimate) -> None:
        """The others re-form without the ``lost`` vehicles (their links re-planned around them)."""
        self.lost = lost
        self.fades, self._faded_from = [], None  # the old plans still count on them
        self._replan(x_m, y_m, target.x_m, target.y_m)

    def _replan(self, x_m: np.ndarray, y_m: np.ndarray, target_x_m: float | np.ndarray,
                target_y_m: float | np.ndarray) -> None:
        """The phase's plan again, without the lost vehicles and with each group's target now,
        flown at once if engaged (else its tracking alone) and judged from here on."""
        self.plan = make_plan(self.flying, x_m, y_m, target_x_m, target_y_m, without=self.lost,
                              target_of=self._target_of())
        self.active = self.plan if self.engaged else self.engagement.before(self.plan)
        self.recorder.set_plan(self.plan, self.engagement.engaged_at_s)

    def next_phase(self, x_m: np.ndarray, y_m: np.ndarray, target: Estimate, t_s: float) -> str | None:
        """Switch to the next phase if its start has come: how it came ("at 60 s", "settled", "timeout"), or None."""
        why = self._phase_due(t_s)
        if why is None:
            return None
        before = self.active
        nxt = self.mission.phases[self.phase + 1]
        # judged on the span it held if it ended by settling (the same test as the verdict's), else window_s
        self.recorder.end_phase(t_s, why, nxt.settled_for_s if why == "settled" else self.mission.window_s)
        self.phase += 1
        self.phase_from_s = t_s
        self.flying = self.mission.in_phase(self.phase)
        self.engagement = Engagement(self.flying, t_s)
        self.plan = make_plan(self.flying, x_m, y_m, target.x_m, target.y_m, without=self.lost,
                              target_of=self._target_of())
        self.recorder.begin_phase(self.mission.phases[self.phase].name, self.flying, self.plan)
        self.active = self.engagement.before(self.plan)
        if self.engagement.engaged:
            self.recorder.set_plan(self.plan, t_s)
        self._fade_from(before, t_s)
        return why

    def _phase_due(self, t_s: float) -> str | None:
        phases = self.mission.phases
        if self.phase + 1 >= len(phases):
            return None
        nxt = phases[self.phase + 1]
        if nxt.start == "at":
            return f"at {nxt.at_s:g} s" if t_s >= nxt.at_s - 1e-9 else None
        if nxt.timeout_s is not None and t_s >= self.phase_from_s + nxt.timeout_s - 1e-9:
            return "timeout"
        if t_s < self._next_check_s:
            return None
        self._next_check_s = t_s + PHASE_CHECK_S
        return "settled" if self.recorder.holds_over(t_s, nxt.settled_for_s) else None

    def _target_of(self) -> tuple[int, ...]:
        """Each vehicle's target as the phase's layers say, a lost target's group on the one it joined."""
        out = []
        for k in self.flying.target_of():
            while k in self.joined:
                k = self.joined[k]
            out.append(k)
        return tuple(out)

    def effective(self, estimates: list[TargetEstimate]) -> list[TargetEstimate]:
        """The estimates the formation flies by: a loitering group's target held where it was last estimated."""
        return [self.held.get(k, e) for k, e in enumerate(estimates)]

    def target_lost(self, k: int, alive: list[bool], estimates: list[TargetEstimate], x_m: np.ndarray,
                    y_m: np.ndarray, t_s: float) -> str:
        """Target ``k`` stopped reporting: its group joins the nearest target still reporting
        ("join", re-planned there, blended) or circles its last estimate held still ("loiter",
        or when no other is left). What was done, for the log."""
        others = [j for j, ok in enumerate(alive) if ok and j != k and j not in self.joined]
        lost = estimates[k]
        if self.mission.all_targets[k].on_lost == "join" and others:
            j = min(others, key=lambda o: np.hypot(estimates[o].x_m - lost.x_m, estimates[o].y_m - lost.y_m))
            self.joined[k] = j
            before = self.active
            self._replan(x_m, y_m, *self._positions(estimates))
            self._fade_from(before, t_s)
            return f"its group joins {self.mission.all_targets[j].name}"
        self.held[k] = TargetEstimate(lost.x_m, lost.y_m, 0.0, 0.0)
        self.recorder.loiter(k, t_s)
        return "its group circles its last estimate, held still"

    def _positions(self, estimates: list[TargetEstimate]) -> tuple[np.ndarray, np.ndarray]:
        at = AgentTargets.of(self.effective(estimates), np.array(self._target_of()))
        return at.x_m, at.y_m

    def _fade_from(self, plan: Plan, t_s: float) -> None:
        """Fade from ``plan`` (or from the fades still running) to the plan active now."""
        span = self.mission.phases[self.phase].transition_s if self.mission.phases else REGROUP_S
        if span <= 0:
            self.fades, self._faded_from = [], None
            return
        if not self.fades:
            self._faded_from = plan
        if self.fades and self.fades[-1].from_s == t_s:  # engaged on the tick it switched: one fade
            self.fades[-1] = Fade(self.active, t_s, span)
        else:
            self.fades.append(Fade(self.active, t_s, span))

    def rates(self, t_s: float, compute: Callable[[Plan], YawRates]) -> YawRates:
        """``compute`` on the plan flown now; during switches, blended from the plans before it."""
        done = [k for k, f in enumerate(self.fades) if f.weight(t_s) >= 1.0]
        if done:  # faded in: what it faded from no longer counts
            self._faded_from = self.fades[done[-1]].plan
            self.fades = self.fades[done[-1] + 1:]
        fly = self.trim.flown
        if not self.fades or self._faded_from is None:
            out = compute(fly(self.active))
        else:
            out = compute(fly(self._faded_from))
            for f in self.fades:
                out = blended(out, compute(fly(f.plan)), f.weight(t_s))
        self.trim.update(t_s, self.active, out)
        return out
