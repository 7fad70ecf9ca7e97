"""The formation's life, written once for ``simulate`` and ``run``.

A plan from the first positions; tracking alone until every vehicle is on its
orbit, then the formation engages (its pursuit order read there); a re-plan
without a vehicle that is lost; and the recorder that judges all of it. The
offline loop and the controller's tick both drive one :class:`FormationLife`.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .estimation import TargetEstimate
from .mission import Mission
from .plan import Plan, make_plan
from .report import Recorder


class Engagement:
    """When the formation laws switch on: once every vehicle is on its orbit.

    Before that only tracking (and avoidance) fly, so that the pursuit order is
    read from the vehicles' places on their orbits, not from where they started.
    """

    def __init__(self, mission: Mission):
        self.within_m = mission.engage_within_m
        self.engaged_at_s: float | None = None if mission.layers else 0.0

    @property
    def engaged(self) -> bool:
        return self.engaged_at_s is not None

    def before(self, plan: Plan) -> Plan:
        """The plan to fly until engagement: no formation links."""
        return replace(plan, families=(), all_to_all=()) if not self.engaged else plan

    def ready(self, x_m: np.ndarray, y_m: np.ndarray, target: TargetEstimate, plan: Plan) -> bool:
        rng = np.hypot(x_m - target.x_m, y_m - target.y_m)
        return bool(np.all((np.abs(rng - plan.orbit_m) <= self.within_m) | ~plan.active))

    def try_engage(self, mission: Mission, x_m: np.ndarray, y_m: np.ndarray, target: TargetEstimate,
                   plan: Plan, t_s: float) -> Plan | None:
        """The plan to fly from now on if the formation engages now (order read here), else None."""
        if self.engaged or not self.ready(x_m, y_m, target, plan):
            return None
        self.engaged_at_s = t_s
        lost = frozenset(vid for vid, a in zip(plan.ids, plan.active) if not a)
        return make_plan(mission, x_m, y_m, target.x_m, target.y_m, without=lost)


class FormationLife:
    """Plan, engagement, re-plan and recorder of one flight.

    ``plan`` is the formation as planned (all links); ``active`` the plan flown now
    (no formation links before engagement).
    """

    def __init__(self, mission: Mission, x_m: np.ndarray, y_m: np.ndarray, target_x_m: float,
                 target_y_m: float, record_every: int, record_block: int = 256):
        self.mission = mission
        self.engagement = Engagement(mission)
        self.plan: Plan = make_plan(mission, x_m, y_m, target_x_m, target_y_m)
        self.recorder = Recorder(mission, self.plan, record_every=record_every, block=record_block)
        self.active: Plan = self.engagement.before(self.plan)
        if self.engagement.engaged:  # no formation layers: tracking alone, engaged from the start
            self.recorder.set_plan(self.plan, 0.0)

    @property
    def engaged(self) -> bool:
        return self.engagement.engaged

    def try_engage(self, x_m: np.ndarray, y_m: np.ndarray, target: TargetEstimate, t_s: float) -> bool:
        """Engage now if every vehicle is on its orbit; True if it just did."""
        engaged = self.engagement.try_engage(self.mission, x_m, y_m, target, self.plan, t_s)
        if engaged is None:
            return False
        self.active = self.plan = engaged
        self.recorder.set_plan(engaged, t_s)
        return True

    def without(self, lost: frozenset[int], x_m: np.ndarray, y_m: np.ndarray, target: TargetEstimate) -> None:
        """The others re-form without the ``lost`` vehicles (their links re-planned around them)."""
        self.plan = make_plan(self.mission, x_m, y_m, target.x_m, target.y_m, without=lost)
        self.active = self.plan if self.engaged else self.engagement.before(self.plan)
        self.recorder.set_plan(self.plan, self.engagement.engaged_at_s)
