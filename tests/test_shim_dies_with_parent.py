"""A run killed by SIGKILL (which no handler of the run's can see) takes its shim with it, by
the kernel's parent-death signal on Linux and by the shim's own watch for its parent
(sitl_shim/parent.py) wherever it runs, and leaves the report and history it wrote while flying.
Real processes, real signals."""
from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from typing import Iterator

import pytest

from mission_files import MISSIONS

CYCLIC = str(MISSIONS / "fixed-wing" / "cyclic-three.yaml")
pytestmark = pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads children from /proc")


def children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def wait_for(what, timeout_s: float) -> object:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = what()
        if got:
            return got
        time.sleep(0.1)
    return what()


def shim_child(pid: int) -> int | None:
    for c in children(pid):
        try:
            if b"sitl_shim" in Path(f"/proc/{c}/cmdline").read_bytes():
                return c
        except OSError:
            pass
    return None


@contextlib.contextmanager
def reaped(proc: subprocess.Popen) -> Iterator[subprocess.Popen]:
    """The process, killed at the end of the block if it still runs (a failed assertion included)."""
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()


def assert_shim_dies_with(launcher: subprocess.Popen, shim: int, what: str) -> None:
    """SIGKILL the launcher (no handler of its own sees it); its shim must be gone within 5 s."""
    assert alive(shim)
    launcher.send_signal(signal.SIGKILL)
    launcher.wait(10)
    assert wait_for(lambda: not alive(shim), 5.0), f"the shim outlived its {what}"


def test_a_run_killed_by_sigkill_takes_its_shim_with_it(tmp_path):
    run = subprocess.Popen([sys.executable, "-m", "mavformation", "run", CYCLIC, "--sitl", "--speedup", "1",
                            "--quiet", "--report", str(tmp_path / "r.json")],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    with reaped(run):
        shim = wait_for(lambda: shim_child(run.pid), 30.0)
        assert shim, "the run started no shim"
        time.sleep(3.0)  # preflight under way: the shim is serving links
        assert_shim_dies_with(run, shim, "run")


def test_the_shims_own_watch_stops_it_where_the_kernel_is_not_asked(tmp_path):
    # a launcher that names itself but sets no parent-death signal: the shim's watch alone
    launcher = (
        "import os, subprocess, sys, time\n"
        "env = {**os.environ, 'MAVFORMATION_SHIM_PARENT': str(os.getpid())}\n"
        f"p = subprocess.Popen([sys.executable, '-m', 'sitl_shim', {CYCLIC!r}, '--base-port', '0'], env=env,\n"
        "                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)\n"
        "print(p.pid, flush=True)\n"
        "time.sleep(600)\n")
    parent = subprocess.Popen([sys.executable, "-c", launcher], stdout=subprocess.PIPE, text=True)
    with reaped(parent):
        assert parent.stdout is not None
        shim = int(parent.stdout.readline())
        time.sleep(2.0)
        assert_shim_dies_with(parent, shim, "launcher")


def test_a_run_killed_by_sigkill_leaves_its_report_so_far_and_plot_and_view_read_it(tmp_path):
    report = tmp_path / "r.json"
    run = subprocess.Popen([sys.executable, "-m", "mavformation", "run", CYCLIC, "--sitl", "--lockstep",
                            "--quiet", "--report", str(report)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    with reaped(run):
        assert wait_for(report.exists, 90.0), "no report written while flying"
        first = json.loads(report.read_text())["duration_s"]
        # a later one: the report follows the flight, not only its first seconds
        assert wait_for(lambda: json.loads(report.read_text())["duration_s"] > first + 5.0, 30.0)
        run.send_signal(signal.SIGKILL)
        run.wait(10)
    rep = json.loads(report.read_text())
    assert rep["interrupted"] and not rep["formation_reached"]
    assert "interrupted before the mission's end" in rep["verdict_problems"]
    assert set(rep["disengage"].values()) == {"unknown: written while flying"}
    assert first + 5.0 < rep["duration_s"] < 240.0
    from mavformation.plot import history_path, load_history
    arrays, _ = load_history(history_path(report))
    # the history reaches the report's own end (one recorded sample a tick or a few)
    assert rep["duration_s"] - 2.0 <= arrays["t_s"][-1] <= rep["duration_s"]
    png = tmp_path / "r.png"
    p = subprocess.run([sys.executable, "-m", "mavformation", "plot", str(report), "-o", str(png)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert png.read_bytes()[:4] == b"\x89PNG"
    # and view serves it: the last frame at the report's own end
    view = subprocess.Popen([sys.executable, "-m", "mavformation", "view", str(report), "--port", "0"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    with reaped(view):
        assert view.stderr is not None
        url = next(line.split()[1] for line in view.stderr if line.startswith("map: http://127.0.0.1:"))
        last = json.loads(urllib.request.urlopen(url + "state.json", timeout=10).read())
        assert [v["id"] for v in last["vehicles"]] == [1, 2, 3]
        assert rep["duration_s"] - 2.0 <= last["t_s"] <= rep["duration_s"]
        view.send_signal(signal.SIGTERM)
        assert view.wait(15) == 0
