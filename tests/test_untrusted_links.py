"""Links that cannot be trusted: each row of the untrusted-links table, run again.

The shim is a real process on loopback; the controller is the real CLI. What a row
asserts is what the README's table says: no crash, nothing forged or replayed taken
as new, nothing sent where it was not asked to go, a verdict and exit code that
match what was flown, and every vehicle in a safe mode at the end.
"""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from shim_client import Shim
from conftest import MISSIONS

CYCLIC = str(MISSIONS / "fixed-wing" / "cyclic-three.yaml")
COMMANDS = {"COMMAND_LONG", "COMMAND_INT", "PARAM_REQUEST_READ", "PARAM_SET", "SET_MODE", "SET_ATTITUDE_TARGET"}


def run(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mavformation", "run", *args], capture_output=True, text=True,
                          timeout=timeout)


def sent_by_us(tlog) -> set[str]:
    """The message types the controller (sysid 255) sent, from its own .tlog."""
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    kinds = set()
    while (msg := log.recv_match()) is not None:
        if msg.get_srcSystem() == 255:
            kinds.add(msg.get_type())
    return kinds


@pytest.fixture
def shim():
    s = Shim(CYCLIC, "--speedup", "10")
    yield s
    s.stop()


def test_two_vehicles_given_one_port_fail_preflight_before_any_command(shim, tmp_path):
    tlog = tmp_path / "r.tlog"
    p = run(CYCLIC, "--connect", f"1={shim.vehicles[1]}", f"2={shim.vehicles[1]}", f"3={shim.vehicles[3]}",
            "--target", shim.target[1], "--preflight-timeout", "4", "--tlog", str(tlog), "--quiet", timeout=60)
    assert p.returncode == 3, p.stderr
    assert "vehicle 2" in p.stderr and "carries system(s) 1" in p.stderr and "nothing was commanded" in p.stderr
    assert not sent_by_us(tlog) & COMMANDS, sent_by_us(tlog)


def test_target_given_a_vehicle_port_fails_preflight_before_any_command(shim, tmp_path):
    tlog = tmp_path / "r.tlog"
    p = run(CYCLIC, "--connect", *(f"{v}={shim.vehicles[v]}" for v in (1, 2, 3)), "--target", shim.vehicles[3],
            "--preflight-timeout", "4", "--tlog", str(tlog), "--quiet", timeout=60)
    assert p.returncode == 3, p.stderr
    assert "target sysid 200" in p.stderr and "system(s) 3" in p.stderr
    assert not sent_by_us(tlog) & COMMANDS


def test_two_of_three_lost_is_no_success(tmp_path):
    report = tmp_path / "r.json"
    p = run(CYCLIC, "--sitl", "--speedup", "10", "--link-loss", "2@60", "--link-loss", "3@60",
            "--report", str(report), "--quiet")
    rep = json.loads(report.read_text())
    # not reached, and two vehicles whose mode at the end nobody could confirm: the safety code wins
    assert p.returncode == 6, (p.returncode, p.stderr)
    assert rep["formation_reached"] is False and rep["exit_code"] == 6
    assert rep["disengage"]["2"] == rep["disengage"]["3"] == "lost, not heard"
    assert set(rep["lost"]) == {"2", "3"}
    assert any("lost during the run" in problem for problem in rep["verdict_problems"])
    assert rep["disengage"]["1"] == "ok"               # the one still flown is handed back
