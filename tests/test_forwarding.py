"""Another ground station on the same vehicles (issue 12): ``run --out``, with MAVProxy headless on
the output, and a vehicle a pilot takes from it.

The flight is real time (``--speedup 5``): MAVProxy keeps wall-clock timeouts, and a lock-step world
would stand still between the controller's ticks."""
from __future__ import annotations

import importlib.util
import json
import os
import socket
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from mission_files import MISSIONS, cut_short
from process_group import MAVPROXY_GRACE_S, stop_group
from shim_client import close_world, handle, open_world
from mavformation.mav.forward import Forwarder, Output, OutputError
from stream_lines import Lines

CYCLIC = str(MISSIONS / "fixed-wing" / "cyclic-three.yaml")
MANUAL, GUIDED = 0, 15   # ArduPlane's Mode::Number (mode.h)
HAVE_MAVPROXY = importlib.util.find_spec("MAVProxy") is not None


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def read_tlog(path) -> list:
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out = []
    while (msg := log.recv_match()) is not None:
        out.append(msg)
    return out


@pytest.mark.slow
def test_mavproxy_on_the_output_sees_every_vehicle_and_takes_vehicle_2(tmp_path):
    """MAVProxy listens (udpin) where the run's --out sends. It sees the three vehicles' heartbeats
    and positions; `vehicle 2` then `mode MANUAL` from it reaches vehicle 2 through the controller,
    which lets it go; 1 and 3 re-form 180 deg apart and are handed back."""
    if not HAVE_MAVPROXY:
        assert os.environ.get("CI") != "true", "CI must install MAVProxy"
        pytest.skip("MAVProxy is not installed (pip install --no-deps mavproxy)")
    port = free_udp_port()
    proxy = subprocess.Popen(
        [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}", "--state-basedir",
         str(tmp_path), "--logfile", str(tmp_path / "mavproxy.tlog"),
         "--cmd", "set flushlogs 1"],  # its log is read after the kill (process_group.MAVPROXY_GRACE_S)
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
        env=dict(os.environ, MAVLINK20="1"), start_new_session=True)
    report, tlog = tmp_path / "r.json", tmp_path / "run.tlog"
    # cut to 150 s: 2 is taken at about 28 s, and 1 and 3 were 180 deg apart again by 80 s (gap
    # error 2.0 deg over the last 40 s of a 120 s flight, 2026-12-22); the rest is room for a slow machine
    mission = cut_short(CYCLIC, tmp_path, 150)
    run = subprocess.Popen(
        [sys.executable, "-m", "mavformation", "run", str(mission), "--sitl", "--speedup", "5",
         "--out", f"udpout:127.0.0.1:{port}", "--report", str(report), "--tlog", str(tlog), "--json-lines"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    seen, said = Lines(proxy.stdout, "MAVProxy"), Lines(run.stderr, "the run")
    try:
        for vid in (1, 2, 3):
            seen.wait_for(f"Detected vehicle {vid}:1", 60)
        said.wait_for("formation engaged at", 120)
        proxy.stdin.write("vehicle 2\n")
        proxy.stdin.flush()
        seen.wait_for("Set vehicle 2", 10)
        proxy.stdin.write("mode MANUAL\n")
        proxy.stdin.flush()
        warning = said.wait_for("vehicle 2: left GUIDED for MANUAL at", 30)
        code = run.wait(180)
    finally:
        if run.poll() is None:
            run.terminate()
            try:
                run.wait(10)
            except subprocess.TimeoutExpired:
                run.kill()
        stop_group(proxy, MAVPROXY_GRACE_S)  # MAVProxy and the processes it forked
    assert warning.endswith("(another ground station or its failsafe): no longer commanded; "
                            "the formation re-forms without it")
    rep = json.loads(report.read_text())
    assert code == rep["exit_code"] == 5, "\n".join(said.lines[-30:])   # flown to the end, 2 lost: not reached
    assert rep["verdict_problems"] == ["vehicle(s) 2 lost during the run (formation.may_lose does not name "
                                       "them; 2 taken by a pilot or its failsafe)"]
    assert rep["taken"]["2"]["mode"] == "MANUAL" and rep["lost"] == {"2": rep["taken"]["2"]["at_s"]}
    assert rep["disengage"] == {"1": "ok", "2": "taken, left in MANUAL", "3": "ok"}
    (layer,) = rep["balanced_layers"]
    assert sorted(layer["members"]) == [1, 3] and all(abs(g - 180.0) < 8.0 for g in layer["gaps_deg"]), layer
    (counts,) = rep["forwarding"].values()
    assert counts["bytes_down"] > 100_000 and counts["bytes_up"] > 0 and counts["dropped_up"] == 0
    assert counts["held_up"] > 0           # MAVProxy's stream-rate requests, kept from the flown vehicles

    # what MAVProxy received: every vehicle's heartbeats and positions, and vehicle 2 in MANUAL
    got = read_tlog(tmp_path / "mavproxy.tlog")
    for vid in (1, 2, 3):
        assert sum(m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == vid for m in got) > 100
        assert sum(m.get_type() == "HEARTBEAT" and m.get_srcSystem() == vid for m in got) > 20
    beats_2 = [m.custom_mode for m in got if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 2]
    assert GUIDED in beats_2 and beats_2[-1] == MANUAL

    # what the run's own .tlog holds: MAVProxy's command to 2 (sent on as it came, not ours), and the
    # shim's vehicle 2 in MANUAL to the end; no setpoint to 2 after it left GUIDED
    log = read_tlog(tlog)
    modes = [m for m in log if m.get_type() in ("COMMAND_LONG", "SET_MODE") and m.target_system == 2
             and m.get_srcComponent() != 190 and (getattr(m, "command", mav.MAV_CMD_DO_SET_MODE)
                                                  == mav.MAV_CMD_DO_SET_MODE)]
    assert modes, "MAVProxy's mode change is not in the run's log"
    last_beat = [m for m in log if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 2][-1]
    assert last_beat.custom_mode == MANUAL
    first_manual = next(k for k, m in enumerate(log) if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 2
                        and m.custom_mode == MANUAL)
    late = [m for m in log[first_manual + 50:] if m.get_type() == "SET_ATTITUDE_TARGET" and m.target_system == 2]
    assert late == []


def _packed_by(sysid: int, msg):
    """``msg`` as it arrives from another ground station: packed with its own source ids."""
    parser = mav.MAVLink(None)
    (back,) = parser.parse_buffer(msg.pack(mav.MAVLink(None, srcSystem=sysid, srcComponent=190)))
    return back


def test_the_shim_takes_a_mode_change_from_any_ground_station():
    """As ArduPlane does (GCS_MAVLINK::accept_packet() accepts every sysid unless SYSID_ENFORCE is
    set, default 0): DO_SET_MODE from sysid 77 and SET_MODE from sysid 3 both change the mode, the
    ACK goes to the one who asked, and the new mode's heartbeat is due at once."""
    world = open_world(CYCLIC)
    try:
        plane = world.planes[1]
        replies = handle(world, 1, _packed_by(77, mav.MAVLink_command_long_message(
            plane.sysid, 1, mav.MAV_CMD_DO_SET_MODE, 0, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED, 0, 0, 0, 0, 0)))
        (ack,) = [r for r in replies if not isinstance(r, int) and r.get_type() == "COMMAND_ACK"]
        assert (ack.result, ack.target_system, ack.target_component) == (mav.MAV_RESULT_ACCEPTED, 77, 190)
        assert plane.mode == GUIDED and plane.heartbeat_now
        plane.heartbeat_now = False
        assert handle(world, 1, _packed_by(3, mav.MAVLink_set_mode_message(
            plane.sysid, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MANUAL))) == []   # SET_MODE has no ACK
        assert plane.mode == MANUAL and plane.heartbeat_now
    finally:
        close_world(world)


def test_a_flooding_ground_station_is_capped_and_counted():
    """5000 heartbeats as fast as a socket sends them, on a udpin output: at most a second's budget is
    forwarded a second, what the kernel held beyond it is dropped unread and counted; a frame to a
    system on no link is counted too."""
    sent: list[tuple[int, str]] = []
    fwd = Forwarder([f"udpin:127.0.0.1:{free_udp_port()}"], lambda frame, target, kind: sent.append((target, kind))
                    or target != 99, lambda sysid: False)
    out = fwd.outputs[0]
    address = out.peers[next(iter(out.peers))].sock.getsockname()
    fwd.start()
    try:
        gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        enc = mav.MAVLink(None, srcSystem=250, srcComponent=190)
        gcs.sendto(enc.command_long_encode(99, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 0, 0, 0, 0, 0, 0).pack(enc), address)
        t0 = time.monotonic()
        for _ in range(5000):
            gcs.sendto(enc.heartbeat_encode(6, 8, 0, 0, 0).pack(enc), address)
        time.sleep(max(0.0, 1.5 - (time.monotonic() - t0)))   # into the second window, not past it
        assert out.counts.frames_up <= 2 * 200, vars(out.counts)   # at most two windows' budgets
        assert out.counts.dropped_up > 0, vars(out.counts)
        assert out.counts.unaddressed_up == 1 and sent[0] == (99, "COMMAND_LONG")
        # what the vehicles send goes back to the address that spoke last
        gcs.settimeout(2)
        fwd.relay(b"\xfd\x09frame")
        assert gcs.recvfrom(100)[0] == b"\xfd\x09frame"
    finally:
        fwd.close()


def test_held_stream_requests_and_tcp_outputs():
    """tcpin: a client gets what is relayed; REQUEST_DATA_STREAM to a flown vehicle is held, to one
    no longer flown it passes; a bad --out names itself."""
    with pytest.raises(OutputError, match="--out serial:x: expected"):
        Output("serial:x")
    sent: list[int] = []
    port = free_udp_port()
    fwd = Forwarder([f"tcpin:127.0.0.1:{port}"], lambda frame, target, kind: sent.append(target) or True,
                    lambda sysid: sysid == 1)
    fwd.start()
    try:
        client = socket.create_connection(("127.0.0.1", port), timeout=2)
        enc = mav.MAVLink(None, srcSystem=255, srcComponent=230)
        client.sendall(enc.request_data_stream_encode(1, 1, 0, 4, 1).pack(enc)
                       + enc.request_data_stream_encode(2, 1, 0, 4, 1).pack(enc))
        deadline = time.monotonic() + 5
        out = fwd.outputs[0]
        while out.counts.held_up + out.counts.frames_up < 2:
            assert time.monotonic() < deadline, vars(out.counts)
            time.sleep(0.05)
        assert out.counts.held_up == 1 and sent == [2]
        fwd.relay(b"\xfd\x09frame")
        assert client.recv(100) == b"\xfd\x09frame"
        client.close()
    finally:
        fwd.close()
