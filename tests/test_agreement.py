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
import subprocess
import sys
from collections import defaultdict

import pytest

from mission_files import MISSIONS, paper
from mavformation.simulate import simulate

# slow: flights over MAVLink, left out by -m "not slow"; one worker flies them all, so that
# the determinism test gets the agreement test's flight of fig6 instead of flying it again
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("agreement")]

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


def fly_lockstep(name: str, report) -> dict:
    """``run --sitl --lockstep`` of a paper mission; its report."""
    p = subprocess.run([sys.executable, "-m", "mavformation", "run", str(MISSIONS / "paper" / f"{name}.yaml"),
                        "--sitl", "--lockstep", "--report", str(report), "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0 and report.exists(), p.stderr
    return json.loads(report.read_text())


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """Each mission's first lock-step flight, flown once for the module: the determinism test
    compares its second flight with the one the agreement test judged."""
    reports: dict[str, dict] = {}

    def get(name: str) -> dict:
        if name not in reports:
            reports[name] = fly_lockstep(name, tmp_path_factory.mktemp("flown") / f"{name}.json")
        return reports[name]
    return get


@pytest.mark.parametrize("name", ["fig6-uniform-angle-two-orbits", "fig7-uniform-distance-two-orbits",
                                  "fig8a-balanced-line", "fig9-avoidance-on", "fig9-avoidance-safety"])
def test_run_sitl_agrees_with_simulate(flown, name):
    run = flown(name)
    sim = simulate(paper(name), seed=0).report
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


def test_lockstep_runs_are_the_same_run_after_run(flown, tmp_path):
    """Two lock-step flights of one mission: every figure they report is the same."""
    name = "fig6-uniform-angle-two-orbits"
    reports = [flown(name), fly_lockstep(name, tmp_path / "again.json")]
    # set by the wall clock: how long ticks took, GCS heartbeats (bytes on the links), and how
    # often the frozen shim greeted the controller during preflight (its repeats are refused)
    # the I/O thread sends the 1 Hz heartbeat when it wakes: link_bytes_per_s moves by a beat or so
    wall = {"tick_latency_ms", "refused", "link_bytes_per_s"}
    a, b = ({k: v for k, v in r.items() if k not in wall} for r in reports)
    assert a == b
    accepted = [{s: c["accepted"] for s, c in r["refused"]["clock"].items()} for r in reports]
    assert accepted[0] == accepted[1]
