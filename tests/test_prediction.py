"""Neighbours through gaps: the predictors against closed forms, and outages in simulate."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mission_files import MISSIONS
from mavformation.mission import Wind, load_mission
from mavformation.plan import make_plan
from mavformation.prediction import ARC_HORIZON_S, by_tracking_law, on_the_field, seen
from mavformation.simulate import simulate
from mavformation.estimation import TargetEstimate

CYCLIC = MISSIONS / "fixed-wing" / "cyclic-three.yaml"


def on_circle(bearing_rad: float, rho_m: float, cx: float = 0.0, cy: float = 0.0):
    return cx + rho_m * np.sin(bearing_rad), cy + rho_m * np.cos(bearing_rad)


def test_flown_on_by_the_tracking_law_an_orbiting_vehicle_stays_on_its_circle():
    """On its 100 m orbit at 20 m/s about a still target, heading east at the north point:
    10 s later it is 2 rad further round (clockwise seen from above: compass sense)."""
    x, y = on_circle(0.0, 100.0)
    est = TargetEstimate(0.0, 0.0, 0.0, 0.0)
    px, py, psi = by_tracking_law(np.array([x]), np.array([y]), np.array([np.pi / 2]), np.array([20.0]),
                                  np.array([10.0]), est, np.array([100.0]), 0.1, 0.5, np.array([0.5]))
    ex, ey = on_circle(2.0, 100.0)
    assert np.hypot(px[0] - ex, py[0] - ey) < 1.0
    assert abs((psi[0] - (2.0 + np.pi / 2) + np.pi) % (2 * np.pi) - np.pi) < 0.02


def test_the_tracking_law_follows_a_moving_target_and_brings_a_wide_vehicle_in():
    """130 m out on a target going north at 2 m/s: after 60 s of (5) it is back near 100 m of
    where the target is now (its estimate now, its velocity taken back over the age)."""
    x, y = on_circle(np.pi / 2, 130.0)
    est = TargetEstimate(0.0, 120.0, 0.0, 2.0)   # the target now, 60 s after the report
    px, py, _ = by_tracking_law(np.array([x]), np.array([y]), np.array([np.pi]), np.array([20.0]),
                                np.array([60.0]), est, np.array([100.0]), 0.1, 0.5, np.array([0.5]))
    # (5) itself rings a few metres about rho_d on a moving target (simulate: 3.5 m)
    assert abs(np.hypot(px[0] - 0.0, py[0] - 120.0) - 100.0) < 5.0


def test_seen_carries_young_reports_along_the_arc_and_drops_or_predicts_old_ones():
    m = load_mission(CYCLIC)
    x = np.array([0.0, 100.0, -100.0])
    y = np.array([100.0, 0.0, 0.0])
    psi = np.array([np.pi / 2, np.pi, 0.0])
    plan = make_plan(m, x, y, 0.0, 0.0)
    speed, rate = np.full(3, 20.0), np.full(3, 0.2)
    age = np.array([0.5, ARC_HORIZON_S + 1.0, 12.0])
    est = TargetEstimate(0.0, 0.0, 0.0, 0.0)
    bx, by, _, fresh = seen(plan, x, y, psi, speed, rate, age, est, 10.0)
    ex, ey = on_circle(0.2 * 0.5, 100.0)   # a 0.5 s arc at 0.2 rad/s is a piece of the same circle
    assert np.hypot(bx[0] - ex, by[0] - ey) < 0.05
    assert list(fresh) == [True, True, False]
    _, _, _, dropped = seen(plan, x, y, psi, speed, rate, age, est, 0.0)
    assert list(dropped) == [True, False, False]


def test_on_the_standoff_field_an_orbiting_vehicle_circles_the_moving_target_at_its_rate():
    """On its 100 m orbit about a target going east at 8 m/s, at the north point: 10 s on at
    0.2 rad/s it is 2 rad further round the target, which has moved 80 m; 30 m out, it has closed
    to 30 exp(-k1 10 s) = 11 m out (k1 0.1)."""
    est = TargetEstimate(80.0, 0.0, 8.0, 0.0)  # the target now, 10 s after the report at (0, 0)
    x, y = on_circle(0.0, 100.0)
    px, py, course = on_the_field(np.array([x, x]), np.array([y, y + 30.0]), np.array([10.0, 10.0]), est,
                                  np.array([100.0, 100.0]), np.array([0.2, 0.2]), 0.1)
    ex, ey = on_circle(2.0, 100.0, 80.0, 0.0)
    assert np.hypot(px[0] - ex, py[0] - ey) < 1e-9
    assert abs(np.hypot(px[1] - 80.0, py[1]) - (100.0 + 30.0 * np.exp(-1.0))) < 1e-9
    assert abs(course[0] - (2.0 + np.pi / 2 - 2 * np.pi)) < 1e-9


@pytest.fixture(scope="module")
def windy():
    """cyclic-three in 8 m/s from the west, flown without outage and with vehicle 2 silent 150-160 s."""
    m = replace(load_mission(CYCLIC), wind=Wind(8.0, 0.0))
    return m, simulate(m), simulate(m, outages=[(2, 150.0, 160.0)])


def test_in_wind_the_standoff_field_predicts_a_stale_neighbour_where_5_cannot(windy):
    """Each vehicle's state at 150 s taken as its last report, its position 10 s on against the
    flight's own truth: on the field within 3 m; flown on by (5), which knows no wind, not
    (simulate, 2026-12-24: 0.77 m mean against 9.8, benchmarks/neighbour_gaps.py)."""
    m, base, _ = windy
    h, n = base.history.arrays(base.plan), base.plan.n
    t, x, y = h["t_s"], h["x_m"].reshape(-1, n), h["y_m"].reshape(-1, n)
    tx, ty = h["target_x_m"], h["target_y_m"]
    k0, k1 = int(np.searchsorted(t, 150.0)), int(np.searchsorted(t, 160.0))
    dt = t[k1] - t[k1 - 1]
    est = TargetEstimate(tx[k1], ty[k1], (tx[k1] - tx[k1 - 1]) / dt, (ty[k1] - ty[k1 - 1]) / dt)
    age = np.full(n, t[k1] - t[k0])
    plan = base.plan
    fx, fy, _ = on_the_field(x[k0], y[k0], age, est, plan.orbit_m, plan.airspeed_mps / plan.orbit_m, plan.k1)
    vx, vy = (x[k0 + 1] - x[k0 - 1]) / (2 * dt), (y[k0 + 1] - y[k0 - 1]) / (2 * dt)
    lx, ly, _ = by_tracking_law(x[k0], y[k0], np.arctan2(vx, vy), np.hypot(vx, vy), age, est, plan.orbit_m,
                                plan.k1, plan.k2, plan.max_yaw_rate_rps)
    field, by5 = np.hypot(fx - x[k1], fy - y[k1]), np.hypot(lx - x[k1], ly - y[k1])
    assert field.max() < 3.0 and by5.max() > 2.0 * field.max(), (field, by5)


def test_in_wind_an_outage_is_flown_with_the_wind_known(windy):
    """A radio gap does not take the wind away from anyone: before, simulate's gaps flew the whole
    team as in still air (a 10 s gap moved the ring 104 m, its gaps 105 deg off). Now 8.2 m."""
    _, base, gap = windy
    assert largest_move_m(base, gap) < 15.0


@pytest.fixture(scope="module")
def flights():
    m = load_mission(CYCLIC)
    base = simulate(m)
    out = {}
    for predict in (0.0, 10.0):
        out[predict] = simulate(replace(m, predict_neighbours_s=predict), outages=[(2, 150.0, 160.0)])
    return base, out


def largest_move_m(a, b) -> float:
    ha, hb = a.history.arrays(a.plan), b.history.arrays(b.plan)
    return float(np.hypot(ha["x_m"] - hb["x_m"], ha["y_m"] - hb["y_m"]).max())


def test_a_ten_second_outage_predicted_barely_moves_the_formation_dropped_it_does(flights):
    """cyclic-three (the standoff law, airspeed in its band), vehicle 2 silent 150-160 s: 4.2 m
    predicted on the standoff field, 16.9 m dropped (simulate, 2026-12-24, late; by (5) 4.3 and 13.7
    m, with the turn cap F3b; 3.3 and 33 m before it,
    which let the phase term race a vehicle past what it could turn; under the paper's law at a
    fixed airspeed 0.45 and 5.15 m, benchmarks/neighbour_gaps.py). Dropped, the team's rate around
    the target loses a member's band and the ring re-spaces for two; predicted, it barely notices."""
    base, runs = flights
    predicted, dropped = largest_move_m(base, runs[10.0]), largest_move_m(base, runs[0.0])
    assert predicted < 6.0
    assert dropped > 10.0 and dropped > 2.5 * predicted, (predicted, dropped)


def test_no_outage_is_the_flight_without_gaps():
    m = load_mission(CYCLIC)
    a, b = simulate(m), simulate(m, outages=[(2, 500.0, 510.0)])  # after the mission: never silent
    assert a.report == b.report


def test_over_mavlink_a_short_gap_is_flown_on_the_prediction(tmp_path):
    """The shim's radio of vehicle 2 out for 2.5 s (under the 3 s that loses a commanded
    vehicle): its neighbours fly on the prediction, nobody drops out, the formation holds."""
    import json
    import subprocess
    import sys
    report = tmp_path / "r.json"
    proc = subprocess.run([sys.executable, "-m", "mavformation", "run", str(CYCLIC), "--sitl", "--lockstep",
                           "--link-loss", "2@150-152.5", "--report", str(report), "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    r = json.loads(report.read_text())
    assert r["lost"] == {}
    assert [w for w in r["warnings"] if "prediction of it" in w and w.startswith("vehicle 2")]
    assert not [w for w in r["warnings"] if "drops out" in w]
