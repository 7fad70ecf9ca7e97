"""Every system has its own boot clock; UTC is one for all (in-process, then over UDP).

ArduPilot stamps GLOBAL_POSITION_INT, ATTITUDE, NAMED_VALUE_INT and SYSTEM_TIME.time_boot_ms
with AP_HAL::millis(), answers TIMESYNC with micros64() * 1000 (GCS_Common.cpp,
handle_timesync()), and fills GPS_RAW_INT.time_usec with the last fix's time since boot
(AP_GPS::send_mavlink_gps_raw()); SYSTEM_TIME.time_unix_usec is UTC (send_system_time()).
PX4 sends GPS_RAW_INT.time_usec in UTC (streams/GPS_RAW_INT.hpp).
"""
import subprocess
import sys
import time

import pytest

from mavformation.mission import load_mission
from shim_client import Client, Shim, mavutil
from sitl_shim.world import build_world

mav = mavutil.mavlink
MISSION = "missions/fixed-wing/shim-test.yaml"        # vehicles 1, 2, 3 and target 200
PX4_MISSION = "missions/fixed-wing/cyclic-three-px4.yaml"  # vehicle 3 runs PX4
UTC0 = 1_800_000_000.0


def decode(world, ep, msg):
    return mavutil.mavlink.MAVLink(None).decode(bytearray(msg.pack(ep.link)))


@pytest.fixture
def world():
    w = build_world(load_mission(MISSION), base_port=0, utc_start_s=UTC0)
    yield w
    for ep in w.endpoints + [w.rover.ep]:
        ep.close()


def telemetry(world, k, msg_id):
    return decode(world, world.endpoints[k], world._telemetry(k, msg_id, world.endpoints[k].link))


def test_each_system_counts_from_its_own_boot(world):
    for _ in range(int(12.5 / world.dt_s)):
        world.step()
    t = world.t_s
    # vehicle k booted 30 + 7.3 k s before the shim started
    for k in range(3):
        boot_ms = int((t + 30 + 7.3 * k) * 1000)
        for msg_id in (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_SYSTEM_TIME):
            assert telemetry(world, k, msg_id).time_boot_ms == boot_ms
        gps = telemetry(world, k, mav.MAVLINK_MSG_ID_GPS_RAW_INT)
        assert gps.time_usec == boot_ms * 1000  # ArduPilot: time since boot, not UTC
        ep = world.endpoints[k]
        ts = decode(world, ep, world.planes[k].handle(ep.link.timesync_encode(0, 77), t, 0, 0, ep.link)[0])
        assert ts.ts1 == 77 and ts.tc1 == pytest.approx((t + 30 + 7.3 * k) * 1e9, abs=1e3)
        assert ts.tc1 % 1000 == 0  # microseconds, sent in nanoseconds
        home = decode(world, ep, world._home(world.planes[k], ep.link))
        assert home.time_usec == pytest.approx((t + 30 + 7.3 * k) * 1e6, abs=1)
    stamps = [telemetry(world, k, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT).time_boot_ms for k in range(3)]
    assert stamps[0] < stamps[1] < stamps[2]  # booted earlier, reads larger


def test_utc_is_one_for_every_system(world):
    for _ in range(int(3.0 / world.dt_s)):
        world.step()
    utc = [telemetry(world, k, mav.MAVLINK_MSG_ID_SYSTEM_TIME).time_unix_usec for k in range(3)]
    assert utc[0] == utc[1] == utc[2] == pytest.approx((UTC0 + world.t_s) * 1e6, abs=1)


def test_the_target_has_its_own_younger_clock(world):
    sent = []
    real_send = world.rover.ep.send
    world.rover.ep.send = lambda msg: sent.append(msg) or real_send(msg)
    while not any(m.get_type() == "GLOBAL_POSITION_INT" for m in sent) or world.t_s < 2.0:
        world.step()
        world.emit()
    last = [m for m in sent if m.get_type() == "GLOBAL_POSITION_INT"][-1]
    # a report carries its measurement's time: the 5 Hz schedule's, on a clock 5 s older than the shim
    assert last.time_boot_ms == pytest.approx((world.rover.next_s - world.rover.period_s + 5.0) * 1000, abs=1)
    assert last.time_boot_ms < telemetry(world, 0, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT).time_boot_ms


def test_px4_sends_gps_time_in_utc():
    w = build_world(load_mission(PX4_MISSION), base_port=0, utc_start_s=UTC0, boot_ages_s={3: 12.0})
    try:
        for _ in range(int(2.0 / w.dt_s)):
            w.step()
        k = 2
        gps = decode(w, w.endpoints[k], w._telemetry(k, mav.MAVLINK_MSG_ID_GPS_RAW_INT, w.endpoints[k].link))
        assert gps.time_usec == pytest.approx((UTC0 + w.t_s) * 1e6, abs=1)
        pos = decode(w, w.endpoints[k], w._telemetry(k, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, w.endpoints[k].link))
        assert pos.time_boot_ms == int((w.t_s + 12.0) * 1000)
    finally:
        for ep in w.endpoints + [w.rover.ep]:
            ep.close()


def from_sys(sysid):
    return lambda m: m.get_srcSystem() == sysid


def test_boot_age_option_and_a_second_target_only_process():
    """Over UDP: --boot-age sets one system's clock, the others keep their defaults; a second
    shim with --target-only runs its target on a clock of its own; UTC agrees across them."""
    t0 = time.time()
    a = Shim(MISSION, "--speedup", "1", "--boot-age", "1=1000")
    b = Shim(MISSION, "--speedup", "1", "--target-only", "--boot-age", "200=500")
    clients = []
    try:
        assert not b.vehicles and b.target[0] == 200
        v1, v2 = Client(a.vehicles[1]), Client(a.vehicles[2])
        ta, tb = Client(a.target[1]), Client(b.target[1])
        clients = [v1, v2, ta, tb]
        p1 = v1.wait("GLOBAL_POSITION_INT", condition=from_sys(1)).time_boot_ms / 1000
        p2 = v2.wait("GLOBAL_POSITION_INT", condition=from_sys(2)).time_boot_ms / 1000
        pa = ta.wait("GLOBAL_POSITION_INT", condition=from_sys(200)).time_boot_ms / 1000
        pb = tb.wait("GLOBAL_POSITION_INT", condition=from_sys(200)).time_boot_ms / 1000
        slack = time.time() - t0 + 1.0  # each shim started after t0; its clock ran at most this long
        assert 1000 <= p1 <= 1000 + slack
        assert 37.3 <= p2 <= 37.3 + slack   # vehicle index 1: 30 + 7.3
        assert 5.0 <= pa <= 5.0 + slack     # the first shim's target: the default
        assert 500 <= pb <= 500 + slack     # the second's: its own
        # TIMESYNC answers on the system's own clock, in ns
        v1.mav.timesync_send(0, 4242)
        tc1 = v1.wait("TIMESYNC", condition=lambda m: m.ts1 == 4242).tc1
        assert 1000e9 <= tc1 <= (1000 + time.time() - t0 + 1.0) * 1e9
        # one UTC: the wall clock when each shim started, plus simulated time
        u1 = v1.latest("SYSTEM_TIME", 1).time_unix_usec / 1e6
        u2 = v2.latest("SYSTEM_TIME", 2).time_unix_usec / 1e6
        assert abs(u1 - u2) < 1.5 and abs(u1 - time.time()) < 2.0
    finally:
        for c in clients:
            c.close()
        assert a.stop() == 0 and b.stop() == 0


@pytest.mark.parametrize("spec,expected", [("9=10", "no system with sysid 9"), ("1", "expected SYSID=SECONDS"),
                                           ("1=-3", "expected 0 to")])
def test_boot_age_refuses_a_bad_spec(spec, expected):
    p = subprocess.run([sys.executable, "-m", "sitl_shim", MISSION, "--base-port", "0", "--boot-age", spec],
                       capture_output=True, text=True, timeout=30)
    assert p.returncode == 2 and expected in p.stderr, p.stderr
