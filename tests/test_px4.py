"""PX4 in the shim and in the controller's link layer: OFFBOARD entry, loss, names."""
import math

import pytest

from shim_client import close_world, command, handle, open_world

from mavformation.mav.autopilots import ARDUPILOT, PX4, flavour_of
from sitl_shim.mavlink import mav

MISSION = "missions/fixed-wing/cyclic-three-px4.yaml"  # vehicle 3 (index 2) runs PX4


@pytest.fixture
def world():
    w = open_world(MISSION)
    yield w
    close_world(w)


def setpoint(world, k, roll_rad, thrust=0.5):
    q = [math.cos(roll_rad / 2), math.sin(roll_rad / 2), 0.0, 0.0]
    handle(world, k, world.endpoints[k].link.set_attitude_target_encode(
        int(world.t_s * 1000), world.planes[k].sysid, 1, 0b111, q, 0, 0, 0, thrust))


def fly(world, seconds, k=None, roll_rad=0.0):
    """Step the world; with ``k``, stream a setpoint to plane k at 20 Hz meanwhile."""
    steps = int(round(seconds / world.dt_s))
    for i in range(steps):
        if k is not None and i % max(1, int(round(0.05 / world.dt_s))) == 0:
            setpoint(world, k, roll_rad)
        world.step()


def heartbeat(world, k):
    return world.planes[k].heartbeat(world.endpoints[k].link)


OFFBOARD = (mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
HOLD = (mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3)


def test_px4_heartbeat_and_names(world):
    hb = heartbeat(world, 2)
    assert hb.autopilot == mav.MAV_AUTOPILOT_PX4 and heartbeat(world, 0).autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == (4 << 16) | (3 << 24)  # airborne in HOLD (AUTO.LOITER)
    assert flavour_of(hb.autopilot) is PX4 and PX4.mode_name(hb.custom_mode) in ("LOITER", "HOLD")
    names = world.planes[2].param_names()
    assert {"FW_R_LIM", "FW_AIRSPD_MIN", "FW_AIRSPD_MAX", "FW_THR_TRIM", "FW_P_LIM_MAX", "FW_R_TC",
            "COM_OF_LOSS_T"} <= set(names)
    assert "ROLL_LIMIT_DEG" not in names and "TRIM_THROTTLE" not in names
    assert world.planes[2].get_param("FW_THR_TRIM") == pytest.approx(0.45)  # 0..1 on PX4, % on ArduPlane
    assert world.planes[2].get_param("FW_R_LIM") == 35.0
    assert command(world, 2, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 1, 90, 5) == mav.MAV_RESULT_UNSUPPORTED


def test_offboard_needs_a_second_of_setpoints_first(world):
    assert command(world, 2, mav.MAV_CMD_DO_SET_MODE, *OFFBOARD) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    fly(world, 0.5, k=2)
    assert command(world, 2, mav.MAV_CMD_DO_SET_MODE, *OFFBOARD) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    fly(world, 0.7, k=2)
    assert command(world, 2, mav.MAV_CMD_DO_SET_MODE, *OFFBOARD) == mav.MAV_RESULT_ACCEPTED
    assert heartbeat(world, 2).custom_mode == 6 << 16 and PX4.in_control(heartbeat(world, 2).custom_mode)
    # ArduPlane's GUIDED number means nothing to PX4
    assert command(world, 2, mav.MAV_CMD_DO_SET_MODE, 1, 15, 0) == mav.MAV_RESULT_DENIED


def test_offboard_flies_the_bank_then_returns_when_the_stream_stops(world):
    """PX4 SITL with no RC went to AUTO.RTL when the setpoints stopped (SITL-BUILD.md; failsafe.cpp:
    the offboard-loss fallback, position mode, cannot run without RC and ends in RTL)."""
    fly(world, 1.2, k=2)
    assert command(world, 2, mav.MAV_CMD_DO_SET_MODE, *OFFBOARD) == mav.MAV_RESULT_ACCEPTED
    fly(world, 3.0, k=2, roll_rad=math.radians(30))
    assert math.degrees(world.fleet.bank_rad[2]) == pytest.approx(30, abs=1)
    fly(world, 0.9)  # within COM_OF_LOSS_T (1 s): still OFFBOARD
    assert heartbeat(world, 2).custom_mode == 6 << 16
    fly(world, 0.3)
    assert heartbeat(world, 2).custom_mode == (4 << 16) | (5 << 24)  # AUTO.RTL
    assert (mav.MAV_SEVERITY_INFO, "Offboard lost: RTL") in world.planes[2].notes


def test_flavours_encode_modes_as_each_autopilot_expects():
    assert ARDUPILOT.set_mode_params("CONTROL") == (1, 15, 0) and ARDUPILOT.set_mode_params("LOITER") == (1, 12, 0)
    assert PX4.set_mode_params("CONTROL") == (1, 6, 0) and PX4.set_mode_params("LOITER") == (1, 4, 3)
    assert PX4.set_mode_params("RTL") == (1, 4, 5)
    assert ARDUPILOT.mode_name(15) == "GUIDED" and PX4.mode_name(6 << 16) == "OFFBOARD"
    with pytest.raises(ValueError, match="px4 has no mode 'CIRCLE'"):
        PX4.custom_mode("CIRCLE")


def test_a_setpoint_without_thrust_does_not_keep_the_offboard_stream(world):
    """MavlinkReceiver::handle_message_set_attitude_target(): only an attitude (or rates) with a
    thrust counts as offboard control."""
    link = world.endpoints[2].link
    q = [1.0, 0.0, 0.0, 0.0]
    for _ in range(30):  # 1.5 s at 20 Hz, THROTTLE_IGNORE
        handle(world, 2, link.set_attitude_target_encode(0, 3, 1, 0b111 | 64, q, 0, 0, 0, 0.5))
        fly(world, 0.05)
    assert command(world, 2, mav.MAV_CMD_DO_SET_MODE, *OFFBOARD) == mav.MAV_RESULT_TEMPORARILY_REJECTED


def test_px4_command_results(world):
    """Navigator: DO_CHANGE_SPEED accepted in any mode; Commander: no GUIDED_CHANGE_SPEED, disarm in
    the air TEMPORARILY_REJECTED; MavlinkReceiver: an unknown message FAILED (interval) / DENIED
    (request)."""
    assert command(world, 2, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 23, -1) == mav.MAV_RESULT_ACCEPTED  # in HOLD
    fly(world, 0.1)
    assert world.fleet.airspeed_target_mps[2] == 23
    assert command(world, 2, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 23) == mav.MAV_RESULT_UNSUPPORTED
    assert command(world, 2, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert command(world, 2, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 12345, 100_000) == mav.MAV_RESULT_FAILED
    assert command(world, 2, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 5_000) == mav.MAV_RESULT_ACCEPTED
    assert command(world, 2, mav.MAV_CMD_REQUEST_MESSAGE, 12345) == mav.MAV_RESULT_DENIED
    # ArduPlane, by contrast, refuses DO_CHANGE_SPEED outside GUIDED/AUTO and a 200 Hz rate at a 50 Hz loop
    assert command(world, 0, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 23, -1) == mav.MAV_RESULT_FAILED
    assert command(world, 0, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 5_000) == mav.MAV_RESULT_DENIED


def test_px4_streams_its_own_timesync_requests_at_10_hz_until_told(world):
    """PX4 configures its TIMESYNC stream at 10 Hz on every link mode (mavlink_main.cpp); its SIH sent
    249 B/s of them on our link. SET_MESSAGE_INTERVAL stops it (-1) and puts it back (0)."""
    plane = world.planes[2]
    assert plane.intervals_s[mav.MAVLINK_MSG_ID_TIMESYNC] == pytest.approx(0.1)
    assert mav.MAVLINK_MSG_ID_TIMESYNC not in world.planes[0].intervals_s  # ArduPilot's are no stream
    assert command(world, 2, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_TIMESYNC, -1) == mav.MAV_RESULT_ACCEPTED
    assert plane.intervals_s[mav.MAVLINK_MSG_ID_TIMESYNC] is None
    assert command(world, 2, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_TIMESYNC, 0) == mav.MAV_RESULT_ACCEPTED
    assert plane.intervals_s[mav.MAVLINK_MSG_ID_TIMESYNC] == pytest.approx(0.1)
