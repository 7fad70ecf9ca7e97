"""One flight's state between ticks (:class:`Flight`), one tick's snapshot (:class:`Sensed`),
and what is known of a vehicle's position (:class:`Seen`)."""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from ..estimation import Estimate, TargetEstimate, target_estimator
from ..lifecycle import FormationLife
from ..mav.vehicle import Vehicle, report_rows
from ..mission import Mission
from .air import AirSense
from .preflight import FlightLimits
from .schedule import Staggered, take_due
from .setpoints import AttitudeLoops

HEADING_PERIOD_S = 0.25     # the heading profile re-sends its command at 4 Hz of vehicle time
TIMESYNC_PERIOD_S = 5.0     # vehicle seconds between round-trip measurements (30 B each way)


class Seen(IntEnum):
    """What is known of a vehicle's position this tick; said to the log when it changes."""
    REPORTED = 0    # a report younger than ARC_HORIZON_S
    PREDICTED = 1   # older, its neighbours fly on a prediction of it
    DROPPED = 2     # too old even for that: out of its neighbours' formation terms


class Flight:
    """One flight's state between ticks: who is commanded, the loops' memory, what is due when."""

    def __init__(self, mission: Mission, vehicles: list[Vehicle], own: set[int],
                 limits: dict[int, dict[str, float]], t0: float, timesync_ids: list[int] | None = None):
        n = len(vehicles)
        self.vs, self.t0 = vehicles, t0
        self.reports = report_rows(vehicles)   # each vehicle's last reports, kept by its vehicle
        self.limits = FlightLimits.read(mission, limits)
        self.estimators = [target_estimator(t.model, t.accel_noise_mps2, t.measurement.noise_m)
                           for t in mission.all_targets]
        self.life: FormationLife | None = None   # from the first tick's positions
        self.air: AirSense | None = None         # the standoff law's wind and air velocities (runtime/air.py)
        self.own_mask = np.array([v.sysid in own for v in vehicles], dtype=bool)
        self.owned = np.flatnonzero(self.own_mask)   # their indices
        self.heading = np.array([s.profile == "heading" for s in mission.vehicles])
        self.turn_eff = np.array([s.airframe.turn_efficiency for s in mission.vehicles])
        self.airspeed_target = np.array([s.airspeed_mps for s in mission.vehicles])
        self.alt_target = np.array([s.altitude_m for s in mission.vehicles])
        self.loops = AttitudeLoops.zeros(n, self.limits.roll_tau_s + mission.step_s)  # plus a tick
        self.heading_loops = AttitudeLoops.zeros(n, self.limits.roll_tau_s + HEADING_PERIOD_S)
        self.setpoint_period = np.array([1.0 / s.telemetry.setpoint_hz for s in mission.vehicles])
        self.next_setpoint_t = np.full(n, -np.inf)
        self.next_heading_t = -np.inf
        self.timesync = Staggered(timesync_ids or [], t0, TIMESYNC_PERIOD_S)  # whose round trip is due when
        self.seen_before = np.full(n, Seen.REPORTED, dtype=int)  # only a vehicle stale at the first tick is said

    def setpoints_due(self, ks: np.ndarray, now: float) -> np.ndarray:
        """Those of vehicles ``ks`` (indices) whose setpoint is due: on each one's rate's own grid;
        a late tick sends at once and restarts it. Over arrays: 250 calls a tick cost 0.2 ms."""
        return take_due(self.next_setpoint_t, self.setpoint_period, ks, now)


@dataclass(frozen=True)
class Sensed:
    """One tick's snapshot: each vehicle as believed now (local frame), and the target estimate."""
    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    fresh: np.ndarray        # usable in its seekers' formation terms (reported, or predicted)
    age: np.ndarray          # of its last position report, s
    alt: np.ndarray
    airspeed: np.ndarray
    yaw_rate: np.ndarray     # NaN where no ATTITUDE has come
    turn: np.ndarray         # the same, 0 where unknown
    ground_speed: np.ndarray
    est: Estimate                 # what the step flies by: the target's, or each vehicle's own
    targets: list[TargetEstimate]  # every target's estimate, in the mission's order
