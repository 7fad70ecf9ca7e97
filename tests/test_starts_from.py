"""`simulate --starts-from R.json`: the offline run from the state a report recorded at its first tick."""
import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from mission_files import MISSIONS
from mavformation.mission import Segment, load_mission
from mavformation.plot import history_path, load_history
from mavformation.report import InitialState, VehicleState
from mavformation.simulate import simulate
from mavformation.target import target_started_at, target_truth

FIG7 = MISSIONS / "paper" / "fig7-uniform-distance-two-orbits.yaml"


def run(*args):
    return subprocess.run([sys.executable, "-m", "mavformation", *args], capture_output=True, text=True, timeout=120)


@pytest.fixture
def short_fig7(tmp_path):
    """Fig. 7 for 30 s with an exact sensor: the first report, so the initial estimate, is the truth."""
    text = FIG7.read_text().replace("duration_s: 90\n", "duration_s: 30\n").replace("noise_m: 0.3", "noise_m: 0.0")
    path = tmp_path / "fig7-short.yaml"
    path.write_text(text)
    return path


def test_a_report_fed_back_reproduces_its_own_run(tmp_path, short_fig7):
    first, again = tmp_path / "r.json", tmp_path / "again.json"
    p = run("simulate", str(short_fig7), "--report", str(first), "--quiet")
    assert p.returncode == 0, p.stderr
    rep = json.loads(first.read_text())
    m = load_mission(short_fig7)
    init = rep["initial"]
    # the initial state is the mission's starts, and the target's start 0 s into its motion
    assert [(v["id"], v["x_m"], v["y_m"], v["heading_deg"]) for v in init["vehicles"]] == [
        (v.id, v.start.x_m, v.start.y_m, v.start.heading_deg) for v in m.vehicles]
    assert init["target"] == {"x_m": 0.0, "y_m": 0.0} and init["target_motion_t_s"] == 0.0
    p = run("simulate", str(short_fig7), "--starts-from", str(first), "--report", str(again), "--quiet")
    assert p.returncode == 0, p.stderr
    assert f"started from {first}'s initial state (target motion 0 s in)" in p.stdout
    rep2 = json.loads(again.read_text())
    assert rep2.pop("starts_from") == str(first)
    assert rep2 == rep  # the same run: final state, every statistic, the initial block


def test_a_hand_written_initial_moves_the_starts(tmp_path, short_fig7):
    starts = {1: (40.0, -10.0, 45.0), 2: (-50.0, 0.0, 180.0), 3: (0.0, 60.0, 270.0), 4: (30.0, 30.0, 10.0)}
    hand = tmp_path / "hand.json"
    hand.write_text(json.dumps({"initial": {
        "vehicles": [{"id": vid, "x_m": x, "y_m": y, "heading_deg": h} for vid, (x, y, h) in starts.items()],
        "target": {"x_m": 5.0, "y_m": -5.0}, "target_motion_t_s": None}}))
    report = tmp_path / "r.json"
    p = run("simulate", str(short_fig7), "--starts-from", str(hand), "--report", str(report), "--quiet")
    assert p.returncode == 0, p.stderr
    arrays, spec = load_history(history_path(report))
    x0, y0 = arrays["x_m"][0], arrays["y_m"][0]
    index = {vid: k for k, vid in enumerate(spec.ids)}
    for vid, (x, y, _) in starts.items():
        assert (x0[index[vid]], y0[index[vid]]) == (x, y)
    assert (arrays["target_x_m"][0], arrays["target_y_m"][0]) == (5.0, -5.0)
    rep = json.loads(report.read_text())
    m = load_mission(short_fig7)
    # missing airspeeds and altitudes are the mission's; the headings are the given ones
    assert [(v["heading_deg"], v["airspeed_mps"], v["alt_m"]) for v in rep["initial"]["vehicles"]] == [
        (starts[v.id][2], v.airspeed_mps, v.altitude_m) for v in m.vehicles]


def test_target_motion_starts_where_the_report_says():
    """12 s into a motion of 10 s north then east at 2 m/s: from (100, 50) the target goes east."""
    m = load_mission(FIG7)
    target = replace(m.target, segments=(Segment(10.0, 2.0, 0.0, 0.0), Segment(80.0, 2.0, 90.0, 0.0)))
    moved = target_started_at(target, 100.0, 50.0, 12.0)
    x, y, vx, vy = target_truth(moved, np.array([0.0, 5.0]), 12.0)
    assert x == pytest.approx([100.0, 110.0]) and y == pytest.approx([50.0, 50.0])
    assert vx == pytest.approx([2.0, 2.0]) and vy == pytest.approx([0.0, 0.0], abs=1e-12)
    # and simulate flies it so: the history's target (the truth) starts there, heading east
    m = replace(m, target=target, duration_s=10.0)
    init = InitialState(tuple(VehicleState(v.id, v.start.x_m, v.start.y_m, v.start.heading_deg, None, None)
                              for v in m.vehicles), 100.0, 50.0, 12.0)
    result = simulate(m, starts_from=init)
    h = result.history.arrays(result.plan)
    assert h["target_x_m"][0] == pytest.approx(100.0) and h["target_y_m"][0] == pytest.approx(50.0)
    k = int(np.searchsorted(h["t_s"], 5.0))
    assert h["target_x_m"][k] == pytest.approx(100.0 + 2.0 * h["t_s"][k]) and h["target_y_m"][k] == pytest.approx(50.0)
    assert result.report["initial"]["target_motion_t_s"] == 12.0


def test_without_the_option_simulate_is_unchanged():
    m = load_mission(FIG7)
    assert simulate(m, seed=2).report == simulate(m, seed=2, starts_from=None).report


@pytest.mark.parametrize("content, expected", [
    ("{not json", "not valid JSON (Expecting property name enclosed in double quotes: line 1 column 2 (char 1)); "
                  "expected a report written by simulate or run --report"),
    (json.dumps({"version": 1, "final": {}}),
     "initial: missing; expected the state at the first tick (reports of version 2 or later record it)"),
    (json.dumps({"initial": {"vehicles": [{"id": 9, "x_m": 0, "y_m": 0, "heading_deg": 0}],
                             "target": {"x_m": 0, "y_m": 0}}}),
     "initial.vehicles[0].id: 9 is not a vehicle id of mission fig7-uniform-distance-two-orbits (vehicles: 1, 2, 3, 4)"),
    (json.dumps({"initial": {"vehicles": [{"id": 1, "x_m": 0, "y_m": 0, "heading_deg": 0}],
                             "target": {"x_m": 0, "y_m": 0}}}),
     "initial.vehicles: no state for vehicle(s) 2, 3, 4 of mission fig7-uniform-distance-two-orbits; "
     "expected one entry per vehicle"),
    (json.dumps({"initial": {"vehicles": [{"id": v, "x_m": 0, "y_m": "a", "heading_deg": 0} for v in (1, 2, 3, 4)],
                             "target": {"x_m": 0, "y_m": 0}}}),
     "initial.vehicles[0].y_m: expected a number, got 'a'"),
], ids=["not-json", "no-initial", "other-id", "missing-id", "not-a-number"])
def test_a_bad_starts_from_is_one_line(tmp_path, content, expected):
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    p = run("simulate", str(FIG7), "--starts-from", str(bad), "--quiet")
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr == f"error: {bad}: {expected}\n"
