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


def test_airspeed_hold_takes_back_a_steep_turns_feed_forward():
    """At 84 deg of bank the feed-forward overshoots what this airframe needs; the integral
    must be allowed to take the excess back (it was capped at 0.3 of throttle)."""
    n, dt = 1, 0.01
    loops = AttitudeLoops.zeros(n, 0.03)
    v = np.array([50.0])
    trim, thrust_max, drag_k = 0.12, 6.0, 0.12 * 6.0 / 50.0 ** 2
    r = np.array([2.0])  # 2 rad/s at 50 m/s: 84.5 deg
    for _ in range(20000):
        bank, _, thrust, _ = attitude_setpoints(r, r, v, np.array([50.0]), np.zeros(n), np.zeros(n),
                                                np.radians([88.0]), (np.radians([-25.0]), np.radians([20.0])),
                                                np.array([trim]), loops, dt)
        # an airframe whose drag hardly grows in the turn: the feed-forward (5x trim) is 0.48 too much
        v = v + (thrust * thrust_max - drag_k * v * v) * dt
    assert abs(float(v[0]) - 50.0) < 0.05
