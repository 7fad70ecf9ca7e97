"""MAVSDK (the client library most new ground-station code is written on) on ``run --out``: a
MAVSDK-Python client, listening where the run sends, sees every vehicle and the target while a
lock-step formation flies, their positions and flight modes, as it would see real autopilots.

Real parts: the run, the shim, UDP, and MAVSDK's own C++ core (the ``mavsdk`` wheel). The
formation is judged from what MAVSDK heard alone, against the mission's numbers."""
from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import threading
import time
from collections import defaultdict

import pytest

from mission_files import MISSIONS

pytestmark = pytest.mark.slow
mavsdk = pytest.importorskip("mavsdk", reason="mavsdk not installed (pip install -e '.[test]')")

MISSION = str(MISSIONS / "fixed-wing" / "cyclic-three-px4.yaml")  # 1, 2 ArduPlane; 3 PX4; target 200
ORBIT_M = 100.0
TARGET_COURSE_DEG = 60.0
ARDUPLANE_GUIDED, ARDUPLANE_LOITER = 15, 12  # ArduPlane's custom modes (its Mode::Number)
EARTH_R_M = 6_371_000.0


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def local_m(lat0: float, lon0: float, lat: float, lon: float) -> tuple[float, float]:
    """East, north of (lat0, lon0): flat earth, enough over a kilometre (the test's own, not ours)."""
    return (math.radians(lon - lon0) * EARTH_R_M * math.cos(math.radians(lat0)),
            math.radians(lat - lat0) * EARTH_R_M)


class Heard:
    """What the MAVSDK client heard, by system id, as it arrived."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.positions: dict[int, list[tuple[float, float, float]]] = defaultdict(list)  # (t, lat, lon)
        self.modes: dict[int, list[str]] = defaultdict(list)  # MAVSDK's flight mode names
        self.custom: dict[int, list[int]] = defaultdict(list)  # HEARTBEAT.custom_mode
        self.plugins: dict[int, tuple] = {}

    def watch(self, system) -> None:
        from mavsdk.plugins.mavlink_direct import MavlinkDirect
        from mavsdk.plugins.telemetry import Telemetry
        sid = system.get_system_id()
        tel, direct = Telemetry(system), MavlinkDirect(system)

        def on_position(p, _ud) -> None:
            if math.isfinite(p.latitude_deg):
                with self.lock:
                    self.positions[sid].append((time.monotonic(), p.latitude_deg, p.longitude_deg))

        def on_mode(m, _ud) -> None:
            with self.lock:
                self.modes[sid].append(m.name)

        def on_heartbeat(msg, _ud) -> None:
            if msg.system_id == sid:
                with self.lock:
                    self.custom[sid].append(int(json.loads(msg.fields_json)["custom_mode"]))
        tel.subscribe_position(on_position)
        tel.subscribe_flight_mode(on_mode)
        direct.subscribe_message("HEARTBEAT", on_heartbeat)
        self.plugins[sid] = (system, tel, direct)  # kept alive: their callbacks live with them


def test_a_mavsdk_client_on_the_output_sees_every_vehicle_the_target_and_their_modes(tmp_path):
    port = free_udp_port()
    sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    assert sdk.add_any_connection(f"udpin://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
    heard = Heard()
    run = subprocess.Popen([sys.executable, "-m", "mavformation", "run", MISSION, "--sitl", "--lockstep", "--quiet",
                            "--out", f"udpout:127.0.0.1:{port}", "--report", str(tmp_path / "r.json")],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while len(heard.plugins) < 4 and time.monotonic() < deadline and run.poll() is None:
            for system in sdk.get_systems():
                if system.get_system_id() not in heard.plugins:
                    heard.watch(system)
            time.sleep(0.05)
        out, err = run.communicate(timeout=300)
        time.sleep(1.0)  # the hand-back's last heartbeats, relayed as they came
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 0, err[-2000:]
    assert sorted(heard.plugins) == [1, 2, 3, 200]
    with heard.lock:
        positions = {sid: list(p) for sid, p in heard.positions.items()}
        modes, custom = dict(heard.modes), dict(heard.custom)
    sdk.destroy()

    # every system's position, many times over
    assert all(len(positions[sid]) > 100 for sid in (1, 2, 3, 200)), {s: len(p) for s, p in positions.items()}
    # the target: along its course of 060 for hundreds of metres
    (_, lat0, lon0), (_, lat1, lon1) = positions[200][0], positions[200][-1]
    east, north = local_m(lat0, lon0, lat1, lon1)
    assert abs((math.degrees(math.atan2(east, north)) - TARGET_COURSE_DEG + 180) % 360 - 180) < 10
    assert math.hypot(east, north) > 200
    # the formation as MAVSDK saw it: in the last minute of what it heard before the hand-back,
    # every vehicle on its 100 m orbit about the target's own reports (nearest in arrival time)
    target = positions[200]
    t_target = [t for t, _, _ in target]
    for sid in (1, 2, 3):
        late = positions[sid][len(positions[sid]) * 3 // 4:]
        ranges = []
        for t, lat, lon in late:
            k = min(range(len(t_target)), key=lambda i: abs(t_target[i] - t))
            ranges.append(math.hypot(*local_m(target[k][1], target[k][2], lat, lon)))
        ranges.sort()
        median = ranges[len(ranges) // 2]
        assert abs(median - ORBIT_M) < 15, (sid, median)
    # modes: PX4's in MAVSDK's own names, OFFBOARD while flown, HOLD (AUTO.LOITER) when handed back
    assert "OFFBOARD" in modes[3] and modes[3][-1] == "HOLD", modes[3][-5:]
    # ArduPlane's: MAVSDK names none of GUIDED or LOITER, so its heartbeat's custom mode says them
    for sid in (1, 2):
        assert ARDUPLANE_GUIDED in custom[sid] and custom[sid][-1] == ARDUPLANE_LOITER, (sid, custom[sid][-5:])
