"""The shim's emulated radio (--impair LOSS,LATENCY), measured over real UDP.

The delay is in simulated time: a TIMESYNC answer from a shim at --speedup 5 with
500 ms each way comes back after 1.0 simulated s, 0.2 wall s; its tc1 (the plane's
clock when it answered) lies half a round trip after the request was sent.
"""
from __future__ import annotations

import time

import pytest

from mission_files import MISSIONS
from shim_client import Client, Shim

CYCLIC = str(MISSIONS / "fixed-wing" / "cyclic-three.yaml")
SPEEDUP = 5.0


def round_trips(client: Client, sysid: int, n: int, gap_s: float = 0.02) -> tuple[int, list[float]]:
    """Send ``n`` TIMESYNC requests (ts1: a counter); (answers, wall round trips)."""
    sent: dict[int, float] = {}
    trips = []
    for k in range(1, n + 1):
        sent[k] = time.monotonic()
        client.mav.timesync_send(0, k)
        time.sleep(gap_s)
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        msg = client.conn.recv_match(type="TIMESYNC", blocking=True, timeout=0.2)
        if msg is not None and msg.tc1 != 0 and msg.ts1 in sent and msg.get_srcSystem() == sysid:
            trips.append(time.monotonic() - sent.pop(msg.ts1))
    return len(trips), trips


def test_latency_is_simulated_time_both_ways():
    shim = Shim(CYCLIC, "--speedup", str(SPEEDUP), "--impair", "0,500")
    try:
        client = Client(shim.vehicles[1])
        client.wait("HEARTBEAT", 5)
        answered, trips = round_trips(client, 1, 20)
        assert answered == 20
        # 2 x 0.5 simulated s at 5x: 0.2 wall s, never sooner, and a physics step (20 ms) or so
        # later; 1 ms for the clocks' granularity (0.188 was seen when held from the last step).
        # The median under 0.39: the latency held twice (0.4, never sooner) still fails it, and a
        # machine loaded past its cores (median 0.3+, seen once beside the suite) does not
        assert 0.199 <= min(trips) and sorted(trips)[10] < 0.39, trips
    finally:
        shim.stop()


def test_a_message_is_held_from_when_it_was_read_not_from_the_last_step():
    """Read 15 ms of simulated time after the world's last step (between steps, or while a busy
    shim catches up), a message with 0.5 s of latency is due 0.5 s after it was read."""
    from sitl_shim.network import Endpoint, Impairment
    from mavformation.mav import mav

    ep = Endpoint(1, 1, 0)
    try:
        ep.impair = Impairment(loss=0.0, latency_s=0.5)
        msg = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
        ep.due(10.0)                       # the world's last step
        assert ep.admit([msg], now_s=10.015) == []
        assert ep.due(10.5) == []          # 0.5 s after the step: too soon
        assert ep.due(10.515) == [msg]
        ep.admit([msg])                    # no clock (lock-step): held from the step
        assert ep.due(11.015) == [msg]
    finally:
        ep.close()


def test_loss_drops_each_way_at_its_rate():
    shim = Shim(CYCLIC, "--speedup", str(SPEEDUP), "--impair", "50,0")
    try:
        client = Client(shim.vehicles[1])
        client.wait("HEARTBEAT", 5)
        answered, _ = round_trips(client, 1, 400, gap_s=0.005)
        # a request and its answer each survive with 0.5: 100 of 400 expected, sd 8.7
        assert 60 <= answered <= 140, answered
    finally:
        shim.stop()


def test_impair_is_refused_in_lockstep_and_without_the_shim(tmp_path):
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, "-m", "sitl_shim", CYCLIC, "--lockstep", "--impair", "10,200",
                           "--base-port", "0"], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2 and "--impair needs real time" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "sitl_shim", CYCLIC, "--impair", "x", "--base-port", "0"],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2 and "LOSS_PCT,LATENCY_MS" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "mavformation", "run", CYCLIC, "--connect", "1=udpout:127.0.0.1:9",
                           "--impair", "10,200"], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2 and "needs --sitl" in proc.stderr
