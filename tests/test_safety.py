"""The safety filter (laws/safety.py) against hand-computed cases, altitude layering, and
Fig. 9 with the filter on: the closest approach at or above d_min in every noise seed."""
import math
from dataclasses import replace

import numpy as np
import pytest

from mission_files import paper
from mavformation.laws.safety import altitude_bands, pair_constraints, project_yaw_rates_rps, safety_filter_rps
from mavformation.plan import make_plan
from mavformation.report import formation_problems
from mavformation.simulate import simulate
from mavformation.step import Snapshot, step
from mavformation.estimation import TargetEstimate

D_MIN, RATE = 7.0, 10.0
I, J = np.array([0]), np.array([1])


def head_on():
    """i at the origin flying north, j 10 m ahead and 1 m to its right flying south, both 30 m/s."""
    return np.array([0.0, 1.0]), np.array([0.0, 10.0]), np.array([0.0, math.pi]), np.array([30.0, 30.0])


def test_head_on_rows_by_hand():
    """r = (1, 10), n_i = (1, 0), n_j = (-1, 0): a_i = a_j = -2 * 30 * 1 = -60; v = (0, -60):
    h = 101 - 49 = 52, h' = 2 r.v = -1200, b = -2 * 3600 - 2 * 10 * (-1200) - 100 * 52 = 11600."""
    a_i, a_j, b = pair_constraints(I, J, *head_on(), D_MIN, RATE)
    assert a_i[0] == pytest.approx(-60.0) and a_j[0] == pytest.approx(-60.0)
    assert b[0] == pytest.approx(11600.0)


def test_head_on_projection_turns_both_left_and_meets_the_row():
    """Least-squares change onto -60 u_i - 60 u_j >= 11600: u = -11600 / 120 each (both left,
    away from each other); within a 3.74 rad/s limit that cannot hold: both turn left at it."""
    x, y, psi, v = head_on()
    a_i, a_j, b = pair_constraints(I, J, x, y, psi, v, D_MIN, RATE)
    u = project_yaw_rates_rps(np.zeros(2), I, J, a_i, a_j, b, np.array([200.0, 200.0]))
    assert u == pytest.approx([-11600 / 120] * 2)
    assert a_i[0] * u[0] + a_j[0] * u[1] >= b[0] - 1e-6
    limited = safety_filter_rps(np.zeros(2), I, J, x, y, psi, v, D_MIN, RATE, np.array([3.74, 3.74]))
    assert limited == pytest.approx([-3.74, -3.74])


def test_exact_head_on_turns_both_right():
    """r along both headings: no yaw rate moves h'' at once; the rows ask both to turn right."""
    x, y, psi, v = np.array([0.0, 0.0]), np.array([0.0, 12.0]), np.array([0.0, math.pi]), np.array([30.0, 30.0])
    u = safety_filter_rps(np.zeros(2), I, J, x, y, psi, v, D_MIN, RATE, np.array([3.74, 3.74]))
    assert u[0] > 0 and u[1] > 0


def on_orbit(bearing_deg, rho=15.0):
    b = math.radians(bearing_deg)
    return rho * math.sin(b), rho * math.cos(b), b + math.pi / 2  # clockwise: heading = bearing + 90 deg


def test_follower_catching_up_on_one_orbit_turns_outward():
    """Leader j at bearing 0, follower i 30 deg behind (7.76 m) and 20 % faster, both on the 15 m
    clockwise orbit (nominal u = V / rho): the row is violated; after the projection it holds,
    and the follower turns less to the right (outward, slower round the orbit)."""
    (xi, yi, pi_), (xj, yj, pj) = on_orbit(-30.0), on_orbit(0.0)
    x, y, psi, v = np.array([xi, xj]), np.array([yi, yj]), np.array([pi_, pj]), np.array([36.0, 30.0])
    nominal = v / 15.0
    a_i, a_j, b = pair_constraints(I, J, x, y, psi, v, D_MIN, RATE)
    assert a_i[0] * nominal[0] + a_j[0] * nominal[1] < b[0]  # the nominal breaks it
    u = project_yaw_rates_rps(nominal, I, J, a_i, a_j, b, np.array([3.74, 3.74]))
    assert a_i[0] * u[0] + a_j[0] * u[1] >= b[0] - 1e-6
    assert u[0] < nominal[0]
    assert np.all(np.abs(u) <= 3.74)


def test_nothing_changes_when_no_row_binds():
    """Two vehicles 30 m apart flying apart: the row is slack, the yaw rates come back as given."""
    x, y, psi, v = np.array([0.0, 0.0]), np.array([0.0, 30.0]), np.array([math.pi, 0.0]), np.array([30.0, 30.0])
    nominal = np.array([0.3, -1.2])
    a_i, a_j, b = pair_constraints(I, J, x, y, psi, v, D_MIN, RATE)
    assert a_i[0] * nominal[0] + a_j[0] * nominal[1] > b[0]
    u = project_yaw_rates_rps(nominal, I, J, a_i, a_j, b, np.array([3.74, 3.74]))
    assert np.array_equal(u, nominal)
    empty = np.array([], dtype=np.intp)
    assert np.array_equal(project_yaw_rates_rps(nominal, empty, empty, np.array([]), np.array([]), np.array([]),
                                                np.array([3.74, 3.74])), nominal)


def test_altitude_bands():
    """Sorted by altitude, a new band where the gap exceeds the separation; None: one band."""
    alt = np.array([150.0, 100.0, 300.0, 110.0, 160.0])
    assert altitude_bands(alt, 20.0).tolist() == [1, 0, 2, 0, 1]
    assert altitude_bands(alt, None).tolist() == [0] * 5


def fig9(**avoidance):
    m = paper("fig9-avoidance-safety")
    return replace(m, avoidance=replace(m.avoidance, **avoidance))


def still_estimate():
    return TargetEstimate(0.0, 0.0, 0.0, 0.0)


def test_step_applies_the_filter_last_and_only_when_asked():
    """Vehicles 3 and 4 of Fig. 9 converging side by side: the filter changes the sum (19);
    with filter none the step is what it was (no safety term)."""
    m = fig9()
    x = np.array([v.start.x_m for v in m.vehicles])
    y = np.array([v.start.y_m for v in m.vehicles])
    psi = np.radians([v.start.heading_deg for v in m.vehicles])
    x[3], y[3] = x[2] - 6.0, y[2]  # 4 six metres beside 3, both heading 60 deg
    psi[3] = psi[2]
    snap = Snapshot(x, y, psi, still_estimate())
    on = step(make_plan(m, x, y, 0.0, 0.0), snap)
    off = step(make_plan(fig9(filter="none"), x, y, 0.0, 0.0), snap)
    assert off.safety_rps is None and on.safety_rps is not None
    assert np.array_equal(on.tracking_rps + on.formation_rps + on.avoidance_rps, off.total_rps)
    assert np.any(on.safety_rps != 0.0)
    assert np.array_equal(on.total_rps, off.total_rps + on.safety_rps)


def test_layering_takes_pairs_on_other_bands_out():
    """The same pair 50 m apart vertically, bands 20 m: neither (18) nor the filter acts on it."""
    m = fig9(vertical_separation_m=20.0)
    m = replace(m, vehicles=tuple(replace(v, altitude_m=100.0 + 50.0 * (k % 2)) for k, v in enumerate(m.vehicles)))
    x, y, psi = np.array([0.0, 6.0, 60.0, 90.0, 120.0]), np.zeros(5), np.zeros(5)
    rates = step(make_plan(m, x, y, 0.0, 0.0), Snapshot(x, y, psi, still_estimate()))
    assert np.all(rates.avoidance_rps == 0.0) and np.all(rates.safety_rps == 0.0)
    same = replace(m, vehicles=tuple(replace(v, altitude_m=100.0) for v in m.vehicles))
    rates = step(make_plan(same, x, y, 0.0, 0.0), Snapshot(x, y, psi, still_estimate()))
    assert np.any(rates.avoidance_rps != 0.0) and np.any(rates.safety_rps != 0.0)


def test_layered_report_says_what_it_measured():
    """On alternate bands 50 m apart the Fig. 9 chain's neighbours never count: the closest
    approach is between same-band vehicles, and the report says so."""
    m = fig9(vertical_separation_m=20.0, filter="none", enabled=False)
    m = replace(m, duration_s=20.0, window_s=5.0,
                vehicles=tuple(replace(v, altitude_m=100.0 + 50.0 * (k % 2)) for k, v in enumerate(m.vehicles)))
    rep = simulate(m).report
    assert "same altitude band" in rep["min_separation_pairs"]
    flat = simulate(replace(m, avoidance=replace(m.avoidance, vertical_separation_m=None))).report
    assert "min_separation_pairs" not in flat
    assert rep["min_separation_m"] >= flat["min_separation_m"]


def test_filter_is_deterministic():
    m = replace(fig9(), duration_s=20.0, window_s=5.0)
    assert simulate(m, seed=3).report == simulate(m, seed=3).report


@pytest.mark.slow
@pytest.mark.xdist_group("compiled")  # on the worker that compiles the engine once (tests/test_compiled.py)
def test_fig9_with_the_filter_holds_d_min_in_every_seed():
    """Closest approach >= d_min = 7 m in 20 of 20 noise seeds (measured 7.03-7.76 m); the
    formation reached in 18 (seeds 6 and 11 end with a link 1.6-2.2 m long, as without the filter).
    Flown by the compiled engine, which flies as the numpy one (tests/test_compiled.py), 15x faster."""
    m = paper("fig9-avoidance-safety")
    seps, reached = [], 0
    for seed in range(20):
        rep = simulate(m, seed=seed, engine="compiled").report
        seps.append(rep["min_separation_m"])
        reached += not formation_problems(rep, m)
    assert min(seps) >= 7.0, seps
    assert reached >= 18
