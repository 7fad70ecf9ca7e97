"""Who seeks whom: pursuit order from the vehicles' places, intended geometry."""
import math

import numpy as np
import pytest

from mavformation.mission import parse_mission
from mavformation.plan import intended_angle_for_beta0, make_plan


def mission(law, order="angular", extra=""):
    return parse_mission({
        "duration_s": 10,
        "vehicles": [{"id": i, "orbit_m": 15, "airspeed_mps": 30, "roll_limit_deg": 85,
                      "start": {"x_m": 0, "y_m": 0, "heading_deg": 0}} for i in range(1, 6)],
        "target": {"motion": [{"duration_s": 10, "speed_mps": 0, "heading_deg": 0}]},
        "formation": {"layers": [dict({"name": "L", "law": law, "members": [1, 2, 3, 4, 5], "order": order},
                                      **({"separation_m": 10} if law.startswith("chain") else {}))]},
    }, "t.yaml")


def positions(bearings_deg):
    b = np.radians(bearings_deg)
    return 20 * np.sin(b), 20 * np.cos(b)


def test_cyclic_follows_angular_order_not_file_order():
    # ids 1..5 placed at bearings that wind twice in file order
    x, y = positions([0, 144, 288, 72, 216])
    plan = make_plan(mission("cyclic"), x, y, 0.0, 0.0)
    order = plan.layer_orders["L"]
    b = {vid: d for vid, d in zip(range(1, 6), [0, 144, 288, 72, 216])}
    # each member seeks the one listed before it, which must be the next one ahead (clockwise)
    for k, m in enumerate(order):
        ahead = order[k - 1]
        gap = (b[ahead] - b[m]) % 360
        assert gap == pytest.approx(72)
    pinned = make_plan(mission("cyclic", order="listed"), x, y, 0.0, 0.0)
    assert pinned.layer_orders["L"] == (1, 2, 3, 4, 5)


def test_chain_opens_at_widest_gap():
    x, y = positions([10, 50, 90, 130, 300])  # widest gap: 130 -> 300 (ahead of 130 is ... 300)
    plan = make_plan(mission("chain_distance"), x, y, 0.0, 0.0)
    # front to back: the head has the widest empty arc ahead of it
    assert plan.layer_orders["L"] == (4, 3, 2, 1, 5)
    assert [(l.seeker_id, l.sought_id) for l in plan.links] == [(3, 4), (2, 3), (1, 2), (5, 1)]


def test_intended_angle_for_beta0():
    # same orbit: eq. (9), the smaller branch
    assert math.degrees(intended_angle_for_beta0(math.asin(1 / 3), 15, 15)) == pytest.approx(38.9424, abs=0.01)
    # beta0 = pi/2 to a leader on a smaller orbit: the radial line (0 deg), not its mirror (180)
    assert intended_angle_for_beta0(math.pi / 2, 18, 15) == pytest.approx(0.0, abs=1e-9)


def test_a_lost_vehicle_leaves_every_link_and_the_rest_re_form():
    x, y = positions([0, 72, 144, 216, 288])
    plan = make_plan(mission("cyclic"), x, y, 0.0, 0.0, without=frozenset({3}))
    assert list(plan.active) == [True, True, False, True, True]
    assert all(3 not in (l.seeker_id, l.sought_id) for l in plan.links)
    assert len(plan.links) == 4
    # four left in the pursuit: every gap now 90 deg, not 72
    assert all(l.intended_angle_deg == pytest.approx(90.0) for l in plan.links)
    (check,) = plan.balanced
    assert sorted(plan.ids[k] for k in check.members) == [1, 2, 4, 5]


def test_a_lost_chain_member_is_bridged_by_the_one_behind():
    x, y = positions([0, -20, -40, -60, -80])  # listed front to back: 1 leads
    plan = make_plan(mission("chain_distance", order="listed"), x, y, 0.0, 0.0, without=frozenset({2}))
    assert [(l.seeker_id, l.sought_id) for l in plan.links] == [(3, 1), (4, 3), (5, 4)]


def test_a_layer_left_with_one_member_goes():
    x, y = positions([0, 72, 144, 216, 288])
    plan = make_plan(mission("ring"), x, y, 0.0, 0.0, without=frozenset({1, 2, 3, 4}))
    assert plan.links == () and plan.families == () and plan.balanced == ()
