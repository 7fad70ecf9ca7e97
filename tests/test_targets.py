"""Several targets (issue 15): each a MAVLink system of its own, each tracked by the layers
that name it; a target that stops reporting hands its group to the nearest other target
(join) or leaves it circling its last estimate (loiter). Offline and over the shim."""
import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import yaml

from mission_files import MISSIONS, cut_short
from mavformation.mission import MissionError, load_mission, parse_mission
from mavformation.report import formation_problems
from mavformation.simulate import simulate
from mavformation.target import target_truth

TWO = MISSIONS / "beyond" / "two-targets.yaml"
RING_A, RING_B = [0, 1, 2], [3, 4, 5]  # vehicles 1-3 and 4-6, by index


def _raw() -> dict:
    return yaml.safe_load(TWO.read_text())


def test_targets_and_the_layers_that_name_them():
    m = load_mission(TWO)
    assert [(t.name, t.sysid, t.on_lost) for t in m.all_targets] == [("A", 200, "join"), ("B", 201, "join")]
    assert m.target is m.all_targets[0]
    assert m.target_of() == (0, 0, 0, 1, 1, 1)
    assert (m.all_targets[1].start_x_m, m.all_targets[1].start_y_m) == (800.0, 0.0)


@pytest.mark.parametrize("edit, expected", [
    (lambda d: d["formation"]["layers"][1].update(target="C"), "formation.layers[1].target: 'C' is not a target"),
    (lambda d: (d["formation"]["layers"][1].update(law="chain_angle", separation_deg=30),
                d["formation"]["layers"].append({"name": "x", "law": "chain_angle", "members": [3, 4],
                                                 "separation_deg": 30, "target": "B"})),
     "formation.layers[2].target: vehicle 3 tracks A in layer 'ringA'"),
    (lambda d: d["targets"][1].update(sysid=200), "targets[1].sysid: 200 is also target A's"),
    (lambda d: d["targets"][1].update(sysid=4), "targets[1].sysid: 4 is also a vehicle id"),
    (lambda d: d["targets"][1].update(name="A"), "targets: target names must be unique"),
    (lambda d: d["targets"][1].pop("name"), "targets[1].name: missing"),
    (lambda d: d["targets"][1].update(on_lost="hover"), "targets[1].on_lost: expected one of join, loiter"),
    (lambda d: d.update(target=d["targets"][0]), "targets: give target (one) or targets (several), not both"),
    (lambda d: d["targets"][1]["motion"][0].update(speed_mps=30), "targets[1].motion[0].speed_mps"),
])
def test_bad_targets_are_one_line_naming_the_field(edit, expected):
    data = _raw()
    edit(data)
    with pytest.raises(MissionError) as info:
        parse_mission(data, "m.yaml")
    assert expected in str(info.value) and "\n" not in str(info.value)


def _ranges_at_end(history, centre_x, centre_y, cols, seconds=40.0):
    """Mean distance of vehicles ``cols`` from a centre over the last ``seconds``, from the history."""
    t = np.asarray(history.t_s)
    x, y = np.asarray(history.x_m), np.asarray(history.y_m)
    win = t >= t[-1] - seconds
    cx, cy = np.broadcast_to(centre_x, t.shape)[win], np.broadcast_to(centre_y, t.shape)[win]
    return np.hypot(x[win][:, cols] - cx[:, None], y[win][:, cols] - cy[:, None]).mean(axis=0)


def _truth(m, k, t_s):
    x, y, _, _ = target_truth(m.all_targets[k], np.asarray(t_s, dtype=float))
    return x, y


def test_each_ring_orbits_its_own_target():
    m = load_mission(TWO)
    r = simulate(m, seed=0)
    assert formation_problems(r.report, m) == []
    t = np.asarray(r.history.t_s)
    assert _ranges_at_end(r.history, *_truth(m, 0, t), RING_A) == pytest.approx([100.0] * 3, abs=3.0)
    assert _ranges_at_end(r.history, *_truth(m, 1, t), RING_B) == pytest.approx([120.0] * 3, abs=3.0)
    assert "targets_lost" not in r.report


def test_a_lost_target_hands_its_group_to_the_nearest_other():
    """B silent from 150 s: lost 10 s later; ring B flies on to A and circles it on its own 120 m orbits."""
    m = load_mission(TWO)
    r = simulate(m, seed=0, outages=[(201, 150.0, 400.0)])
    assert 159.7 <= r.report["targets_lost"]["B"] <= 160.0
    assert list(r.plan.target_of) == [0] * 6
    t = np.asarray(r.history.t_s)
    assert _ranges_at_end(r.history, *_truth(m, 0, t), RING_B) == pytest.approx([120.0] * 3, abs=4.0)
    assert _ranges_at_end(r.history, *_truth(m, 0, t), RING_A) == pytest.approx([100.0] * 3, abs=3.0)
    assert formation_problems(r.report, m) == []  # ring B judged about A from then on


def test_loiter_leaves_the_group_circling_the_last_estimate():
    m = load_mission(TWO)
    targets = (m.all_targets[0], replace(m.all_targets[1], on_lost="loiter"))
    m = replace(m, targets=targets)
    r = simulate(m, seed=0, outages=[(201, 150.0, 400.0)])
    lost_s = r.report["targets_lost"]["B"]
    held_x, held_y = _truth(m, 1, [lost_s])  # a constant-velocity target: the estimate holds its truth then
    assert _ranges_at_end(r.history, held_x[0], held_y[0], RING_B) == pytest.approx([120.0] * 3, abs=6.0)
    bx, by = _truth(m, 1, [399.0])  # B itself drove on, 360 m further
    assert (_ranges_at_end(r.history, bx[0], by[0], RING_B) > 250.0).all()
    assert list(r.plan.target_of) == [0, 0, 0, 1, 1, 1]
    # judged about the point it circles (its gaps), and the verdict names the loss
    assert r.report["balanced_layers"][1]["gap_error_deg"] < 3.0
    assert formation_problems(r.report, m) == [f"target B lost at {lost_s:g} s: its group circled its last estimate"]


def _fly(tmp_path, *extra, duration_s: int | None = None):
    """two-targets over the shim in lock-step; flown for ``duration_s`` (mission time) if given."""
    out = tmp_path / "r.json"
    mission = TWO if duration_s is None else cut_short(TWO, tmp_path, duration_s)
    p = subprocess.run([sys.executable, "-m", "mavformation", "run", str(mission), "--sitl", "--lockstep",
                        "--report", str(out), "--quiet", *extra], capture_output=True, text=True, timeout=300)
    return p, (json.loads(out.read_text()) if out.exists() else None)


@pytest.mark.slow
def test_two_rovers_over_the_shim_each_a_system_and_a_ring(tmp_path):
    # 250 s of the mission's 400: nothing is lost here, both rings are reached and judged on the last
    # 40 s, and the suite is bound by CPU
    p, rep = _fly(tmp_path, duration_s=250)
    assert p.returncode == 0, p.stderr[-2000:]
    assert {name: t["sysid"] for name, t in rep["targets"].items()} == {"A": 200, "B": 201}
    assert all(t["reports"] > 1000 and t["lost_at_s"] is None for t in rep["targets"].values())
    assert rep["formation_reached"] is True and rep["duration_s"] == pytest.approx(250.0, abs=0.1)
    final = {v["id"]: (v["x_m"], v["y_m"]) for v in rep["final"]["vehicles"]}
    m = load_mission(TWO)
    # the rovers drive on after the mission's 400 s (target_truth keeps the last segment): at the end
    ax, ay = _truth(m, 0, [rep["duration_s"]])
    bx, by = _truth(m, 1, [rep["duration_s"]])
    for vid in (1, 2, 3):
        assert abs(np.hypot(final[vid][0] - ax[0], final[vid][1] - ay[0]) - 100.0) < 8.0
    for vid in (4, 5, 6):
        assert abs(np.hypot(final[vid][0] - bx[0], final[vid][1] - by[0]) - 120.0) < 8.0


@pytest.mark.slow
def test_a_rover_lost_over_the_shim_hands_its_ring_to_the_other(tmp_path):
    """The shim's radio rehearsal silences rover B at 150 s: the controller warns, calls it lost
    at its lost_after_s, and ring B re-forms about A; the run goes on and ends well. The whole
    400 s: cut to 300, ring B's gaps over the shim were still 4.2 deg off in the mean (exit 5)."""
    p, rep = _fly(tmp_path, "--link-loss", "201@150")
    assert p.returncode == 0, p.stderr[-2000:]
    assert 159.0 <= rep["targets"]["B"]["lost_at_s"] <= 161.0 and rep["targets"]["A"]["lost_at_s"] is None
    assert any("target B lost" in w and "joins A" in w for w in rep["warnings"])
    m = load_mission(TWO)
    ax, ay = _truth(m, 0, [rep["duration_s"]])
    for v in rep["final"]["vehicles"]:
        orbit = 100.0 if v["id"] <= 3 else 120.0
        assert abs(np.hypot(v["x_m"] - ax[0], v["y_m"] - ay[0]) - orbit) < 8.0


@pytest.mark.slow
def test_a_rover_lost_with_loiter_over_the_shim_fails_the_verdict_by_name(tmp_path):
    """on_lost: loiter: ring B circles B's last estimate; the run names the loss and exits 5.
    200 s of the mission's 400: the loss at 160 s is what is judged."""
    data = _raw()
    data["targets"][1]["on_lost"] = "loiter"
    data["duration_s"] = 200
    mission = tmp_path / "two-loiter.yaml"
    mission.write_text(yaml.safe_dump(data))
    out = tmp_path / "r.json"
    p = subprocess.run([sys.executable, "-m", "mavformation", "run", str(mission), "--sitl", "--lockstep",
                        "--link-loss", "201@150", "--report", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=300)
    rep = json.loads(out.read_text())
    assert p.returncode == 5, p.stderr[-2000:]
    assert 159.0 <= rep["targets_loitered"]["B"] <= 161.0 and rep["formation_reached"] is False
    assert "target B lost at" in p.stdout + p.stderr
