"""ArduPlane as a ground station and a controller see it: modes, commands, params.

Each :class:`Plane` takes decoded MAVLink messages and answers with messages, as
ArduPlane 4.7 does for the parts a controller relies on (see README, "SITL shim").
The source read is ArduPilot's ArduPlane/ and libraries/GCS_MAVLink/; each rule below
names the function it mirrors. Its steering intent each tick (orbit a point, hold a
bank, turn to a heading) is read by the world, which flies every plane at once
(:mod:`sitl_shim.flight`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from .mavlink import mav

# ArduPlane's custom_mode numbers (ArduPlane/mode.h, Mode::Number)
MANUAL, CIRCLE, AUTO, RTL, LOITER, TAKEOFF, GUIDED = 0, 1, 10, 11, 12, 13, 15
MODE_NAMES = {MANUAL: "MANUAL", CIRCLE: "CIRCLE", AUTO: "AUTO", RTL: "RTL", LOITER: "LOITER",
              TAKEOFF: "TAKEOFF", GUIDED: "GUIDED"}  # the modes the shim flies
# every number Plane::mode_from_mode_num() knows; the rest get "No such mode"
ARDUPLANE_MODE_NUMBERS = frozenset(range(0, 9)) | frozenset(range(10, 27))

FORCE_ARM_DISARM = 21196  # param2 of MAV_CMD_COMPONENT_ARM_DISARM that overrides checks
ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED, FAILED = (
    mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_TEMPORARILY_REJECTED, mav.MAV_RESULT_DENIED,
    mav.MAV_RESULT_UNSUPPORTED, mav.MAV_RESULT_FAILED)
INFO, WARNING = mav.MAV_SEVERITY_INFO, mav.MAV_SEVERITY_WARNING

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

GUIDED_OVERRIDE_S = 3.0  # ModeGuided::update(): a forced roll, pitch or throttle lasts 3000 ms
SPEED_ACCEL_MAX_MPS2 = 1000.0  # ModeGuided::handle_change_airspeed(): "0: as fast as possible"
ALT_RATE_MAX_MPS = 1000.0      # GCS_MAVLINK_Plane::handle_command_int_guided_slew_commands(), likewise


SteeringKind = Literal["orbit", "bank", "heading", "level"]


@dataclass
class Steering:
    """What the plane's guidance wants this tick (read by the world)."""
    kind: SteeringKind
    centre_x_m: float = 0.0
    centre_y_m: float = 0.0
    radius_m: float = 60.0
    bank_rad: float = 0.0
    heading_rad: float = 0.0
    course: bool = False       # heading path: steer the ground course, not the yaw
    lat_accel_mps2: float = 0.0
    pitch_rad: float | None = None   # forced pitch; None: TECS holds the altitude
    throttle: float | None = None    # forced throttle (0..1); None: TECS holds the airspeed


@dataclass
class Forced:
    """An axis SET_ATTITUDE_TARGET forced, and when (guided_state.forced_rpy_cd, last_forced_rpy_ms)."""
    value: float
    t_s: float


@dataclass
class HeadingTarget:
    """MAV_CMD_GUIDED_CHANGE_HEADING's target (guided_state.target_heading*)."""
    heading_rad: float
    accel_mps2: float
    course: bool


@dataclass
class GuidedSpeed:
    """MAV_CMD_GUIDED_CHANGE_SPEED's slewed target (guided_state.target_airspeed_*)."""
    target_mps: float
    accel_mps2: float   # signed: towards the target
    t_s: float


class Plane:
    """One ArduPlane, airborne and armed in LOITER around its start point."""

    DEFAULT_INTERVALS_S = DEFAULT_INTERVALS_S
    SCHEDULABLE = SCHEDULABLE    # what SET_MESSAGE_INTERVAL may schedule
    REQUESTABLE = REQUESTABLE    # what REQUEST_MESSAGE may ask for
    PARAM_INDEX_BY_NAME = False  # ArduPilot answers a read by name, and a set, with param_index -1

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
            "MIN_GROUNDSPEED": 0.0,   # DO_CHANGE_SPEED type 1 sets it; the shim flies no groundspeed floor
            "WP_LOITER_RAD": float(loiter_radius_m),
            "RTL_RADIUS": 0.0,
            "RTL_ALTITUDE": 100.0,    # m above home; -1: the altitude RTL was entered at (ALT_HOLD_HOME)
            "TKOFF_ALT": 50.0,
            "GUIDED_P": 5000.0,       # heading path: centidegrees of bank per radian of heading error
            "TRIM_THROTTLE": 45.0,
            "RLL2SRV_TCONST": 0.2,
            "SCHED_LOOP_RATE": 50.0,
            "SHIM_ROLL_RATE": 120.0,
            "SHIM_TURN_EFF": 1.0,
            "SHIM_EAS2TAS": 1.0,
            "SHIM_GUID_TMO": GUIDED_OVERRIDE_S,  # ArduPlane hard-codes it; a knob for tests only
        }
        self.armed = True
        self.mode = LOITER
        self.centre = (start_x_m, start_y_m)   # the point LOITER orbits
        self.home = (home_x_m, home_y_m)
        self.home_alt_amsl_m = 0.0             # set by the world: MAV_FRAME_GLOBAL altitudes are AMSL
        self.alt_m = altitude_m                # current altitude above home, kept by the world
        self.altitude_target_m = altitude_m
        self.climb_rate_mps: float | None = None  # a GUIDED_CHANGE_ALTITUDE rate
        self.guided_centre = self.centre
        self.forced: dict[str, Forced] = {}    # "roll", "pitch", "yaw", "throttle"
        self.heading_target: HeadingTarget | None = None
        self.guided_speed: GuidedSpeed | None = None
        self.new_airspeed_mps: float | None = None    # DO_CHANGE_SPEED's (new_airspeed_cm)
        self._target_airspeed_mps = float(cruise_mps)  # last tick's target (target_airspeed_cm)
        self.intervals_s: dict[int, float | None] = dict(self.DEFAULT_INTERVALS_S)
        self.boot_age_s = 0.0      # how long before the shim started this system booted (set by the world)
        self.commands = 0
        self.notes: list[tuple[int, str]] = []  # STATUSTEXT to send: (severity, text)
        self.heartbeat_now = False  # a mode change sends a HEARTBEAT at once
        self._requester = (0, 0)

    # ----- clocks -----------------------------------------------------------
    def boot_s(self, t_s: float) -> float:
        """This system's time since boot (AP_HAL::millis()/micros64()) at shim time ``t_s``."""
        return t_s + self.boot_age_s

    def gps_time_usec(self, boot_s: float, utc_s: float) -> int:
        """GPS_RAW_INT.time_usec: ArduPilot sends the time since boot of the last fix, in us
        (AP_GPS::send_mavlink_gps_raw(): last_fix_time_ms(0) * 1000), not UTC. The shim's
        GPS fixes at every message."""
        return int(boot_s * 1000) * 1000

    # ----- guidance -------------------------------------------------------
    def steering(self, t_s: float, x_m: float, y_m: float) -> Steering:
        if not self.armed:  # motor off: glide wings level
            return Steering("level", pitch_rad=0.0, throttle=0.0)
        if self.mode == GUIDED:
            return self._guided_steering(t_s)
        if self.mode == RTL:
            radius = self.params["RTL_RADIUS"] or self.params["WP_LOITER_RAD"]
            return Steering("orbit", self.home[0], self.home[1], abs(radius))
        if self.mode in (LOITER, TAKEOFF):
            return Steering("orbit", self.centre[0], self.centre[1], abs(self.params["WP_LOITER_RAD"]))
        if self.mode == CIRCLE:  # ModeCircle::update(): a gentle circle, nav_roll = roll_limit / 3
            return Steering("bank", bank_rad=math.radians(self.params["ROLL_LIMIT_DEG"]) / 3)
        return Steering("level")

    def _guided_steering(self, t_s: float) -> Steering:
        """ModeGuided::update(): a forced roll wins, else the heading target, else loiter at the
        point GUIDED was entered; pitch and throttle each forced or left to TECS. The heading
        target has no timeout: it holds until the mode changes or a heading type 2 cancels it."""
        roll, pitch = self._forced_value("roll", t_s), self._forced_value("pitch", t_s)
        throttle = self._forced_value("throttle", t_s) if self._throttle_obeyed() else None
        if throttle is not None:
            throttle = min(max(throttle, 0.0), 1.0)
        if roll is not None:
            s = Steering("bank", bank_rad=roll)
        elif self.heading_target is not None:
            h = self.heading_target
            s = Steering("heading", heading_rad=h.heading_rad, lat_accel_mps2=h.accel_mps2, course=h.course)
        else:
            cx, cy = self.guided_centre
            s = Steering("orbit", cx, cy, abs(self.params["WP_LOITER_RAD"]))
        s.pitch_rad, s.throttle = pitch, throttle
        return s

    def _forced_value(self, axis: str, t_s: float) -> float | None:
        f = self.forced.get(axis)
        return f.value if f is not None and t_s - f.t_s < self.params["SHIM_GUID_TMO"] else None

    def _throttle_obeyed(self) -> bool:
        # ModeGuided::update(): a forced throttle needs aparm.throttle_cruise > 1, else TECS flies it
        return self.params["TRIM_THROTTLE"] > 1

    def airspeed_target(self, t_s: float) -> float:
        """The airspeed TECS flies to (Plane::calc_airspeed_errors()): in GUIDED a GUIDED_CHANGE_SPEED
        target slewed at its acceleration, else a DO_CHANGE_SPEED one; AIRSPEED_CRUISE otherwise."""
        target = self.params["AIRSPEED_CRUISE"]
        if self.mode == GUIDED and self.guided_speed is not None:
            gs = self.guided_speed
            target = self._target_airspeed_mps + (t_s - gs.t_s) * gs.accel_mps2
            gs.t_s = t_s
            target = min(gs.target_mps, target) if gs.accel_mps2 > 0 else max(gs.target_mps, target)
        elif self.mode == GUIDED and self.new_airspeed_mps is not None:
            target = self.new_airspeed_mps
        target = min(max(target, self.params["AIRSPEED_MIN"]), self.params["AIRSPEED_MAX"])
        self._target_airspeed_mps = target
        return target

    # ----- messages -------------------------------------------------------
    def handle(self, msg, t_s: float, x_m: float, y_m: float, link) -> list:
        """Answer one message addressed to this plane; returns messages to send, and the ids
        (ints) of messages the world must build."""
        kind = msg.get_type()
        self._requester = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "COMMAND_LONG":
            self.commands += 1
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            # GCS_MAVLINK::try_command_long_as_command_int(): handled as COMMAND_INT, frame relative
            return self._command(msg.command, p, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, t_s, x_m, y_m, link)
        if kind == "COMMAND_INT":
            self.commands += 1
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
            return self._command(msg.command, p, msg.frame, t_s, x_m, y_m, link)
        if kind == "SET_MODE":
            self._do_set_mode(msg.base_mode, msg.custom_mode, x_m, y_m)  # GCS_MAVLINK::handle_set_mode(): no ACK
            return []
        if kind == "SET_ATTITUDE_TARGET":
            self._set_attitude_target(msg, t_s)
            return []
        if kind == "PARAM_REQUEST_LIST":
            names = self.param_names()
            return [self._param_value(n, i, len(names), link) for i, n in enumerate(names)]
        if kind == "PARAM_REQUEST_READ":
            return self._param_request_read(msg, link)
        if kind == "PARAM_SET":
            return self._param_set(msg, link)
        if kind == "REQUEST_DATA_STREAM":
            # GCS_MAVLINK::handle_request_data_stream(): start_stop 0 stops, 1 sets the rate
            if msg.start_stop in (0, 1):
                for msg_id in (m for m in STREAMS.get(msg.req_stream_id, ()) if m in self.intervals_s):
                    self.intervals_s[msg_id] = (1.0 / msg.req_message_rate
                                                if msg.start_stop and msg.req_message_rate > 0 else None)
            return []
        if kind == "TIMESYNC":
            if msg.tc1 == 0:  # a request: answer with our clock, echoing theirs
                return [link.timesync_encode(timesync_tc1_ns(self.boot_s(t_s)), msg.ts1)]
            return []
        return []

    def _ack(self, link, command: int, result: int):
        # GCS_MAVLINK::handle_command_long(): the ACK is addressed to the requester
        return link.command_ack_encode(command, result, 0, 0, *self._requester)

    def _command(self, command: int, p, frame: int, t_s, x_m, y_m, link) -> list:
        before: list[Any] = []  # messages sent before the ACK, and after it
        after: list[Any] = []
        result = UNSUPPORTED
        if command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._arm_disarm(p)
        elif command == mav.MAV_CMD_DO_SET_MODE:
            result = self._do_set_mode(p[0], p[1], x_m, y_m)
        elif command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._set_mode(RTL, x_m, y_m)
            result = ACCEPTED  # GCS_MAVLINK_Plane::handle_command_int_packet(): set_mode's result is ignored
        elif command == mav.MAV_CMD_NAV_LOITER_UNLIM:
            self._set_mode(LOITER, x_m, y_m)
            result = ACCEPTED
        elif command == mav.MAV_CMD_DO_CHANGE_SPEED:
            result = self._do_change_speed(p)
        elif command == mav.MAV_CMD_GUIDED_CHANGE_SPEED:
            result = self._guided_change_speed(p, t_s)
        elif command == mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE:
            result = self._guided_change_altitude(p, frame)
        elif command == mav.MAV_CMD_GUIDED_CHANGE_HEADING:
            result = self._guided_change_heading(p, t_s)
        elif command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_message_interval(p)
        elif command == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            before, result = self._get_message_interval(as_int(p[0]), link)
        elif command == mav.MAV_CMD_REQUEST_MESSAGE:
            before, result, after = self._request_message(as_int(p[0]), as_int(p[1]), link)
        elif command == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            # GCS_MAVLINK::handle_command_request_autopilot_capabilities(): param1 must be 1
            result, after = (ACCEPTED, [self._version(link)]) if p[0] == 1 else (FAILED, [])
        elif command == mav.MAV_CMD_GET_HOME_POSITION:
            result, after = ACCEPTED, [mav.MAVLINK_MSG_ID_HOME_POSITION]
        return before + [self._ack(link, command, result)] + after

    # ----- commands, each as ArduPlane answers it --------------------------
    def _arm_disarm(self, p) -> int:
        """GCS_MAVLINK::handle_command_component_arm_disarm(); AP_Arming_Plane::disarm() refuses
        a GCS disarm while flying unless forced."""
        if p[0] == 1:
            self.armed = True
            return ACCEPTED
        if p[0] == 0:
            if self.armed and p[1] != FORCE_ARM_DISARM:
                return self._disarm_refused()
            self.armed = False
            return ACCEPTED
        return UNSUPPORTED

    def _disarm_refused(self) -> int:
        return FAILED

    def _do_set_mode(self, base_mode: float, custom_mode: float, x_m: float, y_m: float) -> int:
        """GCS_MAVLINK::_set_mode_common(): only custom modes; a refused one is FAILED."""
        base = as_int(base_mode) & 0xFF
        if base & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            # Plane::set_mode(const uint8_t): the number is taken as a byte
            return ACCEPTED if self._set_mode(as_int(custom_mode) & 0xFF, x_m, y_m) else FAILED
        if base == mav.MAV_MODE_FLAG_DECODE_POSITION_SAFETY:  # the safety switch
            return ACCEPTED if as_int(custom_mode) in (0, 1) else DENIED
        return DENIED

    def _set_mode(self, mode: int, x_m: float, y_m: float) -> bool:
        """Plane::set_mode(): the same mode is kept as it is; a new one starts afresh (Mode::enter())."""
        if mode not in MODE_NAMES:
            if mode in ARDUPLANE_MODE_NUMBERS:
                self.notes.append((WARNING, f"shim: mode {mode} not simulated"))
            else:
                self.notes.append((WARNING, f"No such mode {mode}"))  # AP_Vehicle::notify_no_such_mode()
            return False
        if mode == self.mode:
            return True
        self._enter(mode, x_m, y_m)
        if mode == AUTO:
            # ModeAuto::_enter() starts the mission; the shim's is empty, so it completes at once
            # (Plane::exit_mission_callback())
            self._enter(RTL, x_m, y_m)
            self.notes.append((INFO, "Mission complete, changing mode to RTL"))
        return True

    def _enter(self, mode: int, x_m: float, y_m: float) -> None:
        # Mode::enter(): external attitude, heading, speed and altitude guidance all reset
        self.forced.clear()
        self.heading_target = None
        self.guided_speed = None
        self.new_airspeed_mps = None
        self.climb_rate_mps = None
        if mode == GUIDED:  # ModeGuided::_enter(): loiter at the current location and altitude
            self.guided_centre = (x_m, y_m)
            self.altitude_target_m = self.alt_m
        elif mode in (LOITER, CIRCLE):  # do_loiter_at_location(), ModeCircle::_enter(): here, this altitude
            self.centre = (x_m, y_m)
            self.altitude_target_m = self.alt_m
        elif mode == RTL:  # ModeRTL::_enter(): do_RTL(get_RTL_altitude_cm())
            rtl_alt = self.params["RTL_ALTITUDE"]
            self.altitude_target_m = self.alt_m if rtl_alt < 0 else rtl_alt
        elif mode == TAKEOFF:
            # ModeTakeoff::update(), flying: above TKOFF_ALT it loiters where it is, else it climbs there
            self.centre = (x_m, y_m)
            tkoff = self.params["TKOFF_ALT"]
            above = self.alt_m >= tkoff
            self.altitude_target_m = self.alt_m if above else tkoff
            text = "Above TKOFF alt - loitering" if above else "Climbing to TKOFF alt then loitering"
            self.notes.append((INFO, text))
        else:
            self.altitude_target_m = self.alt_m
        self.mode = mode
        self.heartbeat_now = True  # Plane::set_mode(): gcs().send_message(MSG_HEARTBEAT)

    def _set_attitude_target(self, msg, t_s: float) -> None:
        """GCS_MAVLINK_Plane::handle_set_attitude_target(): used in GUIDED only. type_mask is
        inverted; roll is taken from the quaternion unless both the attitude and the roll rate
        are ignored (pitch, yaw likewise); thrust unless THROTTLE_IGNORE. Body rates themselves
        are never flown."""
        if self.mode != GUIDED:
            return
        mask = msg.type_mask ^ 0xFF
        attitude_mask = mask & 0b10000111
        if all(map(math.isfinite, msg.q)):  # the shim's guard: ArduPlane would cast NaN to centidegrees
            roll, pitch, yaw = _euler(msg.q)
            for bit, axis, value in ((0b001, "roll", roll), (0b010, "pitch", pitch), (0b100, "yaw", yaw)):
                if attitude_mask & (0b10000000 | bit) or attitude_mask == 0b10000000:
                    self.forced[axis] = Forced(value, t_s)
        if mask & 0b01000000 and math.isfinite(msg.thrust):
            self.forced["throttle"] = Forced(float(msg.thrust), t_s)

    def _do_change_speed(self, p) -> int:
        """GCS_MAVLINK_Plane::handle_command_DO_CHANGE_SPEED(): FAILED unless in GUIDED or AUTO
        (is_guided_mode() also holds in AVOID_ADSB, which the shim does not fly); then
        Plane::do_change_speed()."""
        if self.mode not in (GUIDED, AUTO):
            return FAILED
        speed_type, speed, throttle_pct = as_int(p[0]), p[1], p[2]
        if speed_type == mav.SPEED_TYPE_AIRSPEED:
            if speed == -2:
                self.new_airspeed_mps = None  # back to the default airspeed
                return ACCEPTED
            if self.params["AIRSPEED_MIN"] <= speed <= self.params["AIRSPEED_MAX"]:
                self.new_airspeed_mps = float(speed)
                self.notes.append((INFO, f"Set airspeed {int(speed)} m/s"))
                return ACCEPTED
        elif speed_type == mav.SPEED_TYPE_GROUNDSPEED:
            self.notes.append((INFO, f"Set groundspeed {int(speed)}"))
            self.params["MIN_GROUNDSPEED"] = float(speed)
            return ACCEPTED
        if 0 < throttle_pct <= 100:  # an airspeed it refused, or another speed type: the throttle part
            self.notes.append((INFO, f"Set throttle {int(throttle_pct)}"))
            self.params["TRIM_THROTTLE"] = float(throttle_pct)
            return ACCEPTED
        return FAILED

    def _guided_change_speed(self, p, t_s: float) -> int:
        """handle_command_int_guided_slew_commands(), ModeGuided::handle_change_airspeed()."""
        if self.mode != GUIDED:
            return FAILED
        if as_int(p[0]) != mav.SPEED_TYPE_AIRSPEED:
            return DENIED
        speed, accel = p[1], p[2]
        if not self.params["AIRSPEED_MIN"] <= speed <= self.params["AIRSPEED_MAX"]:
            return FAILED
        if not math.isfinite(accel):
            return DENIED  # the shim's guard: ArduPlane would slew at NaN
        if self.guided_speed is not None and self.guided_speed.target_mps == speed:
            return ACCEPTED  # already slewing there
        rate = SPEED_ACCEL_MAX_MPS2 if accel == 0 else abs(accel)
        if speed < self._target_airspeed_mps:
            rate = -rate
        self.guided_speed = GuidedSpeed(float(speed), rate, t_s)
        return ACCEPTED

    def _guided_change_altitude(self, p, frame: int) -> int:
        """handle_command_int_guided_slew_commands(): GUIDED only; z of -1 or 0 refused; the frame
        says what the altitude is above (mavlink_coordinate_frame_to_location_alt_frame()); param3
        is the climb rate (0: as fast as possible)."""
        if self.mode != GUIDED:
            return FAILED
        z = p[6]
        if z == -1 or z == 0:
            return DENIED
        if not (math.isfinite(z) and math.isfinite(p[2])):
            return DENIED  # the shim's guard: ArduPlane would cast NaN to centimetres
        if frame in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT):
            target = z - self.home_alt_amsl_m
        elif frame in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                       mav.MAV_FRAME_GLOBAL_TERRAIN_ALT, mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT):
            target = z  # terrain: the shim's ground is flat at home's altitude
        else:
            return DENIED
        self.altitude_target_m = float(target)
        self.climb_rate_mps = ALT_RATE_MAX_MPS if p[2] == 0 else abs(p[2])
        return ACCEPTED

    def _guided_change_heading(self, p, t_s: float) -> int:
        """handle_command_int_guided_slew_commands(): GUIDED only, heading in [0, 360); param1
        0 = course over ground, 1 = heading (yaw), 2 = cancel; param3 the lateral-acceleration
        limit, at least 0.05 m/s^2."""
        if self.mode != GUIDED:
            return FAILED
        heading_deg, kind = p[1], as_int(p[0])
        if not 0.0 <= heading_deg < 360.0:  # also refuses NaN, which ArduPlane would take
            return DENIED
        if kind == mav.HEADING_TYPE_DEFAULT:
            self.heading_target = None
            return ACCEPTED
        if kind not in (mav.HEADING_TYPE_COURSE_OVER_GROUND, mav.HEADING_TYPE_HEADING):
            return DENIED
        heading = math.radians((heading_deg + 180.0) % 360.0 - 180.0)
        accel = p[2] if p[2] > 0.05 else 0.05  # MAX(param3, 0.05f), which a NaN loses
        self.heading_target = HeadingTarget(heading, float(accel),
                                            kind == mav.HEADING_TYPE_COURSE_OVER_GROUND)
        return ACCEPTED

    # ----- message rates -----------------------------------------------------
    def loop_period_us(self) -> int:
        """AP_Scheduler: SCHED_LOOP_RATE, held within 50..2000 Hz, as a period in whole us."""
        rate = min(max(int(self.params["SCHED_LOOP_RATE"]), 50), 2000)
        return 1_000_000 // rate

    def _set_message_interval(self, p) -> int:
        """GCS_MAVLINK::handle_command_set_message_interval() and set_message_interval()."""
        if p[2] != 0:
            return DENIED
        msg_id, interval_us = as_int(p[0]), as_int(p[1])
        if msg_id not in self.SCHEDULABLE:
            return DENIED  # "No ap_message for mavlink id"
        if interval_us == 0:
            default = self.DEFAULT_INTERVALS_S[msg_id]
            interval_ms = 0 if default is None else int(round(default * 1000))
        elif interval_us == -1:
            interval_ms = 0
        elif interval_us < 0:
            return DENIED
        else:
            interval_ms = 1 if interval_us < 1000 else min(interval_us, 60_000_000) // 1000
        # cap_message_interval(): faster than 1.25 main-loop periods is refused, not capped
        if interval_ms != 0 and interval_ms * 800 < self.loop_period_us():
            self.notes.append((INFO, f"Requested rate for message ID {msg_id} too fast. Increase SCHED_LOOP_RATE"))
            return DENIED
        self.intervals_s[msg_id] = interval_ms / 1000 if interval_ms else None
        return ACCEPTED

    def _get_message_interval(self, msg_id: int, link) -> tuple[list, int]:
        """GCS_MAVLINK::handle_command_get_message_interval(): MESSAGE_INTERVAL, then the ACK."""
        if msg_id not in self.SCHEDULABLE:
            return [link.message_interval_encode(msg_id, 0)], FAILED  # not available
        interval = self.intervals_s.get(msg_id)
        return [link.message_interval_encode(msg_id, -1 if interval is None else int(round(interval * 1e6)))], ACCEPTED

    def _request_message(self, msg_id: int, param2: int, link) -> tuple[list, int, list]:
        """GCS_MAVLINK::handle_command_request_message(): the ACK, then the message."""
        if msg_id == mav.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            before, result = self._get_message_interval(param2, link)
            return before, result, []
        if msg_id not in self.REQUESTABLE:
            return [], self._request_refused(), []
        if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return [], ACCEPTED, [self._version(link)]
        return [], ACCEPTED, [msg_id]

    def _request_refused(self) -> int:
        return FAILED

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
        self.params[inner] = value / scale  # SYSID_THISMAV too: stored, used after a reboot

    def _param_request_read(self, msg, link) -> list:
        """GCS_MAVLINK::param_io_timer(): index -1 reads by name, else by index; an unknown name
        or index gets no answer. The reply carries the request's index (-1 for a name)."""
        names = self.param_names()
        if msg.param_index == -1:
            name = msg.param_id
            if name not in names:
                return []
            index = names.index(name) if self.PARAM_INDEX_BY_NAME else -1
        elif 0 <= msg.param_index < len(names):
            name, index = names[msg.param_index], msg.param_index
        else:
            return []
        return [self._param_value(name, index, len(names), link)]

    def _param_set(self, msg, link) -> list:
        """GCS_MAVLINK::handle_param_set(): unknown names and NaN/inf are dropped silently; a
        set is echoed by GCS::send_parameter_value() with param_index -1."""
        names = self.param_names()
        name = msg.param_id
        if name not in names or not math.isfinite(msg.param_value):
            return []
        self.set_param(name, float(msg.param_value))
        index = names.index(name) if self.PARAM_INDEX_BY_NAME else -1
        return [self._param_value(name, index, len(names), link)]

    def _param_value(self, name: str, index: int, count: int, link):
        return link.param_value_encode(name.encode(), self.get_param(name), mav.MAV_PARAM_TYPE_REAL32,
                                       count, index & 0xFFFF)

    FIRMWARE = ((4, 7, 0), 0x1209, 0x5740)  # version, USB vendor and product ids (the source read)
    FIRMWARE_TYPE = mav.FIRMWARE_VERSION_TYPE_DEV  # ArduPlane/version.h: 4.7.0-dev

    def _version(self, link):
        caps = (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET)
        (major, minor, patch), vendor, product = self.FIRMWARE
        version = (major << 24) | (minor << 16) | (patch << 8) | self.FIRMWARE_TYPE
        return link.autopilot_version_encode(caps, version, 0, 0, 0, bytes(8), bytes(8), bytes(8),
                                             vendor, product, self.sysid, bytes(18))

    def heartbeat(self, link):
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode == GUIDED:
            base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.mode in (GUIDED, LOITER, CIRCLE, RTL, AUTO, TAKEOFF):
            base |= mav.MAV_MODE_FLAG_STABILIZE_ENABLED | mav.MAV_MODE_FLAG_AUTO_ENABLED
        state = mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY
        return link.heartbeat_encode(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.mode, state)


def as_int(value: float) -> int:
    """A float command parameter as C's cast takes it (towards zero); NaN and infinities as 0,
    where C leaves them undefined."""
    return int(value) if math.isfinite(value) else 0


def timesync_tc1_ns(boot_s: float) -> int:
    """TIMESYNC.tc1: the system's time since boot, taken in us and sent in ns
    (GCS_MAVLINK::timesync_receive_timestamp_ns(): micros64() * 1000; PX4's
    mavlink_timesync.cpp: hrt_absolute_time() * 1000)."""
    return int(round(boot_s * 1e6)) * 1000


def _euler(q) -> tuple[float, float, float]:
    """Roll, pitch and yaw of a quaternion (w, x, y, z), ZYX Euler angles (Quaternion::get_euler_*)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw
