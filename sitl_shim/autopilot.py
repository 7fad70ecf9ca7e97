"""ArduPlane as a ground station and a controller see it: modes, commands, params.

Each :class:`Plane` takes decoded MAVLink messages and answers with messages, as
ArduPlane 4.6 does for the parts a controller relies on (see README, "SITL shim"):
HEARTBEAT with ArduPlane's custom_mode numbers, arming and mode changes with their
COMMAND_ACK results, both GUIDED steering paths, airspeed and altitude commands,
LOITER and RTL orbits, message rates, parameters, AUTOPILOT_VERSION, TIMESYNC.
Its steering intent each tick (orbit a point, hold a bank, turn to a heading) is
read by the world, which flies every plane at once (:mod:`sitl_shim.flight`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .mavlink import mav

# ArduPlane custom_mode numbers
MANUAL, CIRCLE, AUTO, RTL, LOITER, TAKEOFF, GUIDED = 0, 1, 10, 11, 12, 13, 15
MODE_NAMES = {MANUAL: "MANUAL", CIRCLE: "CIRCLE", AUTO: "AUTO", RTL: "RTL", LOITER: "LOITER",
              TAKEOFF: "TAKEOFF", GUIDED: "GUIDED"}
FLYABLE_MODES = {MANUAL, CIRCLE, RTL, LOITER, GUIDED}  # AUTO and TAKEOFF need a mission

FORCE_DISARM = 21196  # param2 of MAV_CMD_COMPONENT_ARM_DISARM that overrides checks
ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED, FAILED = (
    mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_TEMPORARILY_REJECTED, mav.MAV_RESULT_DENIED,
    mav.MAV_RESULT_UNSUPPORTED, mav.MAV_RESULT_FAILED)

# telemetry a client can schedule, and ArduPilot's data-stream groups of them
TELEMETRY = {
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT",
    mav.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
    mav.MAVLINK_MSG_ID_VFR_HUD: "VFR_HUD",
    mav.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS",
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: "GPS_RAW_INT",
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: "SYSTEM_TIME",
}
STREAMS = {
    mav.MAV_DATA_STREAM_EXTENDED_STATUS: (mav.MAVLINK_MSG_ID_SYS_STATUS, mav.MAVLINK_MSG_ID_GPS_RAW_INT),
    mav.MAV_DATA_STREAM_POSITION: (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,),
    mav.MAV_DATA_STREAM_EXTRA1: (mav.MAVLINK_MSG_ID_ATTITUDE,),
    mav.MAV_DATA_STREAM_EXTRA2: (mav.MAVLINK_MSG_ID_VFR_HUD,),
    mav.MAV_DATA_STREAM_EXTRA3: (mav.MAVLINK_MSG_ID_SYSTEM_TIME,),
}
STREAMS[mav.MAV_DATA_STREAM_ALL] = tuple(m for ids in STREAMS.values() for m in ids)
DEFAULT_RATE_HZ = 2.0

@dataclass
class Steering:
    """What the plane's guidance wants this tick (read by the world)."""
    kind: str                  # "orbit", "bank", "heading", "level"
    centre_x_m: float = 0.0
    centre_y_m: float = 0.0
    radius_m: float = 60.0
    bank_rad: float = 0.0
    heading_rad: float = 0.0
    lat_accel_mps2: float = 0.0
    direct: bool = False       # longitudinal from pitch and thrust, not held
    pitch_rad: float = 0.0
    throttle: float = 0.0


class Plane:
    """One ArduPlane, airborne and armed in LOITER around its start point."""

    def __init__(self, sysid: int, start_x_m: float, start_y_m: float, altitude_m: float,
                 cruise_mps: float, roll_limit_deg: float, loiter_radius_m: float,
                 home_x_m: float = 0.0, home_y_m: float = 0.0):
        self.sysid = sysid
        self.params: dict[str, float] = {
            "SYSID_THISMAV": float(sysid),
            "ROLL_LIMIT_DEG": float(roll_limit_deg),
            "PTCH_LIM_MAX_DEG": 20.0,
            "PTCH_LIM_MIN_DEG": -25.0,
            "AIRSPEED_CRUISE": float(cruise_mps),
            "AIRSPEED_MIN": round(0.6 * cruise_mps, 1),
            "AIRSPEED_MAX": round(1.5 * cruise_mps, 1),
            "WP_LOITER_RAD": float(loiter_radius_m),
            "RTL_RADIUS": 0.0,
            "GUID_TIMEOUT": 3.0,
            "TRIM_THROTTLE": 45.0,
            "RLL2SRV_TCONST": 0.2,
            "SHIM_ROLL_RATE": 120.0,
            "SCHED_LOOP_RATE": 50.0,
            "SHIM_HDG_EFF": 0.68,
        }
        self.armed = True
        self.mode = LOITER
        self.centre = (start_x_m, start_y_m)   # the point LOITER orbits
        self.home = (home_x_m, home_y_m)
        self.altitude_target_m = altitude_m
        self.airspeed_target_mps = cruise_mps
        self.guided_centre = self.centre
        self.attitude: tuple[float, float, float] | None = None  # roll, pitch, thrust
        self.attitude_t_s = -1e9
        self.heading_cmd: tuple[float, float] | None = None      # heading, lateral accel
        self.intervals_s = {msg_id: 1.0 / DEFAULT_RATE_HZ for msg_id in TELEMETRY}
        self.intervals_s[mav.MAVLINK_MSG_ID_SYSTEM_TIME] = 1.0
        self.commands = 0
        self.notes: list[str] = []  # STATUSTEXT to send

    # ----- guidance -------------------------------------------------------
    def steering(self, t_s: float, x_m: float, y_m: float) -> Steering:
        if not self.armed:  # motor off: glide wings level
            return Steering("level", direct=True, pitch_rad=0.0, throttle=0.0)
        if self.mode == GUIDED:
            if self.attitude is not None and t_s - self.attitude_t_s <= self.params["GUID_TIMEOUT"]:
                roll, pitch, thrust = self.attitude
                # thrust is obeyed only when the throttle has a trim to work from
                throttle = thrust if self.params["TRIM_THROTTLE"] > 1 else 0.0
                return Steering("bank", bank_rad=roll, direct=True, pitch_rad=pitch, throttle=throttle)
            if self.heading_cmd is not None:
                heading, accel = self.heading_cmd
                return Steering("heading", heading_rad=heading, lat_accel_mps2=accel)
            cx, cy = self.guided_centre
            return Steering("orbit", cx, cy, self.params["WP_LOITER_RAD"])
        if self.mode == RTL:
            radius = self.params["RTL_RADIUS"] or self.params["WP_LOITER_RAD"]
            return Steering("orbit", self.home[0], self.home[1], abs(radius))
        if self.mode in (LOITER, CIRCLE):
            return Steering("orbit", self.centre[0], self.centre[1], self.params["WP_LOITER_RAD"])
        return Steering("level")

    # ----- messages -------------------------------------------------------
    def handle(self, msg, t_s: float, x_m: float, y_m: float, link) -> list:
        """Answer one message addressed to this plane; returns messages to send."""
        kind = msg.get_type()
        if kind == "COMMAND_LONG":
            self.commands += 1
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            return self._command(msg.command, p, t_s, x_m, y_m, link)
        if kind == "COMMAND_INT":
            self.commands += 1
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
            return self._command(msg.command, p, t_s, x_m, y_m, link)
        if kind == "SET_MODE":
            self._set_mode(msg.custom_mode, x_m, y_m)
            return []
        if kind == "SET_ATTITUDE_TARGET":
            self._setpoint_received(t_s)
            if self.mode == GUIDED and self.armed:  # used in GUIDED only; body rates and yaw ignored
                roll, pitch = _roll_pitch(msg.q)
                self.attitude = (roll, pitch, min(max(msg.thrust, 0.0), 1.0))
                self.attitude_t_s = t_s
            return []
        if kind == "PARAM_REQUEST_LIST":
            names = self.param_names()
            return [self._param_value(n, i, len(names), link) for i, n in enumerate(names)]
        if kind == "PARAM_REQUEST_READ":
            names = self.param_names()
            name = msg.param_id if msg.param_index < 0 else (
                names[msg.param_index] if msg.param_index < len(names) else None)
            if name in names:
                return [self._param_value(name, names.index(name), len(names), link)]
            return []
        if kind == "PARAM_SET":
            name, names = msg.param_id, self.param_names()
            if name in names and math.isfinite(msg.param_value):
                self.set_param(name, float(msg.param_value))
            if name in names:
                return [self._param_value(name, names.index(name), len(names), link)]
            return []
        if kind == "REQUEST_DATA_STREAM":
            for msg_id in STREAMS.get(msg.req_stream_id, ()):
                self.intervals_s[msg_id] = (1.0 / msg.req_message_rate
                                            if msg.start_stop and msg.req_message_rate > 0 else None)
            return []
        if kind == "TIMESYNC":
            if msg.tc1 == 0:  # a request: answer with our clock, echoing theirs
                return [link.timesync_encode(int(t_s * 1e9), msg.ts1)]
            return []
        return []

    def _command(self, command: int, p, t_s, x_m, y_m, link) -> list:
        result, extra = UNSUPPORTED, []
        if command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                self.armed, result = True, ACCEPTED
            elif int(p[1]) == FORCE_DISARM:
                self.armed, result = False, ACCEPTED
            else:
                result = DENIED  # ArduPlane refuses to disarm a flying plane unless forced
        elif command == mav.MAV_CMD_DO_SET_MODE:
            result = self._set_mode(int(p[1]), x_m, y_m)
        elif command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result = self._set_mode(RTL, x_m, y_m)
        elif command == mav.MAV_CMD_NAV_LOITER_UNLIM:
            result = self._set_mode(LOITER, x_m, y_m)
        elif command in (mav.MAV_CMD_GUIDED_CHANGE_SPEED, mav.MAV_CMD_DO_CHANGE_SPEED):
            speed = p[1]
            if command == mav.MAV_CMD_DO_CHANGE_SPEED and int(p[0]) not in (0, 1):  # 0, 1: airspeed
                result = UNSUPPORTED
            elif self.params["AIRSPEED_MIN"] <= speed <= self.params["AIRSPEED_MAX"]:
                self.airspeed_target_mps, result = float(speed), ACCEPTED
            else:
                result = DENIED
        elif command == mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE:
            if self.mode != GUIDED:
                result = FAILED
            else:
                self.altitude_target_m, result = float(p[6]), ACCEPTED
        elif command == mav.MAV_CMD_GUIDED_CHANGE_HEADING:
            if self.mode != GUIDED:
                result = FAILED
            elif int(p[0]) != 1 or not 0 <= p[1] < 360 or p[2] <= 0:
                result = DENIED
            else:  # heading type 1: course over ground; p3 is the lateral-acceleration limit
                self.heading_cmd = (math.radians(p[1]), float(p[2]))
                self.attitude = None
                result = ACCEPTED
        elif command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval_us = int(p[0]), p[1]
            if msg_id not in TELEMETRY:
                result = UNSUPPORTED
            else:
                self.intervals_s[msg_id] = (None if interval_us < 0 else
                                            1.0 / DEFAULT_RATE_HZ if interval_us == 0 else interval_us / 1e6)
                result = ACCEPTED
        elif command == mav.MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(p[0])
            if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                extra, result = [self._version(link)], ACCEPTED
            elif msg_id == mav.MAVLINK_MSG_ID_HOME_POSITION:
                extra, result = ["HOME_POSITION"], ACCEPTED
            elif msg_id in TELEMETRY:
                extra, result = [msg_id], ACCEPTED
            else:
                result = UNSUPPORTED
        elif command == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            extra, result = [self._version(link)], ACCEPTED
        elif command == mav.MAV_CMD_GET_HOME_POSITION:
            extra, result = ["HOME_POSITION"], ACCEPTED
        return [link.command_ack_encode(command, result)] + extra

    def _set_mode(self, custom_mode: int, x_m: float, y_m: float) -> int:
        if custom_mode not in MODE_NAMES:
            return DENIED
        if custom_mode not in FLYABLE_MODES:
            return DENIED  # AUTO and TAKEOFF: no mission in the shim
        if custom_mode == GUIDED and not self.armed:
            return TEMP_REJECTED
        if custom_mode == GUIDED and self.mode != GUIDED:
            self.guided_centre = (x_m, y_m)  # GUIDED starts by loitering where it was entered
            self.attitude, self.heading_cmd = None, None
        if custom_mode in (LOITER, CIRCLE) and self.mode != custom_mode:
            self.centre = (x_m, y_m)
        if custom_mode != self.mode:
            self.notes.append(f"Mode {MODE_NAMES[custom_mode]}")
        self.mode = custom_mode
        return ACCEPTED

    # ----- parameters: the world reads ``params`` by ArduPlane's names; a vehicle publishes its own
    ALIASES: dict[str, tuple[str, float]] = {}  # published name -> (name in params, scale)

    def param_names(self) -> list[str]:
        return sorted(self.params) if not self.ALIASES else sorted(
            set(self.ALIASES) | {n for n in self.params if n.startswith("SHIM_")})

    def get_param(self, name: str) -> float:
        inner, scale = self.ALIASES.get(name, (name, 1.0))
        return self.params[inner] * scale

    def set_param(self, name: str, value: float) -> None:
        inner, scale = self.ALIASES.get(name, (name, 1.0))
        if inner == "SYSID_THISMAV":
            return  # changing identity needs a reboot
        self.params[inner] = value / scale

    def _setpoint_received(self, t_s: float) -> None:
        pass  # ArduPlane keeps no record of a setpoint stream outside GUIDED

    def _param_value(self, name: str, index: int, count: int, link):
        return link.param_value_encode(name.encode(), self.get_param(name), mav.MAV_PARAM_TYPE_REAL32, count, index)

    FIRMWARE = ((4, 6, 0), 0x1209, 0x5740)  # version, USB vendor and product ids

    def _version(self, link):
        caps = (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET)
        (major, minor, patch), vendor, product = self.FIRMWARE
        version = (major << 24) | (minor << 16) | (patch << 8) | 255  # 255: an official release
        return link.autopilot_version_encode(caps, version, 0, 0, 0, bytes(8), bytes(8), bytes(8),
                                             vendor, product, self.sysid, bytes(18))

    def heartbeat(self, link):
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode == GUIDED:
            base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.mode in (GUIDED, LOITER, CIRCLE, RTL, AUTO):
            base |= mav.MAV_MODE_FLAG_STABILIZE_ENABLED | mav.MAV_MODE_FLAG_AUTO_ENABLED
        state = mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY
        return link.heartbeat_encode(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.mode, state)


def _roll_pitch(q) -> tuple[float, float]:
    """Roll and pitch of a quaternion (w, x, y, z), ZYX Euler angles."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    return roll, pitch
