"""The formation's life, written once for ``simulate`` and ``run``.

A plan from the first positions; tracking alone until every vehicle is on its
orbit, then the formation engages (its pursuit order read there); a re-plan
without a vehicle that is lost; and the recorder that judges all of it. The
offline loop and the controller's tick both drive one :class:`FormationLife`.
"""
from __future__ import annotations

import numpy as np

from .mission import Mission
from .plan import Engagement, Plan, make_plan
from .report import Recorder
from .step import TargetEstimate


class FormationLife:
    """Plan, engagement, re-plan and recorder of one flight.

    ``plan`` is the formation as planned (all links); ``active`` the plan flown now
    (no formation links before engagement).
    """

    def __init__(self, mission: Mission, x_m: np.ndarray, y_m: np.ndarray, target_x_m: float,
                 target_y_m: float, record_every: int):
        self.mission = mission
        self.engagement = Engagement(mission)
        self.plan: Plan = make_plan(mission, x_m, y_m, target_x_m, target_y_m)
        self.recorder = Recorder(mission, self.plan, record_every=record_every)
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
