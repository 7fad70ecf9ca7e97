"""Target estimator: constant, piecewise-constant and turning motion, noise and gaps."""
import numpy as np
import pytest

from mavformation.estimation import TargetEstimator
from mavformation.mission import Measurement, Segment, Target
from mavformation.target import target_truth


def run(segments, noise_m=0.5, rate_hz=10.0, dropout=0.1, accel=0.5, seed=0, duration=60.0):
    target = Target(200, 0.0, 0.0, tuple(segments), Measurement(rate_hz, noise_m, dropout), accel)
    t = np.arange(0, duration, 1 / rate_hz)
    x, y, vx, vy = target_truth(target, t)
    rng = np.random.default_rng(seed)
    est = TargetEstimator(accel, noise_m)
    pos_err, vel_err = [], []
    for k in range(len(t)):
        if k == 0 or rng.random() >= dropout:
            est.report(t[k], x[k] + rng.normal(0, noise_m), y[k] + rng.normal(0, noise_m))
        e = est.estimate(t[k])
        pos_err.append(np.hypot(e.x_m - x[k], e.y_m - y[k]))
        vel_err.append(np.hypot(e.vx_mps - vx[k], e.vy_mps - vy[k]))
    return t, np.array(pos_err), np.array(vel_err)


def test_truth_of_segments():
    target = Target(200, 0.0, 0.0, (Segment(10, 2.0, 90.0, 0.0), Segment(10, 2.0, None, 9.0)), Measurement(10, 0, 0), 0.5)
    x, y, vx, vy = target_truth(target, np.array([10.0, 20.0, 25.0, 20.0 - 1e-9]))
    assert (x[0], y[0]) == (pytest.approx(20.0), pytest.approx(0.0))
    # 10 s at 9 deg/s: a quarter circle of radius 2 / rad(9) from heading east to south
    r = 2.0 / np.radians(9.0)
    assert (x[1], y[1]) == (pytest.approx(20 + r), pytest.approx(-r))
    assert (vx[3], vy[3]) == (pytest.approx(0.0, abs=1e-6), pytest.approx(-2.0))
    # after the last segment it keeps that motion: 5 s more of the turn, 45 deg past south
    assert (vx[2], vy[2]) == (pytest.approx(-2 * np.sin(np.radians(45))), pytest.approx(-2 * np.cos(np.radians(45))))


def test_constant_velocity():
    t, pos, vel = run([Segment(60, 3.0, 45.0, 0.0)], accel=0.1)
    late = t > 20
    assert vel[late].mean() < 0.15 and pos[late].mean() < 0.3


def test_piecewise_constant_velocity_recovers():
    t, pos, vel = run([Segment(30, 3.0, 0.0, 0.0), Segment(30, 3.0, 90.0, 0.0)], accel=0.5)
    assert vel[(t > 20) & (t < 30)].mean() < 0.3
    assert vel[(t > 30) & (t < 31)].max() > 2.0          # the step is real...
    assert vel[(t > 40) & (t < 60)].mean() < 0.35        # ...and is followed within 10 s


def test_smooth_turn_bounded():
    t, pos, vel = run([Segment(60, 3.0, 0.0, 6.0)], accel=0.5)
    assert vel[t > 15].max() < 1.0 and pos[t > 15].max() < 1.5


def test_gaps_predict_forward():
    est = TargetEstimator(0.1, 0.01)
    for k in range(50):
        est.report(k * 0.1, 2.0 * k * 0.1, 0.0)
    e = est.estimate(10.0)  # 5 s without a report
    assert e.x_m == pytest.approx(20.0, abs=0.2) and e.vx_mps == pytest.approx(2.0, abs=0.05)
