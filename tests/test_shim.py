"""sitl_shim as a real MAVLink client sees it: a real process, real UDP, pymavlink."""
import math
import socket
import time

import pytest

from shim_client import Client, Shim, Stepper, following, mavutil

mav = mavutil.mavlink
MISSION = "missions/fixed-wing/shim-test.yaml"
G = 9.80665


@pytest.fixture(scope="module")
def shim():
    s = Shim(MISSION, "--speedup", "4")
    yield s
    assert s.stop() == 0


def from_sys(sysid):
    return lambda m: m.get_srcSystem() == sysid


def client(shim, sysid):
    c = Client(shim.vehicles[sysid])
    c.wait("HEARTBEAT", condition=from_sys(sysid))
    return c


def test_heartbeat_is_arduplane_airborne_in_loiter(shim):
    assert sorted(shim.vehicles) == [1, 2, 3] and shim.target[0] == 200
    c = client(shim, 1)
    hb = c.latest("HEARTBEAT", 1)
    assert hb.type == mav.MAV_TYPE_FIXED_WING and hb.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == 12 and hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    pos = c.latest("GLOBAL_POSITION_INT", 1)
    assert pos.relative_alt == pytest.approx(120_000, abs=2000)  # the mission's altitude, mm
    c.close()


def test_modes_and_refusals(shim):
    """GCS_MAVLINK::_set_mode_common(): a mode Plane::set_mode() refuses is FAILED; without
    CUSTOM_MODE_ENABLED in param1, DENIED. AP_Arming_Plane::disarm(): no GCS disarm in flight
    unless forced (FAILED). ModeGuided::_enter() has no arming check."""
    c = client(shim, 2)
    assert c.command(2, mav.MAV_CMD_DO_SET_MODE, 1, 99) == mav.MAV_RESULT_FAILED      # no such mode
    assert c.wait("STATUSTEXT", condition=lambda m: from_sys(2)(m) and "No such mode 99" in m.text)
    assert c.command(2, mav.MAV_CMD_DO_SET_MODE, 0, 11) == mav.MAV_RESULT_DENIED      # not a custom mode
    assert c.command(2, mav.MAV_CMD_DO_SET_MODE, 1, 10) == mav.MAV_RESULT_ACCEPTED    # AUTO, an empty mission:
    assert c.wait("STATUSTEXT", condition=lambda m: from_sys(2)(m) and "Mission complete" in m.text)
    assert c.wait("HEARTBEAT", condition=lambda m: from_sys(2)(m) and m.custom_mode == 11)  # ... RTL
    assert c.command(2, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_FAILED  # flying: no
    assert c.command(2, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == mav.MAV_RESULT_ACCEPTED
    assert c.command(2, mav.MAV_CMD_DO_SET_MODE, 1, 15) == mav.MAV_RESULT_ACCEPTED    # GUIDED, disarmed
    assert c.command(2, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    c.mav.set_mode_send(2, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 11)  # SET_MODE message: RTL
    hb = c.wait("HEARTBEAT", condition=lambda m: from_sys(2)(m) and m.custom_mode == 11)
    assert hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert c.command(2, mav.MAV_CMD_DO_SET_MODE, 1, 12) == mav.MAV_RESULT_ACCEPTED
    c.close()


def test_message_interval_in_simulated_time(shim):
    c = client(shim, 1)
    assert c.command(1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 100_000) == 0
    c.latest("ATTITUDE", 1)
    stamps = [c.wait("ATTITUDE", condition=from_sys(1)).time_boot_ms for _ in range(12)]
    gaps = [b - a for a, b in zip(stamps[2:], stamps[3:])]
    assert sum(gaps) / len(gaps) == pytest.approx(100, abs=12)  # 10 Hz of simulated time
    c.mav.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_EXTRA2, 5, 1)  # VFR_HUD at 5 Hz
    stamps = []
    c.latest("VFR_HUD", 1)
    for _ in range(8):
        c.wait("VFR_HUD", condition=from_sys(1))
        stamps.append(c.wait("ATTITUDE", condition=from_sys(1)).time_boot_ms)
    assert (stamps[-1] - stamps[1]) / 6 == pytest.approx(200, abs=40)
    c.close()


def test_a_raised_rate_applies_at_once(shim):
    """After SET_MESSAGE_INTERVAL the next message comes at the new rate, not when the old
    (1 Hz) interval runs out: a controller must not fly a second on one report."""
    c = client(shim, 2)
    before = c.latest("GLOBAL_POSITION_INT", 2).time_boot_ms  # the default 1 Hz stream
    assert c.command(2, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 25_000) == 0
    stamps = [c.wait("GLOBAL_POSITION_INT", condition=from_sys(2)).time_boot_ms for _ in range(17)]
    assert stamps[0] - before < 200, (before, stamps)  # the old schedule would have waited 1000 ms
    gaps = [b - a for a, b in zip(stamps[1:], stamps[2:])]
    assert sum(gaps) / len(gaps) == pytest.approx(25, abs=3)  # 40 Hz of simulated time
    c.close()


def test_message_interval_faster_than_the_main_loop_allows_is_denied(shim):
    """GCS_MAVLINK::set_message_interval(): at SCHED_LOOP_RATE 50 (a 20 ms loop) an interval under
    1.25 loops (25 ms) is DENIED with a STATUSTEXT, not capped; a non-zero param3, an interval
    below -1 and a message ArduPilot has no ap_message for are DENIED too."""
    c = client(shim, 3)
    gpi = mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    assert c.command(3, mav.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 24_000) == mav.MAV_RESULT_DENIED
    assert c.wait("STATUSTEXT", condition=lambda m: from_sys(3)(m) and "too fast" in m.text)
    assert c.command(3, mav.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 100_000, 1) == mav.MAV_RESULT_DENIED
    assert c.command(3, mav.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, -2) == mav.MAV_RESULT_DENIED
    assert c.command(3, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 12345, 100_000) == mav.MAV_RESULT_DENIED
    assert c.command(3, mav.MAV_CMD_REQUEST_MESSAGE, 12345) == mav.MAV_RESULT_FAILED
    assert c.command(3, mav.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 25_000) == mav.MAV_RESULT_ACCEPTED
    c.mav.command_long_send(3, 1, mav.MAV_CMD_GET_MESSAGE_INTERVAL, 0, gpi, 0, 0, 0, 0, 0, 0)
    assert c.wait("MESSAGE_INTERVAL", condition=lambda m: m.message_id == gpi).interval_us == 25_000
    assert c.command(3, mav.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 0) == mav.MAV_RESULT_ACCEPTED  # the default, 1 Hz
    c.mav.command_long_send(3, 1, mav.MAV_CMD_GET_MESSAGE_INTERVAL, 0, gpi, 0, 0, 0, 0, 0, 0)
    assert c.wait("MESSAGE_INTERVAL", condition=lambda m: m.message_id == gpi).interval_us == 1_000_000
    c.close()


def test_params_version_timesync(shim):
    c = client(shim, 3)
    c.mav.param_request_list_send(3, 1)
    names = set()
    first = c.wait("PARAM_VALUE", condition=from_sys(3))
    names.add(first.param_id)
    while len(names) < first.param_count:
        names.add(c.wait("PARAM_VALUE", condition=from_sys(3)).param_id)
    assert {"ROLL_LIMIT_DEG", "AIRSPEED_MIN", "AIRSPEED_MAX", "WP_LOITER_RAD", "SHIM_GUID_TMO"} <= names
    assert "GUID_TIMEOUT" not in names  # ArduPlane has no such parameter: its 3 s are hard-coded
    c.mav.param_set_send(3, 1, b"WP_LOITER_RAD", 150.0, mav.MAV_PARAM_TYPE_REAL32)
    echo = c.wait("PARAM_VALUE", condition=lambda m: m.param_id == "WP_LOITER_RAD")
    assert echo.param_value == 150.0 and echo.param_index == 65535  # GCS::send_parameter_value(): index -1
    assert c.command(3, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
    v = c.wait("AUTOPILOT_VERSION", condition=from_sys(3))
    assert v.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 and v.flight_sw_version >> 24 == 4
    c.mav.timesync_send(0, 123456)
    ts = c.wait("TIMESYNC", condition=lambda m: m.ts1 == 123456)
    assert ts.tc1 > 0
    c.close()


def attitude_q(roll, pitch):
    cr, sr, cp, sp = math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    return [cr * cp, sr * cp, cr * sp, -sr * sp]


def test_target_reports_position_only(shim):
    c = Client(shim.target[1])
    stamps = []
    for _ in range(6):
        p = c.wait("GLOBAL_POSITION_INT", condition=from_sys(200))
        assert (p.vx, p.vy, p.vz, p.hdg) == (0, 0, 0, 65535)  # no velocity from the truth
        stamps.append(p.time_boot_ms)
    assert (stamps[-1] - stamps[0]) / 5 == pytest.approx(200, abs=60)  # the mission's 5 Hz
    c.close()


def test_garbage_other_sysids_and_a_flood(shim):
    port = int(shim.vehicles[3].rsplit(":", 1)[1])
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for k in range(300):
        raw.sendto(bytes((k * 7 + j) % 256 for j in range(40)), ("127.0.0.1", port))   # garbage
    frame = mavutil.mavlink.MAVLink(None, 255, 190).command_long_encode(3, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    packed = frame.pack(mavutil.mavlink.MAVLink(None, 255, 190))
    for _ in range(50):
        raw.sendto(packed[: len(packed) // 2], ("127.0.0.1", port))  # truncated
    other = mavutil.mavlink.MAVLink(None, 255, 190)
    for _ in range(100):
        raw.sendto(other.command_long_encode(77, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0).pack(other), ("127.0.0.1", port))
    c = client(shim, 3)
    for _ in range(3000):  # a command flood
        c.mav.command_long_send(3, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, mav.MAVLINK_MSG_ID_ATTITUDE, 0, 0, 0, 0, 0, 0)
    hb = c.wait("HEARTBEAT", timeout=10, condition=from_sys(3))  # still alive
    assert hb.custom_mode == 12 and hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED  # not disarmed by sysid 77
    # the shim's counters come only when asked for; the ACK queues behind the flood's 6000 answers,
    # which a loaded machine reads slowly: the wait is for robustness, not a speed claim (20 s was
    # too short once, on a slow day beside two busy loops). Sent again every 5 s, as a ground station
    # would: once, beside the suite and two busy loops, no ACK came in 60 s (the cause was not
    # recorded; a shim still behind the flood, its socket full, drops what arrives)
    assert c.command(3, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_NAMED_VALUE_INT, 1_000_000,
                     timeout=60, resend_s=5.0) == 0
    t0 = time.monotonic()
    counters = {}
    while set(counters) != {"rx_bad", "rx_other"} and time.monotonic() - t0 < 10:
        m = c.wait("NAMED_VALUE_INT", condition=from_sys(3))
        if m.name in ("rx_bad", "rx_other"):
            counters[m.name] = m.value
    assert counters["rx_bad"] > 0 and counters["rx_other"] >= 100
    c.close()


def test_the_shims_counters_are_sent_only_when_asked_for(shim):
    """No NAMED_VALUE_INT (nor their STATUSTEXT) by default, even after garbage; REQUEST_MESSAGE
    sends them once, SET_MESSAGE_INTERVAL streams them."""
    port = int(shim.vehicles[1].rsplit(":", 1)[1])
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for k in range(20):
        raw.sendto(bytes((k * 13 + j) % 256 for j in range(30)), ("127.0.0.1", port))
    c = client(shim, 1)
    end = time.monotonic() + 2.0  # 8 s of simulated time
    while time.monotonic() < end:
        c.heartbeat()
        m = c.conn.recv_match(type=["NAMED_VALUE_INT", "STATUSTEXT"], blocking=True, timeout=0.2)
        assert m is None or m.get_type() == "STATUSTEXT" and not m.text.startswith("shim:"), m
    assert c.command(1, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_NAMED_VALUE_INT) == 0
    got = {}
    while set(got) != {"rx_bad", "rx_other", "rx_unsign", "rx_badsig", "rx_msgs"}:
        m = c.wait("NAMED_VALUE_INT", condition=from_sys(1))
        got[m.name] = m.value
    assert got["rx_bad"] > 0
    c.close()


# ----- waits of simulated time, in lock-step --------------------------------------------------
# These wait out GUID_TIMEOUT, a speed or a heading. At 4x real time they slept about 40 s of
# wall time between them, and a busy machine could stretch a 2.5 Hz setpoint stream past
# GUID_TIMEOUT; stepped, they wait no wall time and see the same world every run.

@pytest.fixture(scope="module")
def stepped():
    s = Shim(MISSION, "--lockstep")
    step = Stepper(s._shim.lockstep)
    yield s, step
    step.close()
    assert s.stop() == 0


def stepped_client(shim, step, sysid):
    """A ground station on a lock-step shim: its heartbeat makes it a peer, sent to from the next step."""
    c = Client(shim.vehicles[sysid])
    following(c, step, "HEARTBEAT", sysid, dt_s=0.1)
    return c


def in_guided(stepped, sysid):
    """A stepped client whose vehicle it has put in GUIDED; and the shim's clock."""
    shim, step = stepped
    c = stepped_client(shim, step, sysid)
    assert c.command(sysid, mav.MAV_CMD_DO_SET_MODE, 1, 15) == 0
    return c, step


def stream_attitude(c, step, sysid, roll, pitch, thrust, seconds):
    """SET_ATTITUDE_TARGET at 2.5 Hz of simulated time (inside GUID_TIMEOUT's 3 s)."""
    for _ in range(int(round(seconds / 0.4))):
        c.mav.set_attitude_target_send(0, sysid, 1, 0, attitude_q(roll, pitch), 0, 0, 0, thrust)
        step.by(0.4)


def test_guided_attitude_bank_turn_rate_and_timeout(stepped):
    shim, step = stepped
    c = stepped_client(shim, step, 1)
    entry = following(c, step, "GLOBAL_POSITION_INT", 1)
    assert c.command(1, mav.MAV_CMD_DO_SET_MODE, 1, 15) == 0
    roll = math.radians(30)
    stream_attitude(c, step, 1, roll, math.radians(2), 0.5, 16.0)
    att = following(c, step, "ATTITUDE", 1)
    hud = following(c, step, "VFR_HUD", 1)
    assert math.degrees(att.roll) == pytest.approx(30, abs=1)
    # coordinated turn, heading rate g tan(phi) / V; the gyro's body z rate is that times cos(phi)
    assert att.yawspeed == pytest.approx(G * math.tan(att.roll) / hud.airspeed * math.cos(att.roll), rel=0.05)
    # stop sending: after GUID_TIMEOUT (3 s) it loiters around where GUIDED was entered
    step.by(3.5 + 12.0)
    pos = following(c, step, "GLOBAL_POSITION_INT", 1)
    hb = following(c, step, "HEARTBEAT", 1)
    assert hb.custom_mode == 15
    d = math.hypot((pos.lat - entry.lat) * 1.11e-2, (pos.lon - entry.lon) * 1.11e-2 * math.cos(math.radians(-35.36)))
    assert d < 2.5 * 100  # orbiting the entry point (WP_LOITER_RAD is 100 m here), not flying away
    assert c.command(1, mav.MAV_CMD_DO_SET_MODE, 1, 12) == 0
    c.close()


def test_pitch_zero_and_no_thrust_loses_airspeed(stepped):
    c, step = in_guided(stepped, 3)
    v0 = following(c, step, "VFR_HUD", 3).airspeed
    stream_attitude(c, step, 3, 0.0, 0.0, 0.0, 10.0)
    v1 = following(c, step, "VFR_HUD", 3).airspeed
    assert v1 < v0 - 4
    stream_attitude(c, step, 3, 0.0, 0.0, 0.6, 16.0)  # level, thrust above trim: the speed comes back
    v2 = following(c, step, "VFR_HUD", 3).airspeed
    assert v2 > v1 + 3
    assert c.command(3, mav.MAV_CMD_DO_SET_MODE, 1, 12) == 0
    c.close()


def test_heading_path_speed_and_altitude(stepped):
    c, step = in_guided(stepped, 2)
    hdg = following(c, step, "VFR_HUD", 2).heading
    target = (hdg + 90) % 360
    accel = 3.0  # m/s^2: bank limit atan(3 / g) = 17 deg
    assert c.command(2, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 1, target, accel) == 0
    banks = [abs(math.degrees(following(c, step, "ATTITUDE", 2).roll)) for _ in range(6)]
    assert max(banks) <= math.degrees(math.atan(accel / G)) + 0.5
    assert c.command(2, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 99) == mav.MAV_RESULT_FAILED  # over AIRSPEED_MAX
    assert c.command(2, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 24) == 0
    c.mav.command_int_send(2, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE,
                           0, 0, 0, 0, 0, 0, 0, 0, 140.0)
    assert c.wait("COMMAND_ACK", condition=lambda m: m.command == mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE).result == 0
    step.by(20.0)
    hud = following(c, step, "VFR_HUD", 2)
    pos = following(c, step, "GLOBAL_POSITION_INT", 2)
    assert abs((hud.heading - target + 180) % 360 - 180) < 5
    assert hud.airspeed == pytest.approx(24, abs=0.3) and pos.relative_alt / 1000 == pytest.approx(140, abs=1)
    assert c.command(2, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 20, -1) == 0
    assert c.command(2, mav.MAV_CMD_DO_SET_MODE, 1, 12) == 0
    c.close()


def test_do_change_speed_only_in_guided_or_auto(stepped):
    """GCS_MAVLINK_Plane::handle_command_DO_CHANGE_SPEED(): FAILED unless the plane is in GUIDED
    or AUTO (as measured on ArduPlane SITL); MAV_CMD_GUIDED_CHANGE_SPEED is GUIDED only
    (handle_command_int_guided_slew_commands()). Both as COMMAND_LONG and as COMMAND_INT."""
    shim, step = stepped
    c = stepped_client(shim, step, 3)
    assert c.command(3, mav.MAV_CMD_DO_SET_MODE, 1, 12) == 0  # LOITER
    assert c.command(3, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 22, -1) == mav.MAV_RESULT_FAILED
    assert c.command(3, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 22) == mav.MAV_RESULT_FAILED
    c.mav.command_int_send(3, 1, 0, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 0, 0, 22, -1, 0, 0, 0, 0)
    assert c.wait("COMMAND_ACK", condition=lambda m: m.command == mav.MAV_CMD_DO_CHANGE_SPEED).result == mav.MAV_RESULT_FAILED
    assert c.command(3, mav.MAV_CMD_DO_SET_MODE, 1, 15) == 0  # GUIDED
    c.mav.command_long_send(3, 1, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 0, 22, -1, 0, 0, 0, 0)
    ack = c.wait("COMMAND_ACK", condition=lambda m: m.command == mav.MAV_CMD_DO_CHANGE_SPEED)
    assert ack.result == mav.MAV_RESULT_ACCEPTED and (ack.target_system, ack.target_component) == (255, 190)
    # a STATUSTEXT leaves with the world's next step
    assert following(c, step, "STATUSTEXT", 3, condition=lambda m: m.text == "Set airspeed 22 m/s")
    step.by(12.0)
    assert following(c, step, "VFR_HUD", 3).airspeed == pytest.approx(22, abs=0.3)
    assert c.command(3, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 99, -1) == mav.MAV_RESULT_FAILED  # over AIRSPEED_MAX
    assert c.command(3, mav.MAV_CMD_DO_SET_MODE, 1, 12) == 0
    step.by(12.0)  # a mode change forgets the commanded speed: LOITER flies AIRSPEED_CRUISE (20)
    assert following(c, step, "VFR_HUD", 3).airspeed == pytest.approx(20, abs=0.3)
    c.close()


def test_a_ground_station_that_dies_mid_heading_leaves_the_plane_on_that_heading(stepped):
    """ModeGuided::update(): no timeout on GUIDED_CHANGE_HEADING's target. After one command and
    silence (the client gone), another client finds the plane in GUIDED on that heading, wings
    level, flying straight."""
    shim, _ = stepped
    c, step = in_guided(stepped, 1)
    target = (following(c, step, "VFR_HUD", 1).heading + 60) % 360
    assert c.command(1, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 1, target, 4.0) == 0
    c.close()  # the ground station dies
    step.by(40.0)
    late = stepped_client(shim, step, 1)
    hb = following(late, step, "HEARTBEAT", 1)
    att = following(late, step, "ATTITUDE", 1)
    hud = following(late, step, "VFR_HUD", 1)
    assert hb.custom_mode == 15
    assert abs((hud.heading - target + 180) % 360 - 180) <= 1
    assert abs(math.degrees(att.roll)) < 0.5 and abs(att.yawspeed) < 0.01
    assert late.command(1, mav.MAV_CMD_DO_SET_MODE, 1, 12) == 0
    late.close()
