"""sitl_shim --processes N: one shim over several processes (sitl_shim/split.py), real processes
and real UDP. A split world must fly exactly as the whole one, and never outlive its parts."""
import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mission_files import MISSIONS
from shim_client import Client, Shim
from sitl_shim.split import auto_parts

pytestmark = pytest.mark.slow

FOUR = MISSIONS / "fixed-wing" / "cyclic-four.yaml"


def children(pid, expected):
    """The shim's part processes (forked just after it printed its connections)."""
    path = Path(f"/proc/{pid}/task/{pid}/children")
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        found = [int(c) for c in path.read_text().split()] if path.exists() else []
        if len(found) >= expected:
            return found
        time.sleep(0.05)
    return found


def alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat").read_text()
    return stat.rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has exited


def gone_within(pids, seconds):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if not any(alive(p) for p in pids):
            return True
        time.sleep(0.05)
    return False


@contextlib.contextmanager
def split_shim(*args, mission=FOUR, parts=2):
    """A shim of ``mission`` started with ARGS, and its part processes; whatever the test found,
    neither the shim nor a part outlives it."""
    shim = Shim(str(mission), *args)
    found = children(shim.proc.pid, parts) if parts > 1 else []
    try:
        yield shim, found
    finally:
        if shim.proc.poll() is None:
            shim.stop()
        for pid in found:
            if alive(pid):
                os.kill(pid, signal.SIGKILL)


def fly(mission, parts, report):
    with split_shim("--lockstep", "--processes", str(parts), mission=mission, parts=parts) as (shim, found):
        assert len(found) == (parts if parts > 1 else 0)
        step = f"{shim._shim.lockstep[0]}:{shim._shim.lockstep[1]}"
        p = subprocess.run([sys.executable, "-m", "mavformation", "run", str(mission), "--lockstep", step, "--connect",
                            *(f"{k}={v}" for k, v in shim.vehicles.items()), "--target", shim.target[1],
                            "--report", str(report), "--quiet"], capture_output=True, text=True, timeout=180)
        assert shim.stop() == 0
    assert p.returncode in (0, 5), p.stderr   # 5: 40 s is too short to settle; the flight is what counts
    rep = json.loads(report.read_text())
    # what is paced by the wall clock, not the flight: ports and the frozen world's repeated
    # greetings, the controller's tick time, its 1 Hz GCS heartbeat (a lock-step flight of a few
    # wall seconds may send none on a link after the flight began: the CI of 2026-12-24 saw one)
    del rep["refused"], rep["tick_latency_ms"]
    for link in rep["link_bytes_per_s"].values():
        del link["up"]
        link["up_by_message"].pop("HEARTBEAT", None)
    return rep


def test_a_split_lockstep_world_flies_exactly_as_the_whole(tmp_path):
    """4 vehicles over 3 processes (the first with the target) against one process: the same
    flight to the last digit of the report, for the parts step exactly as the whole world."""
    mission = tmp_path / "four.yaml"
    mission.write_text(FOUR.read_text().replace("duration_s: 300\n", "duration_s: 40\n", 1))
    whole = fly(mission, 1, tmp_path / "whole.json")
    split = fly(mission, 3, tmp_path / "split.json")
    assert whole["duration_s"] >= 39 and whole["engaged_at_s"] is not None  # it flew, engaged
    assert split == whole


def test_real_time_parts_answer_and_stop_together():
    with split_shim("--speedup", "4", "--processes", "2") as (shim, parts):
        assert len(parts) == 2
        for sysid in (1, 4):  # one in each part
            c = Client(shim.vehicles[sysid])
            assert c.wait("HEARTBEAT", condition=lambda m: m.get_srcSystem() == sysid).custom_mode == 12
            assert c.command(sysid, 176, 1, 15) == 0   # DO_SET_MODE GUIDED: the part's autopilot answers
            c.close()
        c = Client(shim.target[1])
        assert c.wait("GLOBAL_POSITION_INT", condition=lambda m: m.get_srcSystem() == 200)  # the first part's
        c.close()
        assert shim.stop() == 0 and gone_within(parts, 5)


def test_a_failed_part_stops_the_shim_and_the_other_parts():
    with split_shim("--speedup", "4", "--processes", "2") as (shim, (first, second)):
        os.kill(second, signal.SIGKILL)
        assert shim.proc.wait(15) == 1
        assert "part 1 exited with -9; every part stopped" in shim.proc.stderr.read()
        assert gone_within([first], 5)


@pytest.mark.parametrize("lockstep", [False, True], ids=["real-time", "lockstep"])
def test_parts_do_not_outlive_a_killed_shim(lockstep):
    with split_shim(*(["--lockstep"] if lockstep else ["--speedup", "4"]), "--processes", "2") as (shim, parts):
        assert len(parts) == 2
        shim.proc.kill()   # no chance to stop them: they notice on their own
        shim.proc.wait(5)
        assert gone_within(parts, 5)


def test_auto_parts_follow_the_load_one_part_a_core_at_most():
    assert auto_parts(250, 1.0, cores=2) == 1           # 1x: one process keeps up, the controller gets a core
    assert auto_parts(250, 4.0, cores=2) == 2 and auto_parts(250, 4.0, cores=8) == 2
    assert auto_parts(250, 10.0, cores=8) == 5 and auto_parts(250, 100.0, cores=8) == 8
    assert auto_parts(3, 1000.0, cores=8) == 3          # never more parts than vehicles
    assert auto_parts(250, None, cores=8) == 1          # lock-step: the controller is the slower side
    assert auto_parts(250, 10.0, cores=1) == 1
