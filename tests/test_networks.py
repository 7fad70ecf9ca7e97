"""More vehicles than MAVLink's one-byte system ids: each link (a radio, a shim port) numbers
its own systems, and a vehicle's ``sysid`` says what it is called there."""
import json
import socket
import subprocess
import sys
import time

import pytest
import yaml

from mission_files import MISSIONS
from mavformation.mav import mav
from mavformation.mav.links import Router, Signing, open_link
from mavformation.mav.vehicle import Vehicle
from mavformation.mission import MissionError, load_mission, parse_mission
from mavformation.runtime.station import _check_system_ids
from mavformation.simulate import simulate

CYCLIC = MISSIONS / "fixed-wing" / "cyclic-three.yaml"


def renamed(tmp_path, ids, sysids, duration_s: float | None = None):
    """cyclic-three with its vehicles called ``ids``, each flying as ``sysids`` (None: its id);
    flown for ``duration_s`` if given."""
    doc = yaml.safe_load(CYCLIC.read_text())
    if duration_s is not None:
        doc["duration_s"] = duration_s
    for v, vid, sysid in zip(doc["vehicles"], ids, sysids):
        v["id"] = vid
        if sysid is not None:
            v["sysid"] = sysid
    doc["formation"]["layers"][0]["members"] = list(ids)
    path = tmp_path / "renamed.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_a_vehicles_system_id_is_its_id_unless_it_gives_one(tmp_path):
    m = load_mission(renamed(tmp_path, [1, 2, 301], [None, None, 1]))
    assert [v.system_id for v in m.vehicles] == [1, 2, 1]
    assert [v.sysid for v in m.vehicles] == [None, None, 1]


@pytest.mark.parametrize("sysid", [0, 255, 1.5, "one"])
def test_a_sysid_past_one_byte_is_refused_in_one_line(tmp_path, sysid):
    doc = yaml.safe_load(CYCLIC.read_text())
    doc["vehicles"][2]["sysid"] = sysid
    with pytest.raises(MissionError) as err:
        parse_mission(doc, "m.yaml")
    text = str(err.value)
    assert "\n" not in text and "vehicles[2].sysid" in text and "whole number" in text


def test_one_link_carries_one_system_of_an_id():
    _check_system_ids({1: "udpin:0.0.0.0:1", 301: "udpin:0.0.0.0:2"}, {1: 1, 301: 1})  # two links: fine
    with pytest.raises(ValueError, match=r"systems 1 and 301 both fly as system id 1 on udpin:0.0.0.0:1"):
        _check_system_ids({1: "udpin:0.0.0.0:1", 301: "udpin:0.0.0.0:1"}, {1: 1, 301: 1})
    with pytest.raises(ValueError, match=r"vehicle 300: system id 300 is past MAVLink's 1..254"):
        _check_system_ids({300: "udpin:0.0.0.0:1"}, {300: 300})


def _autopilot(sysid):
    """A socket that speaks as system ``sysid``, and its encoder."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(5.0)
    return sock, mav.MAVLink(None, srcSystem=sysid, srcComponent=1)


def test_two_vehicles_of_one_system_id_are_told_apart_by_their_links():
    """Vehicles 7 and 307 both speak as system 7, each on its own UDP socket: each message
    reaches the vehicle of its link, and what is sent to 307 leaves on 307's link, addressed
    to system 7."""
    (sock_a, enc_a), (sock_b, enc_b) = _autopilot(7), _autopilot(7)
    specs = {7: f"udpout:127.0.0.1:{sock_a.getsockname()[1]}", 307: f"udpout:127.0.0.1:{sock_b.getsockname()[1]}"}
    links = {spec: open_link(spec, Signing(), {7}) for spec in specs.values()}
    got = []
    router = Router(links, specs, lambda msg, wall, sysid: got.append((sysid, msg.get_type())), wire={7: 7, 307: 7})
    router.start()
    try:
        far = Vehicle(307, router)
        far.send_command_long(mav.MAV_CMD_DO_SET_MODE, 0, 1, 15)
        frame, addr = sock_b.recvfrom(4096)   # the router's heartbeat may come first: read on to the command
        while frame[7] != mav.MAVLINK_MSG_ID_COMMAND_LONG:
            frame, addr = sock_b.recvfrom(4096)
        cmd = mav.MAVLink(None).parse_char(frame)
        assert (cmd.target_system, cmd.command) == (7, mav.MAV_CMD_DO_SET_MODE)
        sock_a.setblocking(False)
        assert not any(f[7] == mav.MAVLINK_MSG_ID_COMMAND_LONG for f in _drain(sock_a))  # nothing for 7 on 7's link
        sock_b.sendto(enc_b.heartbeat_encode(1, 3, 0, 0, 4).pack(enc_b), addr)
        sock_a.sendto(enc_a.attitude_encode(1, 0, 0, 0, 0, 0, 0).pack(enc_a), links[specs[7]].sock.getsockname())
        deadline = time.monotonic() + 5
        while len(got) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert sorted(got) == [(7, "ATTITUDE"), (307, "HEARTBEAT")]
    finally:
        router.close()
        sock_a.close()
        sock_b.close()


def _drain(sock):
    out = []
    while True:
        try:
            out.append(sock.recv(4096))
        except BlockingIOError:
            return out


@pytest.mark.slow
def test_a_team_with_a_repeated_system_id_flies_against_the_shim(tmp_path):
    """Vehicles 1, 2 and 301, the last flying as system 1 on a shim port of its own: the run
    flies all three into the ring that simulate flies with the same mission, and hands each back.
    150 s of the mission's 240: engaged by about 30 s and settled by about 60 (the suite is bound by CPU)."""
    path = renamed(tmp_path, [1, 2, 301], [None, None, 1], duration_s=150.0)
    report = tmp_path / "r.json"
    p = subprocess.run([sys.executable, "-m", "mavformation", "run", str(path), "--sitl", "--lockstep",
                        "--report", str(report), "--quiet"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    rep = json.loads(report.read_text())
    assert rep["disengage"] == {"1": "ok", "2": "ok", "301": "ok"}
    assert rep["formation_reached"] and rep["duration_s"] == pytest.approx(150.0, abs=0.1)
    (layer,) = rep["balanced_layers"]
    sim = simulate(load_mission(path)).report
    for a, b in zip(sorted(layer["gaps_deg"]), sorted(sim["balanced_layers"][0]["gaps_deg"])):
        assert abs(a - b) < 3.0
    assert max(e["max"] for e in rep["range_error_m"].values()) < 8.0
    assert set(rep["range_error_m"]) == {"1", "2", "301"}


def test_two_vehicles_of_one_system_id_on_one_link_are_refused(tmp_path):
    path = renamed(tmp_path, [1, 2, 301], [None, None, 1])
    p = subprocess.run([sys.executable, "-m", "mavformation", "run", str(path),
                        "--connect", "1=udpin:127.0.0.1:0", "2=udpin:127.0.0.1:0", "301=udpin:127.0.0.1:0",
                        "--target", "udpin:127.0.0.1:0"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines() == [
        "error: systems 1 and 301 both fly as system id 1 on udpin:127.0.0.1:0; one link carries one system of an id"]


def test_check_warns_of_what_run_would_refuse(tmp_path):
    doc = yaml.safe_load(CYCLIC.read_text())
    doc["vehicles"][2]["id"] = 300
    doc["formation"]["layers"][0]["members"] = [1, 2, 300]
    doc["links"] = {1: "udpin:0.0.0.0:14550", 2: "udpin:0.0.0.0:14550"}
    doc["vehicles"][1]["sysid"] = 1
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(doc))
    p = subprocess.run([sys.executable, "-m", "mavformation", "check", str(path)], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0, p.stderr   # simulate flies it: warnings, not errors
    assert f"warning: {path}: vehicle(s) 300: system id past MAVLink's 1..254; `run` needs a sysid for each" in p.stderr
    assert (f"warning: {path}: vehicles 1 and 2 both fly as system id 1 on udpin:0.0.0.0:14550; "
            "`run` refuses two of one id on a link") in p.stderr
