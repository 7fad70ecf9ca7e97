"""The shim's wire constants against pymavlink's own tables, and the shim's independence.

The shim has its own copies of the mode numbers and encodings (a test double must not share
the client's); here they are checked against pymavlink's mode maps, which MAVProxy and other
ground stations use, rather than against the shim's own code.
"""
import os
import subprocess
import sys

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from sitl_shim import autopilot, px4  # noqa: E402
from sitl_shim.mavlink import INCOMPAT_FLAG_SIGNED, MAVLINK2_MARKER, is_signed, mav  # noqa: E402

FIXED_WING = mavutil.mavlink.MAV_TYPE_FIXED_WING


def test_arduplane_mode_numbers_are_pymavlinks():
    by_number = mavutil.mode_mapping_bynumber(FIXED_WING)
    assert by_number == mavutil.mode_mapping_apm
    for number, name in autopilot.MODE_NAMES.items():
        assert by_number[number] == name
    for name in ("MANUAL", "CIRCLE", "AUTO", "RTL", "LOITER", "TAKEOFF", "GUIDED"):
        assert getattr(autopilot, name) == {v: k for k, v in by_number.items()}[name]
    # every number ArduPlane knows; the shim answers "No such mode" for the others
    assert autopilot.ARDUPLANE_MODE_NUMBERS == set(by_number)


@pytest.mark.parametrize("number", sorted(autopilot.MODE_NAMES))
def test_an_arduplane_heartbeat_reads_as_its_mode_in_pymavlink(number):
    plane = autopilot.Plane(1, 0.0, 0.0, 100.0, 20.0, 35.0, 60.0)
    plane.mode = number
    link = mav.MAVLink(None, 1, 1)
    hb = mav.MAVLink(None).decode(bytearray(plane.heartbeat(link).pack(link)))
    assert mavutil.mode_string_v10(hb) == autopilot.MODE_NAMES[number]


def test_px4_main_and_sub_modes_are_pymavlinks():
    for name, number in px4.PX4_MAIN.items():
        assert getattr(mavutil, f"PX4_CUSTOM_MAIN_MODE_{name}") == number
    for name, number in px4.PX4_AUTO_SUB.items():
        assert getattr(mavutil, f"PX4_CUSTOM_SUB_MODE_AUTO_{name}") == number
    # pymavlink's px4_map: name -> (base_mode, main, sub)
    for name, (_, main, sub) in mavutil.px4_map.items():
        if main in px4.PX4_MAIN.values() and (main != px4.AUTO_MAIN or sub in px4.PX4_AUTO_SUB.values()):
            assert mavutil.interpret_px4_mode(0, px4.px4_custom_mode(main, sub)) == name
            assert px4.px4_main_sub(px4.px4_custom_mode(main, sub)) == (main, sub)


def test_px4_custom_mode_bytes():
    # px4_custom_mode.h: {uint16 reserved; uint8 main_mode; uint8 sub_mode} little-endian in a uint32
    assert px4.px4_custom_mode(4, 3).to_bytes(4, "little") == bytes((0, 0, 4, 3))
    assert px4.px4_custom_mode(6) == 6 << 16


@pytest.mark.parametrize("internal,name", [(autopilot.GUIDED, "OFFBOARD"), (autopilot.LOITER, "LOITER"),
                                           (autopilot.RTL, "RTL"), (autopilot.MANUAL, "MANUAL")])
def test_a_px4_heartbeat_reads_as_its_mode_in_pymavlink(internal, name):
    plane = px4.Px4Plane(1, 0.0, 0.0, 100.0, 20.0, 35.0, 60.0)
    plane.mode = internal
    link = mav.MAVLink(None, 1, 1)
    hb = mav.MAVLink(None).decode(bytearray(plane.heartbeat(link).pack(link)))
    assert hb.autopilot == mav.MAV_AUTOPILOT_PX4
    assert mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode) == name


def test_signing_flag_is_pymavlinks():
    assert MAVLINK2_MARKER == mav.PROTOCOL_MARKER_V2 and INCOMPAT_FLAG_SIGNED == mav.MAVLINK_IFLAG_SIGNED
    plain = mav.MAVLink(None, 1, 1)
    signed = mav.MAVLink(None, 1, 1)
    signed.signing.secret_key = bytes(range(32))
    signed.signing.sign_outgoing = True
    hb = lambda link: link.heartbeat_encode(0, 0, 0, 0, 0).pack(link)
    assert is_signed(hb(signed)) and not is_signed(hb(plain))
    assert not is_signed(plain.heartbeat_encode(0, 0, 0, 0, 0).pack(mav.MAVLink(None, 1, 1))[:2])


def test_arduplane_enums_the_shim_relies_on():
    # MAV_CMD_GUIDED_CHANGE_HEADING param1 (HEADING_TYPE) and the speed types, as ArduPlane reads them
    assert (mav.HEADING_TYPE_COURSE_OVER_GROUND, mav.HEADING_TYPE_HEADING, mav.HEADING_TYPE_DEFAULT) == (0, 1, 2)
    assert (mav.SPEED_TYPE_AIRSPEED, mav.SPEED_TYPE_GROUNDSPEED) == (0, 1)


def test_the_shim_imports_none_of_the_clients_link_layer():
    code = ("import sys, sitl_shim.world, sitl_shim.__main__; "
            "print([m for m in sys.modules if m.startswith(('mavformation.mav', 'mavformation.runtime'))])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "[]"


# Measured on ArduPlane 4.7.0-dev's SITL (plane model), SERIAL1 (tcp 5762) at its SRn_* defaults,
# a client that asked for nothing: 34 message types, 1169 B/s over 23 s of its time.
ARDUPLANE_DEFAULT_DOWNLINK_BPS = 1169.0


def test_the_default_streams_cost_what_arduplane_sitls_do():
    """A plane that nobody asked anything sends what ArduPlane's SITL sent: within 10 %."""
    plane_ids = set(autopilot.DEFAULT_INTERVALS_S) - {autopilot.STATS}
    link = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    from sitl_shim.world import build_world
    world = build_world(None, vehicles=1, base_port=0)
    try:
        world.bind()
        per_second = sum(len(world._telemetry(0, msg_id, link).pack(link)) / autopilot.DEFAULT_INTERVALS_S[msg_id]
                         for msg_id in plane_ids)
        heartbeat = len(world.planes[0].heartbeat(link).pack(link))
    finally:
        for ep in world.endpoints + ([world.rover.ep] if world.rover else []):
            ep.close()
    assert abs(per_second + heartbeat - ARDUPLANE_DEFAULT_DOWNLINK_BPS) < 0.1 * ARDUPLANE_DEFAULT_DOWNLINK_BPS


def test_request_data_stream_all_stop_silences_every_stream():
    """GCS_MAVLINK::handle_request_data_stream(): MAV_DATA_STREAM_ALL sets every stream's rate."""
    plane = autopilot.Plane(1, 0, 0, 100, 20, 45, 60)
    link = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    plane.handle(link.request_data_stream_encode(1, 1, mav.MAV_DATA_STREAM_ALL, 0, 0), 0.0, 0.0, 0.0, link)
    assert all(v is None for k, v in plane.intervals_s.items() if k != autopilot.STATS)
