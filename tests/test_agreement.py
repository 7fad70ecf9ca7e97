"""Item 9 of issue 4: `run --sitl` reaches the formation `simulate` reaches, over real UDP.

The bar: link angles within 2 deg, distances within 0.5 m, range errors within
0.5 m of the simulated ones over the final window. The shim's target draws the
same noise and dropouts as ``simulate`` for the same seed (0 on both sides), so
the two see the same reports; what differs is everything MAVLink brings:
transport, telemetry age, the autopilot's bank and thrust, its 100 Hz loop.

The flights run lock-step (``--lockstep``): the shim's time moves only when the
controller's tick is done, so a busy machine changes how long a run takes, never
what it flies, and the same run gives the same figures every time.

Links are compared per layer as sorted lists: when two gaps are nearly equal at
engagement, the two runs may open a chain at different members, which names the
links differently but gives the same shape.
"""
import json
from pathlib import Path
import subprocess
import sys
from collections import defaultdict

import pytest

from mission_files import MISSIONS, cut_short, paper
from mavformation.mission import load_mission
from mavformation.simulate import simulate

# slow: flights over MAVLink, left out by -m "not slow". Not one xdist group: the five flights
# were 6-12 minutes on one worker; spread, they share the two (CI flies two of them). That the same lock-step flight
# gives the same report run after run is tests/test_golden.py's (against a recorded set)
pytestmark = pytest.mark.slow

BAR = {"angle_deg": 2.0, "distance_m": 0.5, "range_m": 0.5}


def angdiff(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


def shapes(report):
    """Per layer: the links' mean angles (around their set-points) and distances, sorted."""
    out = defaultdict(list)
    for link in report["links"]:
        if link["check"] == "none":  # all-to-all pairs: judged through the layer's gaps
            continue
        off = (link["angle_deg"]["mean"] - link["intended_angle_deg"] + 180.0) % 360.0 - 180.0
        out[link["layer"]].append((round(link["intended_angle_deg"], 3), round(link["intended_distance_m"], 3),
                                   link["intended_angle_deg"] + off, link["distance_m"]["mean"]))
    # links with the same set-points are interchangeable; others pair by their set-points
    return {layer: [v[2:] for v in sorted(links)] for layer, links in out.items()}


# mission seconds flown where the whole 90 s is not needed (both sides fly the same cut; the suite
# is bound by CPU). fig6 settles at 22 s, fig9 with the filter at 63 s (simulate); at these cuts
# the largest differences were 0.08 m and 0.04 deg (fig6), 0.08 m and 0.42 deg (fig9), of 0.5 and 2
FLOWN_S = {"fig6-uniform-angle-two-orbits": 45, "fig9-avoidance-safety": 75}


def mission_path(name: str, folder) -> Path:
    """The paper mission's file, cut to FLOWN_S where it says."""
    path = MISSIONS / "paper" / f"{name}.yaml"
    return cut_short(path, folder, FLOWN_S[name]) if name in FLOWN_S else path


def fly_lockstep(path: Path, report) -> dict:
    """``run --sitl --lockstep`` of a mission file; its report."""
    p = subprocess.run([sys.executable, "-m", "mavformation", "run", str(path),
                        "--sitl", "--lockstep", "--report", str(report), "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0 and report.exists(), p.stderr
    return json.loads(report.read_text())


# CI: two orbits through virtual agents (6), and avoidance with its safety filter (9); the other
# three (by distance, the balanced line, avoidance alone) with MAVFORMATION_EXHAUSTIVE=1
@pytest.mark.parametrize("name", ["fig6-uniform-angle-two-orbits",
                                  pytest.param("fig7-uniform-distance-two-orbits", marks=pytest.mark.exhaustive),
                                  pytest.param("fig8a-balanced-line", marks=pytest.mark.exhaustive),
                                  pytest.param("fig9-avoidance-on", marks=pytest.mark.exhaustive),
                                  "fig9-avoidance-safety"])
def test_run_sitl_agrees_with_simulate(tmp_path, name):
    path = mission_path(name, tmp_path)
    run = fly_lockstep(path, tmp_path / f"{name}.json")
    sim = simulate(load_mission(path), seed=0).report
    for vid, err in run["range_error_m"].items():
        assert abs(err["max"] - sim["range_error_m"][vid]["max"]) <= BAR["range_m"], (vid, err, sim["range_error_m"][vid])
    run_shapes, sim_shapes = shapes(run), shapes(sim)
    assert run_shapes.keys() == sim_shapes.keys()
    for layer, links in run_shapes.items():
        for (a_deg, a_m), (b_deg, b_m) in zip(links, sim_shapes[layer]):
            assert angdiff(a_deg, b_deg) <= BAR["angle_deg"], (layer, links, sim_shapes[layer])
            assert abs(a_m - b_m) <= BAR["distance_m"], (layer, links, sim_shapes[layer])
    for a, b in zip(run["balanced_layers"], sim["balanced_layers"]):
        for ga, gb in zip(sorted(a["gaps_deg"]), sorted(b["gaps_deg"])):
            assert abs(ga - gb) <= BAR["angle_deg"]
    if name.startswith("fig9-avoidance"):  # avoidance (and the safety filter) hold over MAVLink as offline
        assert run["min_separation_m"] >= sim["min_separation_m"] - 0.5, (run["min_separation_m"], sim["min_separation_m"])
    assert run["disengage"] == {str(v): "ok" for v in paper(name).vehicle_ids}
