"""Formations that change in flight (issue 15): phases parsed, switched at a time or once
settled, blended without a bank step, judged each on its own window, offline and over the shim."""
import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from mission_files import MISSIONS
from mavformation.laws.geometry import separation_angle_rad
from mavformation.mission import MissionError, load_mission, parse_mission
from mavformation.model import G_MPS2
from mavformation.simulate import simulate

THREE = MISSIONS / "fixed-wing" / "phases-three.yaml"
NINE = MISSIONS / "beyond" / "phases-line-triangle-ring.yaml"


def _raw(path: Path = THREE) -> dict:
    return yaml.safe_load(path.read_text())


def _error(data: dict) -> str:
    with pytest.raises(MissionError) as info:
        parse_mission(data, "m.yaml")
    return str(info.value)


def test_phases_parse_with_their_own_layers_orbits_and_starts():
    m = load_mission(THREE)
    assert [p.name for p in m.phases] == ["ring", "arc", "wide"]
    assert m.layers == m.phases[0].layers  # the first phase is the mission's formation from the start
    arc, wide = m.phases[1], m.phases[2]
    assert (arc.start, arc.settled_for_s, arc.timeout_s) == ("settled", 30.0, 150.0)
    assert (wide.start, wide.at_s) == ("at", 300.0)
    assert [v.orbit_m for v in m.in_phase(2).vehicles] == [120.0] * 3
    assert [v.orbit_m for v in m.in_phase(1).vehicles] == [100.0] * 3
    assert m.in_phase(1).layers[0].law == "chain_angle"


@pytest.mark.parametrize("edit, expected", [
    (lambda d: d["phases"][0].update(start={"at_s": 10}), "phases[0].start: the first phase starts with the mission"),
    (lambda d: d["phases"][1].pop("start"), "phases[1].start: missing"),
    (lambda d: d["phases"][1].update(start={"at_s": 10, "settled_for_s": 5}), "phases[1].start.at_s: expected exactly one"),
    (lambda d: d["phases"][2].update(orbits_m={1: 150}), "phases[2].orbits_m.2: breaks eq. (10)"),
    (lambda d: d["phases"][2].update(orbits_m={9: 150}), "phases[2].orbits_m.9: 9 is not a vehicle id"),
    (lambda d: d["phases"][2].update(orbits_m={1: 20, 2: 20, 3: 20}), "phases[2].orbits_m.1: a 20 m orbit"),
    (lambda d: d["formation"].update(layers=[]), "formation.layers: a mission with phases lists its layers"),
    (lambda d: d["phases"][1].update(name="ring"), "phases: phase names must be unique"),
    (lambda d: d["phases"][2]["layers"][0].update(members=[1, 2, 7]), "phases[2].layers[0].members[2]: 7 is not"),
])
def test_bad_phases_are_one_line_naming_the_field(edit, expected):
    data = _raw()
    edit(data)
    message = _error(data)
    assert expected in message and "\n" not in message


def _window_angles_deg(history, report_phase, seeker_id, sought_id, ids):
    """A link's mean separation angle over a phase's judged window, from the history's positions."""
    t = np.asarray(history.t_s)
    x, y = np.asarray(history.x_m), np.asarray(history.y_m)
    tx, ty = np.asarray(history.target_x_m)[:, None], np.asarray(history.target_y_m)[:, None]
    bearing = np.arctan2(x - tx, y - ty)
    i, j = ids.index(seeker_id), ids.index(sought_id)
    win = (t >= report_phase["to_s"] - 40.0) & (t < report_phase["to_s"])
    a = separation_angle_rad(bearing[win, i], bearing[win, j])
    return math.degrees(math.atan2(np.sin(a).mean(), np.cos(a).mean())) % 360.0


@pytest.fixture(scope="module")
def three():
    return simulate(load_mission(THREE), seed=0)


def test_phases_switch_in_order_and_each_is_judged_on_its_window(three):
    rep = three.report
    ring, arc, wide = rep["phases"]
    assert [p["name"] for p in rep["phases"]] == ["ring", "arc", "wide"] and rep["phase"] == "wide"
    assert ring["ended_by"] == "settled" and ring["engaged_at_s"] + 30.0 <= ring["to_s"] < 150.0
    assert arc["from_s"] == ring["to_s"] and arc["ended_by"] == "at 300 s" and arc["to_s"] == 300.0
    assert wide["from_s"] == 300.0 and wide["ended_by"] == "mission end" and wide["to_s"] == 480.0
    assert wide["orbits_m"] == {"1": 120.0, "2": 120.0, "3": 120.0}
    # the wide ring engages once every vehicle is within engage_within_m of its new orbit
    assert 300.0 < wide["engaged_at_s"] < 340.0
    # the arc's links, measured here from the history over its last 40 s: 40 deg behind each leader
    for link in arc["links"]:
        measured = _window_angles_deg(three.history, arc, link["from"], link["to"], list(three.plan.ids))
        assert abs(measured - link["angle_deg"]["mean"]) < 0.5
        assert abs((measured - 40.0 + 180) % 360 - 180) < 8.0
    assert not any(rep["phases"][k]["balanced_layers"] == [] for k in (0, 2))


def test_a_phase_failing_its_window_fails_the_verdict_by_name(three):
    from mavformation.report import formation_problems
    m = load_mission(THREE)
    assert formation_problems(three.report, m) == []
    tight = replace(m, tolerances=replace(m.tolerances, angle_deg=0.1))
    problems = formation_problems(three.report, tight)
    assert problems and all(p.startswith("phase ") for p in problems)
    assert any(p.startswith("phase arc: link") for p in problems)


def _bank_rate_dps(history, airspeed_mps, max_rate_rps, around_s, span_s):
    """The fastest change of the coordinated bank asked for, atan(V u / g), near each switch."""
    t = np.asarray(history.t_s)
    u = np.clip(np.asarray(history.total_rps), -max_rate_rps, max_rate_rps)
    bank = np.degrees(np.arctan(airspeed_mps * u / G_MPS2))
    rate = np.abs(np.diff(bank, axis=0)) / np.diff(t)[:, None]
    near = np.zeros(len(rate), dtype=bool)
    for s in around_s:
        near |= (t[1:] > s - 0.5) & (t[1:] < s + span_s + 1.0)
    return float(rate[near].max())


def test_a_switch_is_bumpless_and_a_hard_one_is_not(three):
    """With the mission's 8 s blend the bank asked for moves slower than the airframe can roll
    (its roll_rate_max_dps) through every later switch and engagement; with no blend it jumps."""
    m = load_mission(THREE)
    roll_rate_dps = m.vehicles[0].airframe.roll_rate_max_dps
    speed, max_rate = three.plan.airspeed_mps, three.plan.max_yaw_rate_rps
    switches = [p["from_s"] for p in three.report["phases"][1:]] + [three.report["phases"][2]["engaged_at_s"]]
    blended = _bank_rate_dps(three.history, speed, max_rate, switches, 8.0)
    hard_m = replace(m, phases=tuple(replace(p, transition_s=0.0) for p in m.phases))
    hard = simulate(hard_m, seed=0)
    hard_switches = [p["from_s"] for p in hard.report["phases"][1:]] + [hard.report["phases"][2]["engaged_at_s"]]
    jumped = _bank_rate_dps(hard.history, speed, max_rate, hard_switches, 0.0)
    assert blended < 0.5 * roll_rate_dps < roll_rate_dps < jumped


@pytest.mark.slow
def test_fig8_lines_then_triangles_then_one_ring():
    rep = simulate(load_mission(NINE), seed=0).report
    lines, triangles, ring = rep["phases"]
    assert lines["ended_by"] == "settled" and triangles["ended_by"] == "settled"
    assert [len(l["members"]) for l in ring["balanced_layers"]] == [9]
    assert {l["law"] for l in triangles["links"] if l["layer"] != "leaders"} == {"chain_distance"}
    from mavformation.report import formation_problems
    assert formation_problems(rep, load_mission(NINE)) == []


@pytest.mark.slow
def test_phases_over_the_shim_agree_with_simulate(three, tmp_path):
    """run --sitl --lockstep: the same phases, switched as simulate switches them, each passing,
    and the live view names the phase."""
    out = tmp_path / "r.json"
    p = subprocess.run([sys.executable, "-m", "mavformation", "run", str(THREE), "--sitl", "--lockstep",
                        "--report", str(out)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    run = json.loads(out.read_text())
    sim = three.report
    assert [ph["name"] for ph in run["phases"]] == ["ring", "arc", "wide"]
    assert [ph["ended_by"] for ph in run["phases"]] == [ph["ended_by"] for ph in sim["phases"]]
    assert abs(run["phases"][0]["to_s"] - sim["phases"][0]["to_s"]) < 10.0
    assert run["phases"][1]["to_s"] == pytest.approx(300.0, abs=0.1)
    assert run["formation_reached"] is True
    text = p.stdout + p.stderr
    assert "phase arc (2/3) from" in text and "formation: phase wide (3/3): engaged" in text
