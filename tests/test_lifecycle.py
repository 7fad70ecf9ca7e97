"""The formation's life (plan, engagement, re-plan, recorder) and the controller's tick decisions,
without links: the same object simulate and run drive."""
from __future__ import annotations

import numpy as np

from mission_files import MISSIONS
from mavformation.lifecycle import FormationLife
from mavformation.mission import load_mission
from mavformation.runtime.controller import Flight
from mavformation.mav.vehicle import Vehicle
from mavformation.estimation import TargetEstimate

CYCLIC = MISSIONS / "fixed-wing" / "cyclic-three.yaml"
STILL = TargetEstimate(0.0, 0.0, 0.0, 0.0)


def ring(radius_m: float, bearings_deg=(0.0, 120.0, 240.0)):
    b = np.radians(bearings_deg)
    return radius_m * np.sin(b), radius_m * np.cos(b)


def test_tracking_alone_until_every_vehicle_is_within_engage_range_then_the_formation():
    m = load_mission(CYCLIC)   # orbits 100 m, engage_within_m 10
    x, y = ring(130.0)
    life = FormationLife(m, x, y, 0.0, 0.0, record_every=1)
    assert not life.engaged and not life.active.families and life.plan.families
    assert not life.try_engage(x, y, STILL, 5.0)          # 30 m off: not yet
    x, y = ring(105.0)
    assert life.try_engage(x, y, STILL, 9.0)              # 5 m off: now, order read here
    assert life.engaged and life.active is life.plan and life.active.families
    assert life.recorder.engaged_at_s == 9.0
    assert not life.try_engage(x, y, STILL, 10.0)         # once


def test_a_lost_vehicle_is_planned_out_and_the_others_keep_their_state():
    m = load_mission(CYCLIC)
    x, y = ring(100.0)
    life = FormationLife(m, x, y, 0.0, 0.0, record_every=1)
    life.without(frozenset({2}), x, y, STILL)
    assert list(life.plan.active) == [True, False, True]
    assert not life.engaged and not life.active.families   # still tracking only
    assert life.try_engage(x, y, STILL, 3.0)
    assert list(life.plan.active) == [True, False, True]   # engaging does not bring it back
    pairs = {(life.plan.ids[i], life.plan.ids[j]) for fam in life.plan.families
             for i, j in zip(fam.seeker, fam.sought)}
    assert pairs and all(2 not in p for p in pairs)


def _quiet(sysid):
    """A vehicle nothing was heard from, with no router: a Flight is built from such."""
    return Vehicle(sysid, None)  # type: ignore[arg-type]


def test_setpoints_keep_their_own_grid_and_a_late_tick_restarts_it():
    m = load_mission(CYCLIC)   # control 20 Hz, setpoints 4 Hz
    f = Flight(m, [_quiet(v.id) for v in m.vehicles], {1, 2, 3}, {}, 0.0)
    def due(t):  # vehicle 0's setpoint due at t
        return f.setpoints_due(np.array([0]), t).tolist() == [0]
    sent = [round(t, 2) for t in np.arange(0, 1.0, m.step_s) if due(t)]
    assert sent == [0.0, 0.25, 0.5, 0.75]
    assert due(1.6) and not due(1.8) and due(1.85)


def test_flight_limits_default_to_arduplanes_where_preflight_read_nothing():
    m = load_mission(CYCLIC)
    f = Flight(m, [_quiet(v.id) for v in m.vehicles], {1}, {1: {"roll_limit_deg": 30.0, "trim_throttle": 0.5}}, 0.0)
    assert np.degrees(f.limits.roll_limit_rad).round(3).tolist() == [30.0, 45.0, 45.0]   # the smaller
    assert f.limits.trim_throttle.tolist() == [0.5, 0.45, 0.45]
    assert f.owned.tolist() == [0] and f.own_mask.tolist() == [True, False, False]
