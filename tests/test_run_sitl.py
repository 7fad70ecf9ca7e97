"""``mavformation run --sitl``: the controller flies the shim over real UDP sockets."""
import json
import re
import signal
from pathlib import Path
import subprocess
import sys
import time

import pytest

from mission_files import MISSIONS, cut_short
from mavformation.mission import load_mission
from mavformation.simulate import simulate

pytestmark = pytest.mark.slow  # flights over MAVLink: left out by -m "not slow"

CYCLIC = str(MISSIONS / "fixed-wing" / "cyclic-three.yaml")
CYCLIC_HEADING = str(MISSIONS / "fixed-wing" / "cyclic-three-heading.yaml")
CYCLIC_FOUR = str(MISSIONS / "fixed-wing" / "cyclic-four.yaml")
CYCLIC_PX4 = str(MISSIONS / "fixed-wing" / "cyclic-three-px4.yaml")


def run(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "mavformation", "run", *args], capture_output=True,
                          text=True, timeout=timeout)


FLOWN_S = 150   # of the missions' 240: the companion's three controllers reach the same ring by then


@pytest.mark.parametrize("mission", [CYCLIC_PX4, CYCLIC_HEADING], ids=["attitude-ardupilot-and-px4", "heading"])
def test_run_sitl_reaches_the_simulated_formation_and_hands_back(tmp_path, mission):
    """Attitude: vehicles 1 and 2 on ArduPlane in GUIDED, 3 on PX4 in OFFBOARD. Both flown for
    FLOWN_S and compared with simulate of the same."""
    px4 = mission == CYCLIC_PX4
    mission = str(cut_short(mission, tmp_path, FLOWN_S))
    report, tlog, plot = tmp_path / "r.json", tmp_path / "run.tlog", tmp_path / "run.png"
    p = run(mission, "--sitl", "--lockstep", "--report", str(report), "--tlog", str(tlog), "--plot", str(plot))
    assert p.returncode == 0, p.stderr
    assert plot.read_bytes()[:4] == b"\x89PNG"
    # the log is what pymavlink's own tools read: timestamps plus raw packets, both directions
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    seen = {}
    while True:
        msg = log.recv_match()
        if msg is None:
            break
        key = (msg.get_type(), msg.get_srcSystem())
        seen[key] = seen.get(key, 0) + 1
    assert seen[("GLOBAL_POSITION_INT", 200)] > 500       # the target's reports, received
    if px4:
        setpoint_hz = load_mission(mission).vehicles[0].telemetry.setpoint_hz   # the radio default's, 4 Hz
        assert seen[("SET_ATTITUDE_TARGET", 255)] > 0.95 * 3 * FLOWN_S * setpoint_hz  # our setpoints, sent
        # the live view names each autopilot's own mode
        assert "OFFBOARD" in views_of(p.stderr, 3) and "GUIDED" in views_of(p.stderr, 1)
        assert "engaged: vehicle(s) [1, 2, 3] in GUIDED/OFFBOARD" in p.stderr
    else:
        assert seen[("COMMAND_LONG", 255)] > 0.83 * 3 * FLOWN_S * 4  # GUIDED_CHANGE_HEADING at 4 Hz
    assert seen[("HEARTBEAT", 1)] > 100
    replot = tmp_path / "replay.png"  # the log alone, judged against the mission, draws the panels again
    q = subprocess.run([sys.executable, "-m", "mavformation", "plot", str(tlog), "--mission", mission,
                        "-o", str(replot)], capture_output=True, text=True, timeout=120)
    assert q.returncode == 0, q.stderr
    assert replot.read_bytes()[:4] == b"\x89PNG"
    rep = json.loads(report.read_text())
    assert rep["mode"] == "sitl" and rep["duration_s"] >= FLOWN_S - 1
    assert "checkpoint" not in rep and not rep["interrupted"]  # the run's end replaced what it wrote flying
    assert rep["disengage"] == {"1": "ok", "2": "ok", "3": "ok"}  # all back in LOITER, ACKed
    assert rep["missed_ticks"] < 0.01 * FLOWN_S / 0.05
    (layer,) = rep["balanced_layers"]
    assert all(abs(g - 120.0) < 5.0 for g in layer["gaps_deg"]), layer
    sim = simulate(load_mission(mission)).report
    for a, b in zip(sorted(layer["gaps_deg"]), sorted(sim["balanced_layers"][0]["gaps_deg"])):
        assert abs(a - b) < 3.0  # the same formation as offline
    assert max(e["max"] for e in rep["range_error_m"].values()) < 6.0
    assert "formation reached" in p.stdout


def views_of(stderr: str, vid: int) -> set[str]:
    """The modes the live-view table showed for one vehicle."""
    modes = set()
    for line in stderr.splitlines():
        parts = line.split()
        if len(parts) > 2 and parts[0] == str(vid) and parts[1].isupper():
            modes.add(parts[1])
    return modes


def test_a_paced_lockstep_flight_is_the_same_flight_no_faster_than_asked(tmp_path):
    """--lockstep --speedup K: at most K simulated seconds a wall second, and the same report as
    unpaced (the pace only delays when each step is asked). 40 s at 2x: 20 s of wall at the least,
    where unpaced this flight took 3 s, and 6 with the suite running beside it (the walls are printed
    when it fails). The paced one sleeps most of its 20 s: the suite's other workers have the CPU."""
    from test_golden import golden   # scripts/golden_reports.py, loaded once (as its own module)
    mission = cut_short(CYCLIC, tmp_path, 40)   # not yet engaged at 40 s (exit 5): the approach compared
    reports, walls, codes = {}, {}, {}
    for name, pace in (("unpaced", []), ("paced", ["--speedup", "2"])):
        reports[name] = tmp_path / f"{name}.json"
        t0 = time.monotonic()
        p = run(str(mission), "--sitl", "--lockstep", *pace, "--report", str(reports[name]), "--quiet")
        walls[name], codes[name] = time.monotonic() - t0, p.returncode
        assert reports[name].exists(), p.stderr
    assert walls["paced"] >= 40 / 2, walls
    assert codes["paced"] == codes["unpaced"]
    unpaced, paced = (golden.scrub(json.loads(reports[k].read_text())) for k in ("unpaced", "paced"))
    assert paced == unpaced


def test_sigterm_disengages_every_vehicle(tmp_path):
    report = tmp_path / "r.json"
    proc = subprocess.Popen([sys.executable, "-m", "mavformation", "run", CYCLIC, "--sitl", "--speedup", "5",
                             "--report", str(report), "--json-lines"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    lines = []
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        lines.append(line)
        if "engaged: vehicle(s) [1, 2, 3] in GUIDED" in line:
            break
    time.sleep(3)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    views = [json.loads(line) for line in out.splitlines()]  # the live view: one JSON object a line
    assert any(v.get("vehicles") and {r["mode"] for r in v["vehicles"]} == {"GUIDED"} for v in views)
    assert all({"id", "range_error_m", "bank_cmd_deg", "age_s"} <= set(r) for v in views for r in v.get("vehicles", []))
    rep = json.loads(report.read_text())
    assert rep["interrupted"] and rep["disengage"] == {"1": "ok", "2": "ok", "3": "ok"}
    assert "disengaged to LOITER" in err


def test_a_lost_vehicle_is_left_out_and_the_rest_re_form(tmp_path):
    """Vehicle 4's radio goes silent at 80 s and comes back at 140 s: the other three fly on
    and close up to 120 deg gaps; 4 is not taken back but handed to LOITER at the end."""
    report = tmp_path / "r.json"
    # the mission says vehicle 4 may be lost: the verdict is then judged on the other three
    mission = tmp_path / "cyclic-four.yaml"
    mission.write_text(Path(CYCLIC_FOUR).read_text().replace("  engage_within_m: 10\n",
                                                             "  engage_within_m: 10\n  may_lose: [4]\n"))
    p = run(str(mission), "--sitl", "--lockstep", "--link-loss", "4@80-140", "--report", str(report),
            "--json-lines")
    assert p.returncode == 0, p.stderr
    rep = json.loads(report.read_text())
    assert rep["formation_reached"] is True
    assert 80.0 < rep["lost"]["4"] < 95.0, rep["lost"]  # 3 s of vehicle time without a position or heartbeat
    # silent for 3 s: whichever the controller counts first, the heartbeat's or the position's
    assert re.search(r"WARNING vehicle 4: (nothing heard for 3 s|no position believed for 3\.0 s)", p.stderr), p.stderr
    assert "vehicle 4: heard again in GUIDED" in p.stderr
    (layer,) = rep["balanced_layers"]
    assert sorted(layer["members"]) == [1, 2, 3]
    assert all(abs(g - 120.0) < 8.0 for g in layer["gaps_deg"]), layer  # three left: 360/3
    assert all(4 not in (l["from"], l["to"]) for l in rep["links"])
    assert rep["range_error_m"]["4"] == {"max": None, "mean": None}
    assert max(rep["range_error_m"][v]["max"] for v in "123") < 6.0
    assert rep["disengage"] == {"1": "ok", "2": "ok", "3": "ok", "4": "ok"}  # back, still GUIDED: to LOITER
    views = [json.loads(line) for line in p.stdout.splitlines()[:-1]]
    lost_rows = [r for v in views for r in v.get("vehicles", []) if r["mode"].startswith("LOST")]
    assert lost_rows and all(r["id"] == 4 and r["bank_cmd_deg"] is None for r in lost_rows)
    assert json.loads(p.stdout.splitlines()[-1])["lost"] == rep["lost"]


def test_losing_every_vehicle_aborts_and_keeps_the_report(tmp_path):
    report = tmp_path / "r.json"
    p = run(CYCLIC, "--sitl", "--lockstep", *(f"--link-loss={v}@40" for v in (1, 2, 3)),
            "--report", str(report), "--quiet", timeout=120)
    assert p.returncode == 6, p.stderr   # aborted, and no vehicle confirmed in a safe mode: 6 wins
    assert "error: run aborted: vehicle(s) [1, 2, 3]: all lost" in p.stderr
    rep = json.loads(report.read_text())  # what was flown up to the loss is not thrown away
    assert rep["aborted"].startswith("vehicle(s) [1, 2, 3]: all lost") and 40.0 < rep["duration_s"] < 60.0
    # lost: 3 s without a position; the airspeed (6 Hz) may have been heard a tick later than the
    # last position (4 Hz), and then the hand-back is tried and goes unanswered: either way no
    # vehicle is confirmed in a safe mode, which is what exit 6 says
    assert set(rep["disengage"]) == {"1", "2", "3"}
    assert set(rep["disengage"].values()) <= {"lost, not heard", "no answer"}, rep["disengage"]


def test_preflight_fails_cleanly_without_a_target(tmp_path):
    from mavformation.runtime.sitl import start_shim
    shim = start_shim(CYCLIC)
    try:
        p = run(CYCLIC, "--connect", *(f"{k}={v}" for k, v in shim.vehicles.items()),
                "--target", "udpout:127.0.0.1:9", "--preflight-timeout", "3", timeout=60)
    finally:
        shim.stop()
    assert p.returncode == 3 and "error: preflight: target sysid 200: no GLOBAL_POSITION_INT within 3 s" in p.stderr
    assert "engaged" not in p.stderr  # nothing was commanded


def test_companion_mode_one_controller_per_vehicle(tmp_path):
    """Three processes, each flying one vehicle from its neighbours' telemetry, reach the
    same formation as the ground-station mode and as simulate."""
    from mavformation.runtime.sitl import start_shim
    # 150 s of the mission's 240 (engaged at about 28 s, settled by about 60 s; judged on the last
    # 40 s, as simulate of the same file is): three controllers are the suite's largest flight, and
    # the suite is bound by CPU
    mission = cut_short(CYCLIC, tmp_path, 150)
    # lock-step shared by the three (the world moves as far as all have asked): the same
    # flight on a quiet machine or a busy one
    shim = start_shim(str(mission), "--lockstep", "--lockstep-clients", "3")
    assert shim.lockstep is not None
    connect = [f"{k}={v}" for k, v in shim.vehicles.items()]
    step = f"{shim.lockstep[0]}:{shim.lockstep[1]}"
    procs = {}
    try:
        for vid in shim.vehicles:
            procs[vid] = subprocess.Popen(
                [sys.executable, "-m", "mavformation", "run", str(mission), "--companion", str(vid), "--lockstep", step,
                 "--connect", *connect, "--target", shim.target[1], "--report", str(tmp_path / f"r{vid}.json")],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        outs = {vid: p.communicate(timeout=240) for vid, p in procs.items()}
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
        shim.stop()
    sim = sorted(simulate(load_mission(mission)).report["balanced_layers"][0]["gaps_deg"])
    seen: list[list[float]] = []
    for vid, p in procs.items():
        assert p.returncode == 0, outs[vid][1]
        rep = json.loads((tmp_path / f"r{vid}.json").read_text())
        assert rep["mode"] == "companion" and rep["controls"] == [vid]
        assert rep["disengage"] == {str(vid): "ok"}
        gaps = sorted(rep["balanced_layers"][0]["gaps_deg"])
        seen.append(gaps)
        assert all(abs(g - 120) < 5 for g in gaps) and all(abs(a - b) < 3 for a, b in zip(gaps, sim)), gaps
        assert f"engaged: vehicle(s) [{vid}] in GUIDED" in outs[vid][1]
    # one world stepped by all three: each measured the same ring from the others' telemetry
    assert all(g == seen[0] for g in seen), seen
