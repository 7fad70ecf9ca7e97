"""Reports judge ranges against the target's own reports, so a wrong estimate cannot hide.

The numbers here are worked out by hand from positions placed on purpose; the
recorder is fed directly, as ``run`` feeds it (estimate per tick, reports as they come).
"""
import math

import numpy as np
import pytest

from mission_files import paper, perfect_sensing
from mavformation.mission import parse_mission
from mavformation.plan import make_plan
from mavformation.report import (VERDICT_ESTIMATE, VERDICT_REPORTS, VERDICT_TRUTH, Recorder, formation_problems,
                                 initial_state, interpolate_track)
from mavformation.simulate import simulate
from mavformation.step import YawRates

ORBIT_M = 25.0


def one_vehicle(noise_m: float = 1.0, duration_s: float = 20.0, window_s: float = 10.0):
    return parse_mission({
        "name": "one", "duration_s": duration_s, "step_s": 0.1, "window_s": window_s,
        "vehicles": [{"id": 1, "orbit_m": ORBIT_M, "airspeed_mps": 12.0,
                      "start": {"x_m": 0.0, "y_m": ORBIT_M, "heading_deg": 90.0}}],
        "target": {"motion": [{"duration_s": duration_s, "speed_mps": 0.0, "heading_deg": 0.0}],
                   "measurement": {"rate_hz": 10.0, "noise_m": noise_m}},
        "tolerances": {"range_m": 1.0},
    })


def recorder_for(m, x0=0.0, y0=ORBIT_M):
    plan = make_plan(m, np.array([x0]), np.array([y0]), 0.0, 0.0)
    rec = Recorder(m, plan, record_every=1)
    rec.set_plan(plan, 0.0)  # no formation: engaged from the start
    return rec


def observe(rec, t_s, x_m, y_m, target_x_m, target_y_m):
    z = np.zeros(1)
    rec.observe(t_s, np.array([x_m]), np.array([y_m]), z, target_x_m, target_y_m,
                YawRates(z, z, z, z, z, z), np.zeros(1, dtype=bool))


def fly_offset_estimate(m, offset_m: float) -> dict:
    """The vehicle holds range rho_d from an estimate ``offset_m`` west of where the target reports itself."""
    rec = recorder_for(m)
    for k in range(int(round(m.duration_s / m.step_s))):
        t = k * m.step_s
        rec.observe_target_report(t, 0.0, 0.0)  # a report every 0.1 s tick: the mission's 10 Hz
        # estimate at (-offset, 0); the vehicle on the far side of it, rho_d away from it
        observe(rec, t, -offset_m - ORBIT_M, 0.0, -offset_m, 0.0)
    return rec.report("sitl")


def test_an_estimate_20_m_off_cannot_hide():
    m = one_vehicle(noise_m=1.0)
    rep = fly_offset_estimate(m, 20.0)
    assert rep["range_error_m"]["1"]["max"] == pytest.approx(0.0, abs=1e-9)
    assert rep["range_error_vs_reports_m"]["1"]["max"] == pytest.approx(20.0, abs=1e-9)
    assert rep["range_error_vs_reports_m"]["1"]["mean"] == pytest.approx(20.0, abs=1e-9)
    assert rep["target_estimate_vs_reports_m"] == {"max": 20.0, "mean": 20.0}
    assert rep["range_verdict"] == VERDICT_REPORTS == "reports (tolerance + 2 noise_m)"
    problems = formation_problems(rep, m)
    # allowed: tolerance 1 m + 2 x noise_m 1 m
    assert problems == ["vehicle 1: range error up to 20.00 m > 3 m (vs the target's reports)"]


def test_reports_noise_allowance_passes_a_small_offset():
    """2.5 m off a 1 m-noise sensor: inside tolerance + 2 noise_m (3 m), though outside the tolerance."""
    m = one_vehicle(noise_m=1.0)
    rep = fly_offset_estimate(m, 2.5)
    assert rep["range_error_vs_reports_m"]["1"]["max"] == pytest.approx(2.5, abs=1e-9)
    assert formation_problems(rep, m) == []
    exact = one_vehicle(noise_m=0.0)  # an exact sensor allows the tolerance alone
    assert formation_problems(fly_offset_estimate(exact, 2.5), exact) == [
        "vehicle 1: range error up to 2.50 m > 1 m (vs the target's reports)"]


def test_without_reports_the_verdict_stays_on_the_estimate():
    m = one_vehicle()
    rec = recorder_for(m)
    for k in range(200):
        observe(rec, k * 0.1, -45.0, 0.0, -20.0, 0.0)  # on orbit around the estimate
    rep = rec.report("replay")
    assert rep["range_verdict"] == VERDICT_ESTIMATE
    assert rep["range_error_vs_reports_m"] is None and rep["target_estimate_vs_reports_m"] is None
    assert formation_problems(rep, m) == []
    assert rep["initial"] is None  # nobody gave one


def test_interpolate_track_by_hand():
    # given out of order, with a duplicate time: the later received (10, 0) counts at t = 1
    tt = np.array([1.0, 0.0, 2.0, 1.0])
    xx = np.array([99.0, 0.0, 10.0, 10.0])
    yy = np.array([99.0, 0.0, 20.0, 0.0])
    t = np.array([-0.1, 0.0, 0.5, 1.5, 2.05, 2.1, 2.5])
    x, y, covered = interpolate_track(t, tt, xx, yy, hold_s=0.1)
    assert covered.tolist() == [False, True, True, True, True, True, False]
    # 0.5: halfway (0,0)->(10,0); 1.5: halfway (10,0)->(10,20); 2.05, 2.1: on along the last leg, 20 m/s north
    assert x[1:6] == pytest.approx([0.0, 5.0, 10.0, 10.0, 10.0])
    assert y[1:6] == pytest.approx([0.0, 0.0, 10.0, 21.0, 22.0])
    assert np.isnan(x[[0, 6]]).all() and np.isnan(y[[0, 6]]).all()
    x, y, covered = interpolate_track(t, np.array([]), np.array([]), np.array([]), 0.1)
    assert not covered.any()


def test_range_vs_reports_interpolated_at_sample_times_by_hand():
    """Reports at 0, 1, 2 s; samples at 0.5, 1.5, 2.05 (0.05 s past the last: within one 0.1 s
    period) and 2.5 s (beyond: skipped). The vehicle sits at (5, 40), the estimate at (5, 0)."""
    m = one_vehicle(duration_s=3.0, window_s=3.0)
    rec = recorder_for(m)
    for t, x, y in ((0.0, 0.0, 0.0), (1.0, 10.0, 0.0), (2.0, 10.0, 20.0)):
        rec.observe_target_report(t, x, y)
    for t in (0.5, 1.5, 2.05, 2.5):
        observe(rec, t, 5.0, 40.0, 5.0, 0.0)
    rep = rec.report("sitl")
    # reports there: (5, 0), (10, 10), (10, 21) -> ranges 40, hypot(5, 30), hypot(5, 19)
    errors = [abs(40.0 - ORBIT_M), abs(math.hypot(5, 30) - ORBIT_M), abs(math.hypot(5, 19) - ORBIT_M)]
    assert rep["range_error_vs_reports_m"]["1"]["max"] == pytest.approx(max(errors), abs=1e-4)
    assert rep["range_error_vs_reports_m"]["1"]["mean"] == pytest.approx(sum(errors) / 3, abs=1e-4)
    est = [0.0, math.hypot(5, 10), math.hypot(5, 21)]
    assert rep["target_estimate_vs_reports_m"]["max"] == pytest.approx(max(est), abs=1e-4)
    assert rep["target_estimate_vs_reports_m"]["mean"] == pytest.approx(sum(est) / 3, abs=1e-4)
    # the estimate-based series keeps every sample, the last one too: |40 - 25| = 15
    assert rep["range_error_m"]["1"]["max"] == pytest.approx(15.0)


def test_simulate_judges_against_the_truth():
    """simulate feeds the true track as the reports: its verdict says truth and, as simulate's
    recorder is given the truth per tick too, the two series agree."""
    m = paper("balanced-cyclic")
    rep = simulate(m).report
    assert rep["range_verdict"] == VERDICT_TRUTH
    assert rep["range_error_vs_reports_m"] == rep["range_error_m"]
    assert rep["target_estimate_vs_reports_m"] == {"max": 0.0, "mean": 0.0}
    assert formation_problems(rep, m) == []


def test_initial_state_from_arrays_and_in_the_report():
    m = perfect_sensing(paper("balanced-cyclic"))
    rep = simulate(m).report
    init = rep["initial"]
    assert init["t_s"] == 0.0 and init["target_motion_t_s"] == 0.0
    assert [v["id"] for v in init["vehicles"]] == list(m.vehicle_ids)
    assert init["target"] == {"x_m": m.target.start_x_m, "y_m": m.target.start_y_m}  # exact sensing
    assert {"x_m", "y_m", "heading_deg", "airspeed_mps", "alt_m"} <= set(init["vehicles"][0])
    built = initial_state([7, 8], np.array([1.0, 2.0]), np.array([3.0, 4.0]), np.radians([-90.0, 12.0]),
                          np.array([20.0, np.nan]), np.array([100.0, 120.0]), 5.0, 6.0)
    assert built == {"t_s": 0.0, "target": {"x_m": 5.0, "y_m": 6.0}, "target_motion_t_s": None, "vehicles": [
        {"id": 7, "x_m": 1.0, "y_m": 3.0, "heading_deg": 270.0, "airspeed_mps": 20.0, "alt_m": 100.0},
        {"id": 8, "x_m": 2.0, "y_m": 4.0, "heading_deg": 12.0, "airspeed_mps": None, "alt_m": 120.0}]}
