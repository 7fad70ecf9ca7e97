"""The standoff law (laws/standoff.py) in wind and around moving targets, and the wind's truth.

Numbers here come from the geometry written out by hand (the wind triangle on a circle), or
from flying the kinematic model and measuring what it flew, never from the law's own output.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mavformation.estimation import ManoeuvreEstimator, WindEstimator
from mavformation.laws.standoff import standoff_rps
from mavformation.mission import Wind
from mavformation.model import advance
from mavformation.wind import WindField, wind_from_deg, wind_towards

RHO, V = 100.0, 20.0


def _law(x, y, psi, airspeed, de, dn, lo, hi, u_c=None, tvx=0.0, tvy=0.0):
    n = len(x)
    return standoff_rps(np.asarray(x, float), np.asarray(y, float), np.asarray(psi, float), np.asarray(airspeed, float),
                        0.0, 0.0, tvx, tvy, 0.0, 0.0, de + tvx, dn + tvy, np.full(n, RHO), np.full(n, V / RHO),
                        np.full(n, lo), np.full(n, hi), np.zeros(n) if u_c is None else u_c, 1.0, 0.0, 0.1, 0.5,
                        np.ones(n, dtype=bool))[:2]


def _on_orbit(alpha, de, dn, airspeed=None, s=None):
    """The wind triangle on the orbit by hand: at bearing ``alpha`` the clockwise tangent
    n = (cos a, -sin a); flown at ``airspeed`` (s from |s n - d| = V) or at relative speed ``s``.
    (heading, airspeed, s)."""
    ne, nn = math.cos(alpha), -math.sin(alpha)
    if s is None:
        along = de * ne + dn * nn
        s = along + math.sqrt(airspeed ** 2 - (de * de + dn * dn - along ** 2))
    ae, an = s * ne - de, s * nn - dn
    return math.atan2(ae, an), math.hypot(ae, an), s


def test_on_the_orbit_in_a_crosswind_the_heading_and_turn_are_the_wind_triangles():
    # north of the target the tangent points east; the air moves north at 8 m/s, airspeed fixed.
    # The heading to hold is the wind triangle's; its rate is d(heading)/d(alpha) times alpha' = s / rho,
    # differentiated numerically here from the triangle alone.
    heading, _, s = _on_orbit(0.0, 0.0, 8.0, airspeed=V)
    eps = 1e-5
    turn = (_on_orbit(eps, 0.0, 8.0, airspeed=V)[0] - _on_orbit(-eps, 0.0, 8.0, airspeed=V)[0]) / (2 * eps) * s / RHO
    rate, command = _law([0.0], [RHO], [heading], [V], 0.0, 8.0, V, V)
    assert rate[0] == pytest.approx(turn, rel=1e-6)
    assert command[0] == pytest.approx(V)


def test_a_wrong_heading_is_turned_towards_the_wind_triangles_heading():
    heading = _on_orbit(0.0, 0.0, 8.0, airspeed=V)[0]
    right, _ = _law([0.0], [RHO], [heading - 0.1], [V], 0.0, 8.0, V, V)
    left, _ = _law([0.0], [RHO], [heading + 0.1], [V], 0.0, 8.0, V, V)
    on, _ = _law([0.0], [RHO], [heading], [V], 0.0, 8.0, V, V)
    assert right[0] > on[0] > left[0]


def _fly(drift_e, drift_n, band, seconds, bearings_deg, target_v=(0.0, 0.0), dt=0.05):
    """Three vehicles started on the orbit at the given bearings, headed as the law wants; the
    model flies them in wind w = d + v_t around a target moving at v_t; airspeed follows at once."""
    n = len(bearings_deg)
    b = np.radians(bearings_deg)
    x, y = RHO * np.sin(b), RHO * np.cos(b)
    tvx, tvy = target_v
    we, wn = drift_e + tvx, drift_n + tvy
    lo, hi = band
    # started as the wind triangle says: at the orbit's rate V / rho where the band allows it
    start = [_on_orbit(a, drift_e, drift_n, airspeed=V if lo == hi else None, s=None if lo == hi else V)
             for a in b]
    psi = np.array([h for h, _, _ in start])
    speed = np.array([a for _, a, _ in start])
    tx = ty = 0.0
    worst_range, worst_gap, t = 0.0, 0.0, 0.0
    for k in range(int(seconds / dt)):
        rate, command, _, _ = standoff_rps(x, y, psi, speed, tx, ty, tvx, tvy, 0.0, 0.0, we, wn, np.full(n, RHO),
                                     np.full(n, V / RHO), np.full(n, lo), np.full(n, hi), np.zeros(n), 1.0, 0.0,
                                     0.1, 0.5, np.ones(n, dtype=bool))
        speed = command
        x, y, psi = advance(x, y, psi, speed, rate, dt, we, wn)
        tx, ty = tx + tvx * dt, ty + tvy * dt
        t += dt
        rng = np.hypot(x - tx, y - ty)
        worst_range = max(worst_range, float(np.abs(rng - RHO).max()))
        bb = np.sort(np.arctan2(x - tx, y - ty) % (2 * math.pi))
        gaps = np.diff(np.append(bb, bb[0] + 2 * math.pi))
        worst_gap = max(worst_gap, float(np.degrees(np.abs(gaps - 2 * math.pi / n)).max()))
    return worst_range, worst_gap


@pytest.mark.parametrize("towards_deg", [0, 135, 250])
def test_in_a_steady_8_mps_wind_the_orbit_and_the_spacing_hold_exactly_with_an_airspeed_band(towards_deg):
    de, dn = 8 * math.sin(math.radians(towards_deg)), 8 * math.cos(math.radians(towards_deg))
    rng, gap = _fly(de, dn, (11.0, 29.0), 100.0, [0.0, 120.0, 240.0])
    assert rng < 0.2
    assert gap < 0.5  # the hold of each 0.05 s step; 0.02 s steps give under 0.3


def test_at_a_fixed_airspeed_the_orbit_holds_but_the_spacing_ripples_with_the_drift():
    # the physics the docs state: at fixed airspeed the rate around the target runs between
    # (V - |d|)/rho and (V + |d|)/rho, so vehicles 120 deg apart cannot stay so
    rng, gap = _fly(0.0, 8.0, (V, V), 100.0, [0.0, 120.0, 240.0])
    assert rng < 0.5
    assert gap > 10.0


def test_a_moving_target_is_a_drift_like_the_wind():
    # still air, target at 8 m/s east: the drift -v_t; the same exactness as in wind
    rng, gap = _fly(-8.0, 0.0, (11.0, 29.0), 100.0, [0.0, 120.0, 240.0], target_v=(8.0, 0.0))
    assert rng < 0.2 and gap < 0.5


def test_the_wind_estimator_is_ground_less_air_velocity():
    est = WindEstimator(tau_s=1.0)
    psi = np.radians([0.0, 90.0, 200.0])
    air = np.array([18.0, 20.0, 25.0])
    for k in range(50):
        e, n = est.update(0.1 * k, air * np.sin(psi) + 3.0, air * np.cos(psi) - 6.0, air, psi)
    assert (e, n) == (pytest.approx(3.0), pytest.approx(-6.0))


def test_the_manoeuvre_filter_finds_a_turning_cars_centripetal_acceleration():
    # 10 m/s turning at 3 deg/s: |a| = v omega = 10 * 3 pi / 180 = 0.5236 m/s^2, towards the turn's centre
    f = ManoeuvreEstimator(jerk_mps3=0.2, noise_m=0.05)
    omega = math.radians(3.0)
    for k in range(600):
        t = 0.2 * k
        f.report(t, (10 / omega) * (1 - math.cos(omega * t)), (10 / omega) * math.sin(omega * t))
    e = f.estimate(t)
    assert math.hypot(e.ax_mps2, e.ay_mps2) == pytest.approx(10 * omega, rel=0.05)
    assert math.hypot(e.vx_mps, e.vy_mps) == pytest.approx(10.0, rel=0.01)


def test_gusts_have_the_asked_spread_and_one_seed_gives_one_series():
    w = Wind(5.0, -2.0, 1.5, 4.0, 7)
    e1, n1 = WindField(w, 0.05).series(40_000)
    e2, _ = WindField(w, 0.05).series(40_000)
    assert np.array_equal(e1, e2)
    assert e1.mean() == pytest.approx(5.0, abs=0.3) and n1.mean() == pytest.approx(-2.0, abs=0.3)
    assert e1.std() == pytest.approx(1.5, rel=0.15)
    lag = int(4.0 / 0.05)  # correlation at one tau: exp(-1)
    g = e1 - e1.mean()
    assert np.corrcoef(g[:-lag], g[lag:])[0, 1] == pytest.approx(math.exp(-1), abs=0.1)


def test_wind_directions_follow_ardupilots_from_convention():
    assert wind_towards(8.0, 270.0) == (pytest.approx(8.0), pytest.approx(0.0, abs=1e-12))  # from the west: east
    assert wind_from_deg(0.0, -8.0) == pytest.approx(0.0)  # moving south: from the north
    assert wind_from_deg(*wind_towards(6.0, 123.0)) == pytest.approx(123.0)


def _mission(**over):
    from mavformation.mission import parse_mission
    doc = {"name": "x", "duration_s": 60, "orbit_rate_rps": 0.2, "tracking": {"law": "standoff"},
           "airspeed_band_mps": [13, 31],
           "vehicles": [{"id": 1, "orbit_m": 100, "start": {"x_m": 0, "y_m": 200, "heading_deg": 90}}],
           "target": {"motion": [{"duration_s": 60, "speed_mps": 1, "heading_deg": 0}]}}
    doc.update(over)
    return parse_mission(doc, "m.yaml")


def test_check_refuses_a_drift_past_the_slowest_airspeed_naming_the_wind():
    from mavformation.mission import MissionError
    with pytest.raises(MissionError, match=r"^m.yaml: wind: wind plus target speed reach 13 m/s, not less than "
                                           r"vehicle 1's slowest airspeed 13 m/s"):
        _mission(wind={"east_mps": 12})


def test_check_refuses_an_orbit_that_needs_more_bank_than_the_roll_limit_at_the_worst_ground_speed():
    from mavformation.mission import MissionError
    # fixed airspeed 20 m/s, drift 9 m/s: downwind the ground speed is 29 m/s and the turn
    # needs tan(phi) = 29^2 / (100 g) = 0.857, 40.6 deg: a 35 deg limit refuses it
    with pytest.raises(MissionError, match=r"vehicles\[0\].roll_limit_deg: the 100 m orbit needs 40.6 deg"):
        _mission(airspeed_band_mps=None, wind={"east_mps": 8},
                 vehicles=[{"id": 1, "orbit_m": 100, "roll_limit_deg": 35, "start": {"x_m": 0, "y_m": 200, "heading_deg": 90}}])


def test_check_warns_where_the_margin_is_thin_and_names_bad_wind_fields():
    from mavformation.mission import MissionError
    assert any("less than 2 m/s under its slowest airspeed" in w for w in _mission(wind={"east_mps": 10.5}).warnings)
    assert _mission().warnings == ()
    for wind, field in (({"east_mps": "fast"}, "wind.east_mps"), ({"gust_sd_mps": -1}, "wind.gust_sd_mps"),
                        ({"north_mps": 1e6}, "wind.north_mps")):
        with pytest.raises(MissionError, match=rf"^m.yaml: {field}: expected a number"):
            _mission(wind=wind)
    with pytest.raises(MissionError, match=r"airspeed_band_mps: expected 0 < min < max"):
        _mission(airspeed_band_mps=[31, 13])


def test_two_vehicles_opposite_leave_the_bands_width_less_twice_the_drift():
    # at the bearing where the drift lies along both courses, one flies with it and one against:
    # the rates in common are [d + V_lo, -d + V_hi] / rho, V_hi - V_lo - 2 d wide
    from mavformation.laws.standoff import common_rate_margin_rps
    offsets, orbit = np.array([0.0, np.pi]), np.array([100.0, 100.0])
    for drift in (0.0, 3.0, 5.0, 8.0):
        got = common_rate_margin_rps(drift, offsets, orbit, np.array([13.0, 13.0]), np.array([31.0, 31.0]))
        assert got * 100.0 == pytest.approx(18.0 - 2 * drift, abs=1e-6)


def test_three_vehicles_in_a_13_to_31_band_have_a_common_rate_up_to_about_10_mps_of_drift():
    from mavformation.laws.standoff import common_rate_margin_rps
    offsets = np.radians([0.0, 120.0, 240.0])
    margin = [common_rate_margin_rps(d, offsets, np.full(3, 100.0), np.full(3, 13.0), np.full(3, 31.0))
              for d in (8.0, 10.0, 12.0)]
    assert margin[0] > margin[1] > 0.0 > margin[2]


def test_check_warns_of_a_ring_whose_bands_leave_no_common_rate_at_the_worst_drift():
    ring = {"vehicles": [{"id": i, "orbit_m": 100, "roll_limit_deg": 60, "start": {"x_m": 200 * math.sin(a), "y_m": 200 * math.cos(a),
                                                              "heading_deg": 90}}
                         for i, a in ((1, 0.0), (2, 2.1), (3, 4.2))],
            "formation": {"layers": [{"name": "ring", "law": "cyclic", "members": [1, 2, 3]}]}}
    target = {"motion": [{"duration_s": 60, "speed_mps": 8, "heading_deg": 0}]}
    # 4.5 + 8 = 12.5 m/s: past the ~10.5 at which three vehicles in [13, 31] lose their common rate
    warned = _mission(**ring, target=target, wind={"east_mps": 4.5}).warnings
    assert any("formation.layers[0] (ring)" in w and "12.5 m/s" in w and "ripple" in w for w in warned), warned
    # 2 + 8 = 10 m/s: room left (0.7 m/s), no warning of it; nor with the paper's law, which flies no band
    assert not any("ripple" in w for w in _mission(**ring, target=target, wind={"east_mps": 2}).warnings)
    assert not any("ripple" in w for w in _mission(**ring, target=target, wind={"east_mps": 4.5},
                                                   tracking={"law": "paper"}).warnings)


def test_the_phase_term_speeds_a_vehicle_up_only_to_what_its_roll_limit_turns_on_the_orbit():
    """(F3b): on its orbit in still air a vehicle far behind in the ring (a large u_c) is asked
    for no more relative speed than 0.9 sqrt(a rho), a the lateral acceleration of a turn at its
    roll limit: 45 deg at 0.69 of the coordinated rate (ArduPilot's `plane`) on 100 m is 26.0 m/s,
    so 23.4 m/s. Without the cap the band's top, 31 m/s, and a bank the airframe has not got."""
    from mavformation.laws.standoff import turnable_speed_mps
    accel = 0.69 * 9.80665 * np.tan(np.radians(45))
    cap = 0.9 * math.sqrt(accel * RHO)
    assert float(turnable_speed_mps(accel, RHO, 0.9)) == pytest.approx(cap)
    alpha = np.radians([0.0, 120.0, 240.0])
    x, y = RHO * np.sin(alpha), RHO * np.cos(alpha)
    psi = alpha + np.pi / 2  # on the clockwise tangent
    args = (x, y, psi, np.full(3, V), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, np.full(3, RHO), np.full(3, V / RHO),
            np.full(3, 13.0), np.full(3, 31.0), np.array([1.0, 0.0, 0.0]), 1.0, 0.0, 0.1, 0.5, np.ones(3, dtype=bool))
    _, free, _, _ = standoff_rps(*args)
    _, capped, _, _ = standoff_rps(*args, turnable_mps=np.full(3, cap))
    assert free[0] == pytest.approx(31.0)       # the band's top: the phase term alone would ask it
    assert capped[0] == pytest.approx(cap, rel=1e-6)
    assert capped[1:] == pytest.approx(free[1:])  # the others, at the nominal, unchanged
    # never under the band's slowest: a cap below it leaves the slowest
    _, low, _, _ = standoff_rps(*args, turnable_mps=np.full(3, 10.0))
    assert low[0] == pytest.approx(13.0, rel=1e-6)


def test_check_warns_that_the_heading_profile_does_not_fly_the_band():
    """The heading profile leaves the airspeed to the autopilot: a band there is not flown."""
    vehicles = [{"id": 1, "orbit_m": 100, "profile": "heading", "start": {"x_m": 0, "y_m": 200, "heading_deg": 90}},
                {"id": 2, "orbit_m": 100, "start": {"x_m": 0, "y_m": -200, "heading_deg": 270}}]
    warned = [w for w in _mission(vehicles=vehicles).warnings if "band" in w]
    assert warned == ["vehicle 1: profile heading leaves the airspeed to the autopilot, so its airspeed band is not "
                      "flown and its spacing ripples as at a fixed airspeed (docs/wind.md)"]
    assert not any("band" in w for w in _mission(vehicles=vehicles, tracking={"law": "paper"}).warnings)
