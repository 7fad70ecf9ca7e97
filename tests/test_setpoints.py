"""Yaw rate -> autopilot setpoints: the inner loop and the airspeed hold, without sockets."""
import numpy as np

from mavformation.runtime.setpoints import INNER_LIMIT_RPS, AttitudeLoops, attitude_setpoints, inner_loop

G = 9.80665


def fly(plant_gain, plant_tau_s, model_tau_s, wanted_rps, dt_s=0.01):
    """A vehicle that turns at ``plant_gain`` of what it is asked, with a first-order lag."""
    loops = AttitudeLoops.zeros(1, model_tau_s)
    measured, integral = np.zeros(1), []
    for r in wanted_rps:
        asked, _ = inner_loop(np.array([r]), measured, loops, dt_s)
        measured = measured + (plant_gain * asked - measured) * (1 - np.exp(-dt_s / plant_tau_s))
        integral.append(float(loops.yaw_rate_i[0]))
    return float(measured[0]), np.array(integral)


def test_inner_loop_closes_a_steady_shortfall():
    # an autopilot that turns at 0.8 of the rate asked ends up turning at the rate wanted
    measured, integral = fly(0.8, 0.1, 0.1, np.full(3000, 0.3))
    assert abs(measured - 0.3) < 0.005
    assert abs(integral[-1] - 0.3 / 0.8 + 0.3) < 0.01


def test_inner_loop_does_not_wind_up_on_the_lag_of_a_quick_reversal():
    # a vehicle that does what it is asked, only late: reversing from +3 to -3 rad/s every
    # half second (avoidance) must not build up an integral, as comparing against the raw
    # command would (the gap is then the whole lag)
    wanted = np.tile(np.r_[np.full(50, 3.0), np.full(50, -3.0)], 10)
    _, with_model = fly(1.0, 0.05, 0.05 + 0.01, wanted)  # roll lag plus a tick, as the controller sets it
    assert np.abs(with_model).max() < 0.015
    _, raw = fly(1.0, 0.05, 1e-6, wanted)  # no reference model: the old comparison
    assert np.abs(raw).max() > 5 * np.abs(with_model).max()
    assert np.abs(raw).max() <= INNER_LIMIT_RPS


def hold_airspeed(trim_throttle, trim_airspeed_mps, drag_k, thrust_max, wanted_mps, bank_rate_rps, steps=20000,
                  dt=0.01):
    """A point-mass airframe, V' = throttle thrust_max - drag_k V^2 / cos(bank), held at
    ``wanted_mps`` by the airspeed loop; returns the airspeed it settles at and the thrust."""
    n = 1
    loops = AttitudeLoops.zeros(n, 0.03)
    v = np.array([wanted_mps])
    r = np.array([bank_rate_rps])
    for _ in range(steps):
        bank, _, thrust, _ = attitude_setpoints(r, r, v, np.array([wanted_mps]), np.zeros(n), np.zeros(n),
                                                np.radians([88.0]), (np.radians([-25.0]), np.radians([20.0])),
                                                np.array([trim_throttle]), loops, dt,
                                                trim_airspeed_mps=np.array([trim_airspeed_mps]))
        v = v + (thrust * thrust_max - drag_k * v * v / np.cos(bank)) * dt
    return float(v[0]), float(thrust[0])


def test_the_thrust_feed_forward_scales_the_trim_from_the_trim_airspeed():
    """ArduPlane SITL's plane: TRIM_THROTTLE 50 holds AIRSPEED_CRUISE 22 m/s. At 28 m/s, level or
    in a 30 deg turn, its thrust is 0.5 (28/22)^2 = 0.81 from the first setpoint (no error yet
    for the loop to act on), and the plane stays at 28."""
    drag_k = 0.5 * 8.3 / 22.0 ** 2
    for bank_deg in (0.0, 30.0):
        rate = G * np.tan(np.radians(bank_deg)) / 28.0
        _, first = hold_airspeed(0.5, 22.0, 0.0, 0.0, 28.0, rate, steps=1)
        assert abs(first - 0.5 * (28.0 / 22.0) ** 2) < 1e-9
    v, _ = hold_airspeed(0.5, 22.0, drag_k, 8.3, 28.0, 0.0, steps=3000)
    assert abs(v - 28.0) < 0.01


def test_airspeed_hold_makes_up_a_steep_turns_drag():
    """An airframe whose drag grows as 1/cos(bank) in a 70 deg turn (ArduPlane's plane shows none
    at 30 deg, so the feed-forward has no such term): the integral must be allowed to add what
    the turn costs, about twice the trim (it was once capped at 0.3 of throttle)."""
    trim, thrust_max = 0.2, 6.0
    drag_k = trim * thrust_max / 50.0 ** 2
    rate = G * np.tan(np.radians(70.0)) / 50.0
    v, thrust = hold_airspeed(trim, 50.0, drag_k, thrust_max, 50.0, rate)
    assert abs(v - 50.0) < 0.05
    assert abs(thrust - trim / np.cos(np.radians(70.0))) < 0.01
