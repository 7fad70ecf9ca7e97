"""ArduPlane's streams as the shim sends them: the telemetry a client can schedule, the
background messages of its data-stream groups, their default rates, and the small encodings
every autopilot of the shim shares (a command parameter as an int, TIMESYNC's tc1).

Imports the shim's MAVLink dialect only.
"""
from __future__ import annotations

import math

from .mavlink import mav

# telemetry a client can schedule, and ArduPilot's data-stream groups of them
TELEMETRY = {
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT",
    mav.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
    mav.MAVLINK_MSG_ID_VFR_HUD: "VFR_HUD",
    mav.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS",
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: "GPS_RAW_INT",
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: "SYSTEM_TIME",
}
# What else ArduPlane 4.7.0-dev's SITL streams on SERIAL1 at its SRn_* defaults (measured:
# 34 messages, 1.17 kB/s in all, each at 1 Hz), by stream (GCS_MAVLink_Parameters.cpp,
# STREAM_*_msgs[]). Nothing reads their content; their size on a radio is what a test of
# the budget needs, so the shim fills every field with ones (a zero tail would be cut).
BACKGROUND_BY_STREAM = {
    mav.MAV_DATA_STREAM_RAW_SENSORS: ("RAW_IMU", "SCALED_IMU2", "SCALED_IMU3", "SCALED_PRESSURE",
                                      "SCALED_PRESSURE2", "AIRSPEED"),
    mav.MAV_DATA_STREAM_EXTENDED_STATUS: ("POWER_STATUS", "MEMINFO", "MISSION_CURRENT", "NAV_CONTROLLER_OUTPUT",
                                          "POSITION_TARGET_GLOBAL_INT"),
    mav.MAV_DATA_STREAM_POSITION: ("LOCAL_POSITION_NED",),
    mav.MAV_DATA_STREAM_RC_CHANNELS: ("SERVO_OUTPUT_RAW", "RC_CHANNELS"),
    mav.MAV_DATA_STREAM_EXTRA1: ("SIMSTATE", "AHRS2", "AOA_SSA", "ESC_TELEMETRY_1_TO_4"),
    mav.MAV_DATA_STREAM_EXTRA3: ("AHRS", "TERRAIN_REPORT", "TERRAIN_REQUEST", "BATTERY_STATUS",
                                 "EKF_STATUS_REPORT", "VIBRATION"),
}
BACKGROUND = {getattr(mav, f"MAVLINK_MSG_ID_{name}"): name
              for names in BACKGROUND_BY_STREAM.values() for name in names}
# the autopilot's own wind estimate, filled by the world from the air it flies (sitl_shim/air.py):
# ArduPilot's WIND (ardupilotmega, in EXTRA3 with the 1 Hz default of its stream), PX4's WIND_COV
WIND, WIND_COV = mav.MAVLINK_MSG_ID_WIND, mav.MAVLINK_MSG_ID_WIND_COV
# the shim's own receive counters (NAMED_VALUE_INT): not ArduPilot's, off until a client asks
STATS = mav.MAVLINK_MSG_ID_NAMED_VALUE_INT
SCHEDULABLE = frozenset(TELEMETRY) | frozenset(BACKGROUND) | {WIND, STATS}
REQUESTABLE = SCHEDULABLE | {mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, mav.MAVLINK_MSG_ID_HOME_POSITION}
# GCS_MAVLink_Parameters.cpp, STREAM_*_msgs[]
STREAMS = {
    mav.MAV_DATA_STREAM_EXTENDED_STATUS: (mav.MAVLINK_MSG_ID_SYS_STATUS, mav.MAVLINK_MSG_ID_GPS_RAW_INT),
    mav.MAV_DATA_STREAM_POSITION: (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,),
    mav.MAV_DATA_STREAM_EXTRA1: (mav.MAVLINK_MSG_ID_ATTITUDE,),
    mav.MAV_DATA_STREAM_EXTRA2: (mav.MAVLINK_MSG_ID_VFR_HUD,),
    mav.MAV_DATA_STREAM_EXTRA3: (WIND, mav.MAVLINK_MSG_ID_SYSTEM_TIME),
}
for _stream, _names in BACKGROUND_BY_STREAM.items():
    STREAMS[_stream] = STREAMS.get(_stream, ()) + tuple(getattr(mav, f"MAVLINK_MSG_ID_{n}") for n in _names)
STREAMS[mav.MAV_DATA_STREAM_ALL] = tuple(m for ids in STREAMS.values() for m in ids)
# ArduPlane's SRn_* defaults are 1 Hz for every stream (GCS_MAVLink_Parameters.cpp,
# AP_MAV_DEFAULT_STREAM_RATE_* under APM_BUILD_ArduPlane)
DEFAULT_INTERVALS_S: dict[int, float | None] = {**dict.fromkeys(TELEMETRY, 1.0), WIND: 1.0,
                                                 **dict.fromkeys(BACKGROUND, 1.0), STATS: None}


def background_message(msg_id: int):
    """One of :data:`BACKGROUND`, every field (and array element) set to one."""
    cls = mav.mavlink_map[msg_id]
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    args = []
    for name, kind in zip(cls.fieldnames, cls.fieldtypes):
        n = lengths.get(name, 0)
        one = b"a" if kind == "char" else (1.0 if kind in ("float", "double") else 1)
        args.append(one * max(n, 1) if kind == "char" else ([one] * n if n else one))
    return cls(*args)


def as_int(value: float) -> int:
    """A float command parameter as C's cast takes it (towards zero); NaN and infinities as 0,
    where C leaves them undefined."""
    return int(value) if math.isfinite(value) else 0


def timesync_tc1_ns(boot_s: float) -> int:
    """TIMESYNC.tc1: the system's time since boot, taken in us and sent in ns
    (GCS_MAVLINK::timesync_receive_timestamp_ns(): micros64() * 1000; PX4's
    mavlink_timesync.cpp: hrt_absolute_time() * 1000)."""
    return int(round(boot_s * 1e6)) * 1000
