"""The shim process itself: signing, speedup, target-only, wind, orbits, clean exit."""
import math
import subprocess
import sys
import time

import pytest

from shim_client import Client, Shim, Stepper, following, mavutil

mav = mavutil.mavlink
MISSION = "missions/fixed-wing/shim-test.yaml"
KEY = bytes(range(32))


def from_sys(sysid):
    return lambda m: m.get_srcSystem() == sysid


@pytest.fixture
def key_file(tmp_path):
    p = tmp_path / "key"
    p.write_text(KEY.hex())
    return str(p)


def test_signing_refuses_unsigned_and_wrong_commands_and_signs_telemetry(key_file):
    shim = Shim(MISSION, "--key", key_file, "--speedup", "4")
    try:
        good = Client(shim.vehicles[1], key=KEY)
        hb = good.wait("HEARTBEAT", condition=from_sys(1))
        assert hb._signed  # telemetry is signed
        # the shim's counters, asked for (they are off by default)
        assert good.command(1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_NAMED_VALUE_INT, 500_000) == 0
        plain = Client(shim.vehicles[1])
        plain.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 11, 0, 0, 0, 0, 0)
        wrong = Client(shim.vehicles[1], key=bytes(32))
        wrong.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 11, 0, 0, 0, 0, 0)
        counters = {}
        deadline = time.monotonic() + 10
        while (counters.get("rx_unsign", 0) < 1 or counters.get("rx_badsig", 0) < 1) and time.monotonic() < deadline:
            m = good.wait("NAMED_VALUE_INT", condition=from_sys(1))
            counters[m.name] = m.value
        assert counters["rx_unsign"] >= 1 and counters["rx_badsig"] >= 1
        assert good.latest("HEARTBEAT", 1).custom_mode == 12  # neither got through: still LOITER
        assert good.command(1, mav.MAV_CMD_DO_SET_MODE, 1, 11) == mav.MAV_RESULT_ACCEPTED
        for c in (good, plain, wrong):
            c.close()
    finally:
        assert shim.stop() == 0


def test_speedup_runs_simulated_time_faster():
    shim = Shim(MISSION, "--speedup", "10")
    try:
        c = Client(shim.vehicles[2])
        first = c.latest("GLOBAL_POSITION_INT", 2)
        t0 = time.monotonic()
        time.sleep(1.5)
        last = c.latest("GLOBAL_POSITION_INT", 2)
        rate = (last.time_boot_ms - first.time_boot_ms) / 1000 / (time.monotonic() - t0)
        assert rate == pytest.approx(10, rel=0.2)
        c.close()
    finally:
        assert shim.stop() == 0


def test_target_only_and_vehicles_without_a_mission():
    p = subprocess.run([sys.executable, "-m", "sitl_shim", MISSION, "--target-only", "--base-port", "0",
                        "--duration", "1", "--speedup", "5"], capture_output=True, text=True, timeout=30)
    assert p.returncode == 0
    lines = p.stdout.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("target sysid 200: udpout:127.0.0.1:")
    p = subprocess.run([sys.executable, "-m", "sitl_shim", "--vehicles", "4", "--home", "47.4,8.5",
                        "--base-port", "0", "--duration", "1", "--speedup", "5"], capture_output=True, text=True, timeout=30)
    assert p.returncode == 0 and p.stdout.count("vehicle sysid") == 4
    p = subprocess.run([sys.executable, "-m", "sitl_shim", "nope.yaml"], capture_output=True, text=True, timeout=30)
    assert p.returncode == 2 and "nope.yaml: cannot read the file" in p.stderr and "Traceback" not in p.stderr


def test_loiter_orbit_radius_and_wind():
    """Lock-step (the test steps the world): a minute to settle and a whole orbit cost no wall time."""
    shim = Shim(MISSION, "--lockstep", "--wind", "5,0")
    step = Stepper(shim._shim.lockstep)
    try:
        c = Client(shim.vehicles[1])
        following(c, step, "HEARTBEAT", 1, dt_s=0.1)
        assert c.command(1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_VFR_HUD, 100_000) == 0
        assert c.command(1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 500_000) == 0
        c.mav.param_request_read_send(1, 1, b"WP_LOITER_RAD", -1)
        radius = c.wait("PARAM_VALUE", condition=lambda m: m.param_id == "WP_LOITER_RAD").param_value
        step.by(60.0)  # settled on the loiter
        centre_lat, centre_lon = -35.363262 + 400 / 111_132.9, 149.165237  # start point: 400 m north of home
        dists, ground, air = [], [], []
        for _ in range(135):  # 2 Hz for 67 s of simulated time: one whole orbit
            p = following(c, step, "GLOBAL_POSITION_INT", 1)
            north = (p.lat / 1e7 - centre_lat) * 111_132.9
            east = (p.lon / 1e7 - centre_lon) * 111_132.9 * math.cos(math.radians(-35.36))
            dists.append(math.hypot(north, east))
            h = following(c, step, "VFR_HUD", 1)
            ground.append(h.groundspeed)
            air.append(h.airspeed)
        assert sum(dists) / len(dists) == pytest.approx(radius, rel=0.02)  # wind-aware loiter
        assert max(air) - min(air) < 0.5 and max(ground) - min(ground) > 9  # 5 m/s wind: 15..25 m/s
        c.close()
    finally:
        step.close()
        assert shim.stop() == 0


def test_mavformation_sitl_runs_the_shim():
    p = subprocess.run([sys.executable, "-m", "mavformation", "sitl", MISSION, "--base-port", "0",
                        "--duration", "1", "--speedup", "5"], capture_output=True, text=True, timeout=30)
    assert p.returncode == 0, p.stderr
    assert p.stdout.count("vehicle sysid") == 3 and "target sysid 200" in p.stdout


def test_link_loss_silences_a_vehicle_both_ways_for_its_span():
    """The span is in seconds since the shim started; vehicle 2's own clock booted 100 s earlier."""
    shim = Shim(MISSION, "--speedup", "5", "--link-loss", "2@4-8", "--boot-age", "2=100")
    c = Client(shim.vehicles[2])
    try:
        heard, acks, modes = [], [], []
        assert c.command(2, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100_000) == 0

        def read_until(done):
            end = time.monotonic() + 5
            while time.monotonic() < end:
                c.heartbeat()
                m = c.conn.recv_match(type=["GLOBAL_POSITION_INT", "COMMAND_ACK", "HEARTBEAT"],
                                      blocking=True, timeout=0.2)
                if m is None or m.get_srcSystem() != 2:
                    continue
                if m.get_type() == "COMMAND_ACK":
                    acks.append(m.command)
                elif m.get_type() == "HEARTBEAT":
                    modes.append((heard[-1] if heard else 0.0, m.custom_mode))
                else:
                    heard.append(m.time_boot_ms / 1000.0 - 100.0)  # shim time
                    if done(heard[-1]):
                        return
        read_until(lambda t: t >= 3.5)
        time.sleep(0.3)  # a simulated second into the silence: this command is never received
        c.mav.command_long_send(2, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 1, 0, 0, 0, 0, 0)  # CIRCLE
        read_until(lambda t: t >= 9.5)
        assert min(heard) < 4.0 and max(heard) >= 9.5
        assert not [t for t in heard if 4.0 <= t < 8.0]  # silent from 4 s to 8 s of shim time
        assert mav.MAV_CMD_DO_SET_MODE not in acks
        assert modes and all(mode != 1 for t, mode in modes if t >= 8.0)
    finally:
        c.close()
        shim.stop()


@pytest.mark.parametrize("spec,expected", [("9@10", "no system with sysid 9"), ("2@x", "expected SYSID@FROM"),
                                           ("2@10-5", "FROM must come before UNTIL")])
def test_link_loss_refuses_a_bad_span(spec, expected):
    p = subprocess.run([sys.executable, "-m", "sitl_shim", MISSION, "--base-port", "0", "--link-loss", spec],
                       capture_output=True, text=True, timeout=30)
    assert p.returncode == 2 and expected in p.stderr, p.stderr


def test_a_lockstep_world_moves_only_as_far_as_every_client_has_asked():
    """Two controllers step one world: the one ahead waits for the other; an ask already met is answered at once."""
    from sitl_shim.lockstep import StepBarrier, parse_step
    b = StepBarrier(2)
    a, c = ("127.0.0.1", 1), ("127.0.0.1", 2)
    b.ask(a, 0.10)
    assert b.step_to(0.0) is None                   # the other has not asked: the world waits
    b.ask(c, 0.05)
    assert b.step_to(0.0) == 0.05                    # as far as the slower one
    assert list(b.answered(0.05)) == [c] and b.step_to(0.05) is None
    b.ask(c, 0.10)
    assert b.step_to(0.05) == 0.10 and sorted(b.answered(0.10)) == [a, c]
    b.ask(a, 0.10)                                   # a repeated ask: the world is there already
    assert b.step_to(0.10) == 0.10 and list(b.answered(0.10)) == [a]
    assert parse_step(b"STEP 1.5") == 1.5 and parse_step(b"STEP x") is None and parse_step(b"GO 1") is None
