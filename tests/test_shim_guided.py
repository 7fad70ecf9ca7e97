"""The shim's ArduPlane, stepped in-process, against what ArduPlane's source does.

Each test names the ArduPlane function it holds the shim to. Expected numbers are computed
here from the source's rules (gains, limits, formulas), not read back from the shim.
"""
import math

import pytest

from shim_client import close_world, command, handle, open_world

from mavformation.mission import load_mission
from sitl_shim.mavlink import mav
from sitl_shim.world import build_world

G = 9.80665
MISSION = "missions/fixed-wing/shim-test.yaml"  # 20 m/s, 35 deg roll limit, 120 m, AIRSPEED 12..30
GUIDED, LOITER, RTL, CIRCLE, AUTO, TAKEOFF, MANUAL = 15, 12, 11, 1, 10, 13, 0
ACCEPTED, DENIED, FAILED, UNSUPPORTED = (mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_DENIED, mav.MAV_RESULT_FAILED,
                                         mav.MAV_RESULT_UNSUPPORTED)
# SET_ATTITUDE_TARGET type_mask bits
ROLL_RATE_IGN, PITCH_RATE_IGN, YAW_RATE_IGN, THROTTLE_IGN, ATTITUDE_IGN = 1, 2, 4, 64, 128


@pytest.fixture
def world():
    w = open_world(MISSION, utc_start_s=1_800_000_000.0)
    yield w
    close_world(w)


def command_int(world, k, cmd, frame, p1=0, p2=0, p3=0, p4=0, x=0, y=0, z=0.0):
    link = world.endpoints[k].link
    replies = handle(world, k, link.command_int_encode(world.planes[k].sysid, 1, frame, cmd, 0, 0, p1, p2, p3, p4, x, y, z))
    return replies[-1].result


def q_of(roll, pitch=0.0, yaw=0.0):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def setpoint(world, k, roll=0.0, pitch=0.0, thrust=0.45, type_mask=0):
    handle(world, k, world.endpoints[k].link.set_attitude_target_encode(
        0, world.planes[k].sysid, 1, type_mask, q_of(roll, pitch), 0, 0, 0, thrust))


def fly(world, seconds, every_s=None, each=None):
    """Step the world; with ``each``, call it every ``every_s`` simulated seconds meanwhile."""
    steps = int(round(seconds / world.dt_s))
    period = int(round(every_s / world.dt_s)) if every_s else 0
    for i in range(steps):
        if each and i % period == 0:
            each()
        world.step()


def telemetry(world, k, msg_id):
    link = world.endpoints[k].link
    return mav.MAVLink(None).decode(bytearray(world._telemetry(k, msg_id, link).pack(link)))


# ----- 1. speed commands ------------------------------------------------------------------
@pytest.mark.parametrize("mode", [LOITER, RTL, CIRCLE, MANUAL, TAKEOFF])
def test_do_change_speed_fails_outside_guided_and_auto(world, mode):
    """GCS_MAVLINK_Plane::handle_command_DO_CHANGE_SPEED(): FAILED unless is_guided_mode() or AUTO;
    handle_command_int_guided_slew_commands(): GUIDED_CHANGE_SPEED only in GUIDED."""
    assert command(world, 0, mav.MAV_CMD_DO_SET_MODE, 1, mode) == ACCEPTED
    assert command(world, 0, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 22, -1) == FAILED
    assert command(world, 0, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 22) == FAILED
    assert command_int(world, 0, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 0, 22, -1) == FAILED
    fly(world, 10)
    assert world.fleet.airspeed_target_mps[0] == 20.0


def test_do_change_speed_in_guided_as_plane_do_change_speed_does(world):
    """Plane::do_change_speed(): an airspeed within AIRSPEED_MIN..MAX, -2 for the default; a
    groundspeed sets MIN_GROUNDSPEED; otherwise a throttle in (0, 100] sets TRIM_THROTTLE."""
    plane = world.planes[0]
    assert command(world, 0, mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == ACCEPTED
    assert command(world, 0, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 25, -1) == ACCEPTED
    assert (mav.MAV_SEVERITY_INFO, "Set airspeed 25 m/s") in plane.notes
    fly(world, 15)
    assert world.fleet.airspeed_mps[0] == pytest.approx(25, abs=0.05)
    assert command(world, 0, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 31, -1) == FAILED      # over AIRSPEED_MAX 30
    assert command(world, 0, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 31, 55) == ACCEPTED    # ... but the throttle part
    assert plane.params["TRIM_THROTTLE"] == 55
    assert command(world, 0, mav.MAV_CMD_DO_CHANGE_SPEED, 1, 7) == ACCEPTED         # groundspeed
    assert plane.params["MIN_GROUNDSPEED"] == 7 and world.fleet.airspeed_target_mps[0] == 25
    assert command(world, 0, mav.MAV_CMD_DO_CHANGE_SPEED, 2, 3) == FAILED           # climb speed, no throttle
    assert command(world, 0, mav.MAV_CMD_DO_CHANGE_SPEED, 0, -2) == ACCEPTED        # back to AIRSPEED_CRUISE
    fly(world, 0.1)
    assert world.fleet.airspeed_target_mps[0] == 20


def test_guided_change_speed_slews_at_its_acceleration_and_wins(world):
    """ModeGuided::handle_change_airspeed() and Plane::calc_airspeed_errors(): the target moves
    from the current one at param3 m/s^2 (0: at once); it wins over DO_CHANGE_SPEED; a new mode
    forgets both (Mode::enter())."""
    assert command(world, 1, mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == ACCEPTED
    assert command(world, 1, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 1, 25) == DENIED    # only airspeed
    assert command(world, 1, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 11) == FAILED    # under AIRSPEED_MIN 12
    assert command(world, 1, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 26, 0.5) == ACCEPTED
    assert command(world, 1, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 14, -1) == ACCEPTED
    fly(world, 4.0)
    assert world.fleet.airspeed_target_mps[1] == pytest.approx(20 + 0.5 * 4.0, abs=0.03)
    fly(world, 10.0)
    assert world.fleet.airspeed_target_mps[1] == 26
    assert command(world, 1, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 18, 0) == ACCEPTED  # 0: as fast as it can
    fly(world, 0.1)
    assert world.fleet.airspeed_target_mps[1] == 18
    assert command(world, 1, mav.MAV_CMD_DO_SET_MODE, 1, LOITER) == ACCEPTED
    fly(world, 0.1)
    assert world.fleet.airspeed_target_mps[1] == 20


# ----- 4. the heading path when the commands stop ------------------------------------------
def test_heading_path_holds_the_last_heading_for_good_when_commands_stop(world):
    """ModeGuided::update(): target_heading has no timeout (only forced roll, pitch and throttle
    have their 3000 ms); it holds until a mode change (Mode::enter()) or heading type 2. A ground
    station that dies after one GUIDED_CHANGE_HEADING leaves the plane flying that heading,
    straight and level, at its GUIDED altitude and airspeed."""
    f = world.fleet
    assert command(world, 2, mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == ACCEPTED
    alt0 = f.alt_m[2]
    target_deg = (math.degrees(f.heading_rad[2]) + 120) % 360
    assert command(world, 2, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 1, target_deg, 4.0) == ACCEPTED
    fly(world, 60)  # then nothing more, for minutes
    x0, y0 = f.x_m[2], f.y_m[2]
    headings = []
    for _ in range(24):
        fly(world, 10)
        headings.append(math.degrees(f.heading_rad[2]) % 360)
        assert world.planes[2].mode == GUIDED
        assert f.alt_m[2] == pytest.approx(alt0, abs=0.5)
    assert max(abs((h - target_deg + 180) % 360 - 180) for h in headings) < 0.5
    d = math.hypot(f.x_m[2] - x0, f.y_m[2] - y0)
    assert d == pytest.approx(20.0 * 240, rel=0.005)  # a straight line at 20 m/s, not an orbit
    # heading type 2 hands the plane back to GUIDED's loiter at the point it was entered
    assert command(world, 2, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 2, 0, 0) == ACCEPTED
    assert world.planes[2].steering(world.t_s, f.x_m[2], f.y_m[2]).kind == "orbit"


def test_heading_bank_is_guided_p_times_the_error_within_the_acceleration_limit(world):
    """ModeGuided::update(): bank = GUIDED_P (5000 cd/rad) x error, within atan(accel / g) and
    ROLL_LIMIT_DEG."""
    f = world.fleet
    assert command(world, 0, mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == ACCEPTED
    hdg = math.degrees(f.heading_rad[0])
    assert command(world, 0, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 1, (hdg + 10) % 360, 5.0) == ACCEPTED
    world.step()
    assert math.degrees(f.bank_cmd_rad[0]) == pytest.approx(50 * math.radians(10), abs=0.1)  # 8.7 deg
    assert command(world, 0, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 1, (hdg + 90) % 360, 5.0) == ACCEPTED
    world.step()
    assert math.degrees(f.bank_cmd_rad[0]) == pytest.approx(math.degrees(math.atan(5.0 / G)), abs=0.05)  # measured: 22.1 deg at 4
    assert command(world, 0, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 1, (hdg + 90) % 360, 0) == ACCEPTED  # 0.05 m/s^2
    world.step()
    assert math.degrees(f.bank_cmd_rad[0]) == pytest.approx(math.degrees(math.atan(0.05 / G)), abs=0.01)
    assert command(world, 0, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 1, 360, 5.0) == DENIED
    assert command(world, 0, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 3, 10, 5.0) == DENIED
    assert command(world, 0, mav.MAV_CMD_DO_SET_MODE, 1, LOITER) == ACCEPTED
    assert command(world, 0, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 1, 10, 5.0) == FAILED


def test_course_over_ground_heading_allows_for_the_wind():
    """HEADING_TYPE_COURSE_OVER_GROUND (0) steers the ground track: in a cross wind the yaw differs
    from it by the crab angle asin(w / V)."""
    w = build_world(load_mission(MISSION), base_port=0, wind=(0.0, 5.0))  # 5 m/s from the south
    try:
        assert command(w, 0, mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == ACCEPTED
        assert command(w, 0, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 90, 4.0) == ACCEPTED  # track east
        fly(w, 90)
        ve, vn, _ = (float(v[0]) for v in w.fleet.ground_velocity(*w.wind))
        assert math.degrees(math.atan2(ve, vn)) == pytest.approx(90, abs=0.5)
        crab = math.degrees(math.asin(5.0 / w.fleet.airspeed_mps[0]))
        assert math.degrees(w.fleet.heading_rad[0]) == pytest.approx(90 + crab, abs=0.5)  # nose into the wind
    finally:
        for ep in w.endpoints + [w.rover.ep]:
            ep.close()


def test_a_forced_roll_outlasts_a_heading_command_by_its_3_s(world):
    """ModeGuided::update(): the forced roll is tested first; GUIDED_CHANGE_HEADING does not clear
    it, so the heading path takes over only 3 s after the last SET_ATTITUDE_TARGET."""
    assert command(world, 0, mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == ACCEPTED
    setpoint(world, 0, roll=math.radians(20))
    assert command(world, 0, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 1, 0, 5.0) == ACCEPTED
    fly(world, 2.9)
    assert world.planes[0].steering(world.t_s, 0, 0).kind == "bank"
    assert math.degrees(world.fleet.bank_rad[0]) == pytest.approx(20, abs=0.5)
    fly(world, 0.2)
    assert world.planes[0].steering(world.t_s, 0, 0).kind == "heading"


# ----- 7. SET_ATTITUDE_TARGET: type_mask and thrust ---------------------------------------
def test_type_mask_as_arduplane_reads_it(world):
    """GCS_MAVLINK_Plane::handle_set_attitude_target(): roll comes from the quaternion unless both
    ATTITUDE_IGNORE and ROLL_RATE_IGNORE are set (pitch, yaw likewise); throttle unless
    THROTTLE_IGNORE; ignored outside GUIDED, and forgotten on entering it."""
    plane = world.planes[0]
    setpoint(world, 0, roll=0.3)  # in LOITER: not even recorded
    assert command(world, 0, mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == ACCEPTED
    assert plane.forced == {}
    every = ROLL_RATE_IGN | PITCH_RATE_IGN | YAW_RATE_IGN | ATTITUDE_IGN
    setpoint(world, 0, roll=0.3, pitch=0.05, type_mask=every)
    assert set(plane.forced) == {"throttle"}
    plane.forced.clear()
    setpoint(world, 0, roll=0.3, pitch=0.05, type_mask=every & ~ROLL_RATE_IGN | THROTTLE_IGN)
    assert set(plane.forced) == {"roll"} and plane.forced["roll"].value == pytest.approx(0.3)
    plane.forced.clear()
    setpoint(world, 0, roll=0.3, pitch=0.05, type_mask=ROLL_RATE_IGN | PITCH_RATE_IGN | YAW_RATE_IGN)  # "rates off"
    assert set(plane.forced) == {"roll", "pitch", "yaw", "throttle"}
    assert plane.forced["pitch"].value == pytest.approx(0.05)


def test_pitch_forced_alone_climbs_while_tecs_holds_the_airspeed(world):
    """ModeGuided::update(): pitch forced, roll and throttle not: the plane loiters, climbs at
    V sin(pitch), and TECS's throttle keeps its airspeed."""
    f = world.fleet
    assert command(world, 1, mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == ACCEPTED
    mask = ATTITUDE_IGN | ROLL_RATE_IGN | YAW_RATE_IGN | THROTTLE_IGN  # pitch rate not ignored: pitch taken
    pitch = math.radians(5)
    fly(world, 2.0, 0.5, lambda: setpoint(world, 1, roll=0.4, pitch=pitch, thrust=0.0, type_mask=mask))
    h0 = f.alt_m[1]
    fly(world, 10.0, 0.5, lambda: setpoint(world, 1, roll=0.4, pitch=pitch, thrust=0.0, type_mask=mask))
    assert f.alt_m[1] - h0 == pytest.approx(20.0 * math.sin(pitch) * 10.0, rel=0.02)
    assert f.airspeed_mps[1] == pytest.approx(20.0, abs=0.05)
    assert world.planes[1].steering(world.t_s, f.x_m[1], f.y_m[1]).kind == "orbit"  # roll not forced


def test_thrust_is_ignored_when_trim_throttle_is_1_or_less(world):
    """ModeGuided::update(): the forced throttle is used only while TRIM_THROTTLE > 1; otherwise
    TECS flies the throttle and holds the airspeed (not a dead engine)."""
    f, plane = world.fleet, world.planes[2]
    assert command(world, 2, mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == ACCEPTED
    plane.params["TRIM_THROTTLE"] = 1.0
    fly(world, 20.0, 0.5, lambda: setpoint(world, 2, thrust=0.0))
    assert f.airspeed_mps[2] == pytest.approx(20.0, abs=0.05)
    plane.params["TRIM_THROTTLE"] = 45.0
    fly(world, 20.0, 0.5, lambda: setpoint(world, 2, thrust=0.0))
    assert f.airspeed_mps[2] < 15.0


# ----- 3. ATTITUDE body rates ------------------------------------------------------------------
def test_attitude_rates_are_body_rates_in_a_steady_banked_turn(world):
    """GCS_MAVLINK::send_attitude(): rollspeed/pitchspeed/yawspeed are AP_AHRS::get_gyro(), body
    rates. Steady bank phi, level: r = psi_dot cos(phi), q = psi_dot sin(phi), p = 0, and
    (q sin(phi) + r cos(phi)) / cos(theta) gives back the heading rate."""
    assert command(world, 0, mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == ACCEPTED
    fly(world, 10.0, 0.5, lambda: setpoint(world, 0, roll=math.radians(31)))
    att0 = telemetry(world, 0, mav.MAVLINK_MSG_ID_ATTITUDE)
    hud = telemetry(world, 0, mav.MAVLINK_MSG_ID_VFR_HUD)
    world.step()
    att1 = telemetry(world, 0, mav.MAVLINK_MSG_ID_ATTITUDE)
    phi, theta = att0.roll, att0.pitch
    assert math.degrees(phi) == pytest.approx(31, abs=0.1) and abs(theta) < 1e-3
    psi_dot = G * math.tan(phi) / hud.airspeed  # the coordinated turn's heading rate
    assert att0.yawspeed == pytest.approx(psi_dot * math.cos(phi), abs=1e-3)
    assert att0.pitchspeed == pytest.approx(psi_dot * math.sin(phi), abs=1e-3)
    assert abs(att0.rollspeed) < 1e-3
    heading_rate = ((att1.yaw - att0.yaw + math.pi) % (2 * math.pi) - math.pi) / world.dt_s
    recovered = (att1.pitchspeed * math.sin(att1.roll) + att1.yawspeed * math.cos(att1.roll)) / math.cos(att1.pitch)
    assert recovered == pytest.approx(heading_rate, abs=1e-3)


def test_attitude_rates_give_back_the_euler_rates_while_rolling_and_climbing(world):
    """The inverse of the body-rate relation recovers the Euler-angle rates the model flew:
    phi_dot = p + (q sin(phi) + r cos(phi)) tan(theta), theta_dot = q cos(phi) - r sin(phi)."""
    assert command(world, 1, mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == ACCEPTED
    fly(world, 3.0, 0.5, lambda: setpoint(world, 1, roll=math.radians(-10), pitch=math.radians(6), thrust=0.8))
    setpoint(world, 1, roll=math.radians(30), pitch=math.radians(6), thrust=0.8)
    world.step()
    for _ in range(5):  # rolling in
        a0 = telemetry(world, 1, mav.MAVLINK_MSG_ID_ATTITUDE)
        world.step()
        a1 = telemetry(world, 1, mav.MAVLINK_MSG_ID_ATTITUDE)
        phi, th, p, q, r = a1.roll, a1.pitch, a1.rollspeed, a1.pitchspeed, a1.yawspeed
        phi_dot = p + (q * math.sin(phi) + r * math.cos(phi)) * math.tan(th)
        theta_dot = q * math.cos(phi) - r * math.sin(phi)
        psi_dot = (q * math.sin(phi) + r * math.cos(phi)) / math.cos(th)
        assert abs(phi_dot) > 0.05  # really rolling
        assert phi_dot == pytest.approx((a1.roll - a0.roll) / world.dt_s, abs=1e-3)
        assert theta_dot == pytest.approx((a1.pitch - a0.pitch) / world.dt_s, abs=1e-3)
        assert psi_dot == pytest.approx(((a1.yaw - a0.yaw + math.pi) % (2 * math.pi) - math.pi) / world.dt_s, abs=1e-3)


# ----- 7. modes ---------------------------------------------------------------------------------
def test_mode_entries_set_their_own_targets(world):
    """ModeGuided::_enter(): loiter here, at this altitude. ModeRTL::_enter(): RTL_ALTITUDE
    (100 m). ModeCircle::update(): bank ROLL_LIMIT_DEG / 3, no centre. A mode the shim does not
    fly, and a number ArduPlane has not, are FAILED; the number is taken as a byte."""
    f, plane = world.fleet, world.planes[0]
    assert command(world, 0, mav.MAV_CMD_DO_SET_MODE, 1, RTL) == ACCEPTED
    fly(world, 40)
    assert f.alt_m[0] == pytest.approx(100, abs=0.5)
    assert command(world, 0, mav.MAV_CMD_DO_SET_MODE, 1, GUIDED + 256) == ACCEPTED and plane.mode == GUIDED
    fly(world, 30)
    assert f.alt_m[0] == pytest.approx(100, abs=0.5)  # GUIDED holds the altitude it was entered at
    assert command(world, 0, mav.MAV_CMD_DO_SET_MODE, 1, CIRCLE) == ACCEPTED
    fly(world, 20)
    assert math.degrees(f.bank_rad[0]) == pytest.approx(35 / 3, abs=0.05)
    assert command(world, 0, mav.MAV_CMD_DO_SET_MODE, 1, 5) == FAILED  # FBWA: ArduPlane has it, the shim does not
    assert command(world, 0, mav.MAV_CMD_DO_SET_MODE, 1, 9) == FAILED
    assert (mav.MAV_SEVERITY_WARNING, "No such mode 9") in plane.notes
    assert command(world, 0, mav.MAV_CMD_DO_SET_MODE, 1, TAKEOFF) == ACCEPTED  # above TKOFF_ALT (50 m)
    assert (mav.MAV_SEVERITY_INFO, "Above TKOFF alt - loitering") in plane.notes
    assert command(world, 0, mav.MAV_CMD_COMPONENT_ARM_DISARM, 2) == UNSUPPORTED


def test_guided_change_altitude_frames_rate_and_refusals(world):
    """handle_command_int_guided_slew_commands(): z of 0 or -1 DENIED, the frame's altitude
    reference (GLOBAL: above sea level), param3 the climb rate."""
    f = world.fleet
    home_amsl = world.frame.alt_m
    assert command(world, 1, mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == ACCEPTED
    assert command_int(world, 1, mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, z=0.0) == DENIED
    assert command_int(world, 1, mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE, mav.MAV_FRAME_LOCAL_NED, z=130.0) == DENIED
    assert command_int(world, 1, mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE, mav.MAV_FRAME_GLOBAL, p3=1.0,
                       z=home_amsl + 130.0) == ACCEPTED
    h0 = f.alt_m[1]
    fly(world, 5)
    assert f.alt_m[1] - h0 == pytest.approx(5.0, abs=0.1)  # 1 m/s, not TECS's 5
    fly(world, 20)
    assert f.alt_m[1] == pytest.approx(130, abs=0.3)
    assert command(world, 1, mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE, 0, 0, 0, 0, 0, 0, 110) == ACCEPTED  # long: relative
    fly(world, 30)
    assert f.alt_m[1] == pytest.approx(110, abs=0.3)


# ----- 7. parameters -----------------------------------------------------------------------------
def test_param_read_and_set_as_gcs_param_answers(world):
    """GCS_MAVLINK::param_io_timer(): index -1 reads by name and answers with index -1; an unknown
    name or index gets nothing. handle_param_set(): unknown or NaN dropped, else echoed (index -1)."""
    link = world.endpoints[0].link
    names = world.planes[0].param_names()
    by_name = handle(world, 0, link.param_request_read_encode(1, 1, b"WP_LOITER_RAD", -1))
    assert len(by_name) == 1 and by_name[0].param_id == "WP_LOITER_RAD" and by_name[0].param_index == 65535
    assert by_name[0].param_value == world.planes[0].params["WP_LOITER_RAD"]
    by_index = handle(world, 0, link.param_request_read_encode(1, 1, b"", 3))
    assert by_index[0].param_id == names[3] and by_index[0].param_index == 3
    assert handle(world, 0, link.param_request_read_encode(1, 1, b"NO_SUCH_PARAM", -1)) == []
    assert handle(world, 0, link.param_request_read_encode(1, 1, b"", len(names))) == []
    assert handle(world, 0, link.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, mav.MAV_PARAM_TYPE_REAL32)) == []
    assert handle(world, 0, link.param_set_encode(1, 1, b"TRIM_THROTTLE", math.nan, mav.MAV_PARAM_TYPE_REAL32)) == []
    echo = handle(world, 0, link.param_set_encode(1, 1, b"TRIM_THROTTLE", 50.0, mav.MAV_PARAM_TYPE_REAL32))
    assert echo[0].param_value == 50.0 and echo[0].param_index == 65535 and echo[0].param_count == len(names)


def test_nan_parameters_leave_the_model_finite(world):
    """C casts a NaN parameter to garbage; the shim must neither crash nor fly NaN."""
    nan = math.nan
    assert command(world, 0, mav.MAV_CMD_DO_SET_MODE, nan, nan) == DENIED
    assert command(world, 0, mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == ACCEPTED
    for cmd, p in ((mav.MAV_CMD_GUIDED_CHANGE_SPEED, (0, 22, nan)), (mav.MAV_CMD_DO_CHANGE_SPEED, (nan, nan, nan)),
                   (mav.MAV_CMD_GUIDED_CHANGE_HEADING, (1, nan, 5)), (mav.MAV_CMD_GUIDED_CHANGE_HEADING, (1, 90, nan)),
                   (mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE, (0, 0, nan, 0, 0, 0, 130)),
                   (mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE, (0, 0, 0, 0, 0, 0, nan)),
                   (mav.MAV_CMD_SET_MESSAGE_INTERVAL, (nan, nan)), (mav.MAV_CMD_REQUEST_MESSAGE, (nan,))):
        command(world, 0, cmd, *p)
    handle(world, 0, world.endpoints[0].link.set_attitude_target_encode(0, 1, 1, 0, [nan, 0, 0, 0], 0, 0, 0, nan))
    fly(world, 5)
    f = world.fleet
    for v in (f.x_m, f.y_m, f.alt_m, f.heading_rad, f.airspeed_mps, f.bank_rad, f.pitch_rad):
        assert all(map(math.isfinite, v))
