"""Each law against values worked out by hand (compass headings, CONVENTIONS.md)."""
import math

import numpy as np
import pytest

from mavformation.laws.avoidance import avoidance_yaw_rate_rps, orbit_avoidance_yaw_rate_rps
from mavformation.laws.formation import (beta0_from_distance_rad, cosine_coupling_rps, cyclic_cos_beta0,
                                         distance_coupling_rps, phase_coupling_rps,
                                         separation_angle_from_distance_rad, sum_per_agent)
from mavformation.laws.geometry import (compass_bearing_rad, eta_rad, relative_bearing_rad,
                                        separation_angle_rad, target_speed_heading, virtual_agent_xy, wrap_pi)
from mavformation.laws.tracking import tracking_yaw_rate_rps, zeta
from mavformation.model import advance, bank_for_yaw_rate_rad, max_yaw_rate_rps


def test_wrap_pi():
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_pi(-3 * math.pi / 2) == pytest.approx(math.pi / 2)


def test_eta_zero_on_clockwise_orbit():
    # north of the target heading east: a clockwise orbit seen from above
    assert eta_rad(math.radians(90), compass_bearing_rad(0, 0, 0, 15)) == pytest.approx(0.0)
    # heading straight at the target (south): eta = +90 deg, the range falls at V
    assert eta_rad(math.radians(180), 0.0) == pytest.approx(math.pi / 2)


def test_range_rate_formula_of_eq1_matches_finite_difference():
    rng = np.random.default_rng(1)
    for _ in range(50):
        x, y, psi = rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-math.pi, math.pi)
        v, vt, psit = 30.0, rng.uniform(0, 5), rng.uniform(-math.pi, math.pi)
        dt = 1e-6
        r0 = math.hypot(x, y)
        r1 = math.hypot(x + v * math.sin(psi) * dt - vt * math.sin(psit) * dt,
                        y + v * math.cos(psi) * dt - vt * math.cos(psit) * dt)
        eta = float(eta_rad(psi, math.atan2(x, y)))
        predicted = -v * math.sin(eta) + vt * math.sin(psit - psi + eta)
        assert (r1 - r0) / dt == pytest.approx(predicted, abs=1e-3)
        z1, z2 = zeta(v, vt, psit, psi)
        assert z1 * math.sin(eta + z2) == pytest.approx(predicted, abs=1e-9)


def test_tracking_law_by_hand():
    # on the orbit, tangent, still target: the yaw rate of the circle, V / rho
    u = tracking_yaw_rate_rps(15.0, 0.0, math.radians(90), 30.0, 15.0, 0.0, 0.0, 1.0, 5.0)
    assert u == pytest.approx(2.0)
    # 5 m outside: zeta1 = -30, zeta2 = 0, eta_d = asin(5/30), u = 30/20 + 5 asin(1/6)
    u = tracking_yaw_rate_rps(20.0, 0.0, math.radians(90), 30.0, 15.0, 0.0, 0.0, 1.0, 5.0)
    assert u == pytest.approx(1.5 + 5 * math.asin(1 / 6))
    # far outside the asin saturates: eta_d = pi/2, fly at the orbit
    u = tracking_yaw_rate_rps(200.0, math.pi / 2, 0.0, 30.0, 15.0, 0.0, 0.0, 1.0, 5.0)
    assert u == pytest.approx(30 * math.cos(math.pi / 2) / 200.0, abs=1e-12)


def test_tracking_feedforward_uses_target_velocity():
    # target moving along the UAV's heading at 3 m/s removes 3 m/s of relative speed
    u = tracking_yaw_rate_rps(15.0, 0.0, math.radians(90), 30.0, 15.0, 3.0, math.radians(90), 1.0, 5.0)
    z1, z2 = zeta(30.0, 3.0, math.radians(90), math.radians(90))
    assert z1 == pytest.approx(-27.0) and z2 == pytest.approx(0.0)
    assert u == pytest.approx((30 - 3) / 15)


def test_target_speed_heading_eq3():
    speed, heading = target_speed_heading(3.0, 0.0)
    assert speed == pytest.approx(3.0) and heading == pytest.approx(math.pi / 2)


def test_relative_bearing_eq12_counter_clockwise_from_velocity():
    # at the origin heading north
    assert relative_bearing_rad(0, 0, 0.0, 5, 0) == pytest.approx(-math.pi / 2)  # east: right
    assert relative_bearing_rad(0, 0, 0.0, 0, 5) == pytest.approx(0.0)           # ahead
    assert relative_bearing_rad(0, 0, 0.0, -5, 0) == pytest.approx(math.pi / 2)  # west: left
    # on a clockwise orbit the agent phi ahead is at -phi/2 (tangent-chord angle)
    phi = math.radians(72)
    b = relative_bearing_rad(0, 15, math.radians(90), 15 * math.sin(phi), 15 * math.cos(phi))
    assert b == pytest.approx(-phi / 2)


def test_virtual_agent_eq11_projects_through_target():
    x, y = virtual_agent_xy(3.0, 18.0 + 4.0, 3.0, 4.0, 15.0, 18.0)
    assert (x, y) == (pytest.approx(3.0), pytest.approx(19.0))


def test_separation_angle_in_direction_of_travel():
    assert separation_angle_rad(math.radians(350), math.radians(30)) == pytest.approx(math.radians(40))


def test_cosine_coupling_by_hand():
    # (7): -kappa (cos beta - cos beta0)
    assert cosine_coupling_rps(-0.5, 0.9, 1.0) == pytest.approx(-(math.cos(0.5) - 0.9))
    # (15): set-point cos(pi/n); 5 agents 72 deg apart see beta = -36 deg: zero
    assert cosine_coupling_rps(math.radians(-36), cyclic_cos_beta0(5), 1.0) == pytest.approx(0.0, abs=1e-12)
    # an agent too far behind (gap 100 deg) turns right, inward, to catch up
    assert cosine_coupling_rps(math.radians(-50), cyclic_cos_beta0(5), 1.0) > 0


def test_distance_coupling_by_hand():
    # (6): -kv beta ln(((cv-1) d + ds) / (cv ds)), beta = -0.3, d = 12, ds = 10
    assert distance_coupling_rps(-0.3, 12.0, 10.0, 1.0, 2.0) == pytest.approx(0.3 * math.log(1.1))
    assert distance_coupling_rps(-0.3, 10.0, 10.0, 1.0, 2.0) == pytest.approx(0.0)
    assert distance_coupling_rps(-0.3, 8.0, 10.0, 1.0, 2.0) < 0  # too close: turn out, slow down


def test_eq8_and_eq9():
    assert math.degrees(beta0_from_distance_rad(10.0, 15.0)) == pytest.approx(math.degrees(math.asin(1 / 3)))
    assert math.degrees(separation_angle_from_distance_rad(10.0, 15.0)) == pytest.approx(38.9424, abs=1e-4)


def test_phase_coupling_sign_and_zero():
    assert phase_coupling_rps(0.0, 0.0, 1.0) == pytest.approx(0.0)
    assert phase_coupling_rps(0.2, 0.0, 1.0) > 0    # behind: turn in, speed up
    assert phase_coupling_rps(-0.2 % (2 * math.pi), 0.0, 1.0) < 0  # ahead: turn out


def test_sum_per_agent():
    out = sum_per_agent(np.array([0, 2, 0]), np.array([1.0, 2.0, 3.0]), 4)
    assert list(out) == [4.0, 0.0, 2.0, 0.0]


def test_avoidance_sign_repels_for_compass_headings():
    # neighbour 3 m to the right of a north-flying agent: turn left (negative)
    beta = relative_bearing_rad(0, 0, 0.0, 3, 0)
    assert avoidance_yaw_rate_rps(np.array([0]), beta, np.array([3.0]), 7.0, 1.0, 3.0, 1)[0] < 0
    beta = relative_bearing_rad(0, 0, 0.0, -3, 0)
    assert avoidance_yaw_rate_rps(np.array([0]), beta, np.array([3.0]), 7.0, 1.0, 3.0, 1)[0] > 0


def test_avoidance_turns_a_vehicle_away_from_a_close_neighbour():
    """Fly at a parked neighbour ahead-right: with (18) the vehicle passes farther away."""
    def closest(gain):
        x, y, psi, best = np.zeros(1), np.zeros(1), np.zeros(1), np.inf
        nx, ny = 2.0, 20.0
        for _ in range(100):
            d = float(np.hypot(nx - x[0], ny - y[0]))
            best = min(best, d)
            beta = relative_bearing_rad(x, y, psi, nx, ny)
            u = avoidance_yaw_rate_rps(np.array([0]), beta, np.array([d]), 7.0, gain, 3.0, 1) if d < 10 else np.zeros(1)
            x, y, psi = advance(x, y, psi, 30.0, u, 0.01)
        return best
    assert closest(0.0) < 2.1
    assert closest(2.0) > closest(0.0) + 1.0  # 2.0 m -> 3.2 m at 30 m/s, |u_a| <= 3 rad/s
    # the paper's printed sign (-K_r) would attract: it passes closer than not steering
    assert closest(-2.0) < closest(0.0)


def test_avoidance_saturates():
    beta = np.full(5, math.pi / 2)
    u = avoidance_yaw_rate_rps(np.zeros(5, dtype=int), beta, np.full(5, 1.0), 7.0, 1.0, 3.0, 1)
    assert u[0] == pytest.approx(3.0)
    u = orbit_avoidance_yaw_rate_rps(np.zeros(5, dtype=int), -beta, np.full(5, 1.0), 7.0, 1.0, 3.0, 1)
    assert u[0] == pytest.approx(-3.0)


def test_orbit_avoidance_is_eq18_rotated_45_deg():
    beta = np.linspace(-3, 3, 13)
    d = np.full(13, 5.0)
    idx = np.arange(13)
    u = orbit_avoidance_yaw_rate_rps(idx, beta, d, 7.0, 1.0, 99.0, 13)
    assert np.allclose(u, math.sqrt(2) * 7 / 5 * np.sin(beta - math.pi / 4))


def test_model_exact_arc_closes_the_circle():
    v, r = 30.0, 2.0
    steps = 1000
    dt = 2 * math.pi / r / steps
    x, y, psi = np.array([0.0]), np.array([0.0]), np.array([0.0])
    xs = []
    for _ in range(steps):
        x, y, psi = advance(x, y, psi, v, np.array([r]), dt)
        xs.append(x[0])
    assert x[0] == pytest.approx(0.0, abs=1e-9) and y[0] == pytest.approx(0.0, abs=1e-9)
    assert max(xs) == pytest.approx(2 * v / r, rel=1e-4)  # the diameter, 2 V / r = 30 m


def test_model_straight_and_wind():
    x, y, psi = advance(np.array([0.0]), np.array([0.0]), np.array([math.pi / 2]), 20.0, np.array([0.0]), 0.5,
                        wind_east_mps=0.0, wind_north_mps=-2.0)
    assert (x[0], y[0]) == (pytest.approx(10.0), pytest.approx(-1.0))


def test_coordinated_turn():
    assert math.degrees(bank_for_yaw_rate_rad(30.0, 2.0)) == pytest.approx(math.degrees(math.atan(60 / 9.80665)))
    assert max_yaw_rate_rps(20.0, math.radians(35)) == pytest.approx(9.80665 * math.tan(math.radians(35)) / 20)


def test_dense_all_to_all_equals_sum_of_links():
    from mavformation.laws.formation import all_to_all_rps
    rng = np.random.default_rng(2)
    n = 7
    x, y, psi = rng.uniform(-30, 30, n), rng.uniform(-30, 30, n), rng.uniform(-3, 3, n)
    orbit = rng.choice([15.0, 18.0], n)
    for virtual in (False, True):
        expected = np.zeros(n)
        for i in range(n):
            for j in range(n):
                if i != j:
                    xj, yj = (virtual_agent_xy(x[j], y[j], 1.0, 2.0, orbit[i], orbit[j]) if virtual else (x[j], y[j]))
                    expected[i] += cosine_coupling_rps(relative_bearing_rad(x[i], y[i], psi[i], xj, yj), 0.0, 0.7)
        got = all_to_all_rps(x, y, psi, orbit, 1.0, 2.0, 0.7, virtual, chunk=3)
        assert np.allclose(got, expected)
