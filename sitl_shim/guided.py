"""ArduPlane's personality in flight: its modes, what its guidance steers each tick, and
GUIDED's commands (attitude target, speed, altitude, heading) as ArduPlane 4.7 takes them.

:class:`GuidedPlane` holds a plane's state; :class:`sitl_shim.autopilot.Plane` adds the
MAVLink face (messages, commands, message rates, parameters). Each rule names the function
of ArduPlane/ it mirrors. Imports the shim's MAVLink dialect and :mod:`.streams`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from .mavlink import mav
from .streams import DEFAULT_INTERVALS_S, as_int

# ArduPlane's custom_mode numbers (ArduPlane/mode.h, Mode::Number)
MANUAL, CIRCLE, AUTO, RTL, LOITER, TAKEOFF, GUIDED = 0, 1, 10, 11, 12, 13, 15
MODE_NAMES = {MANUAL: "MANUAL", CIRCLE: "CIRCLE", AUTO: "AUTO", RTL: "RTL", LOITER: "LOITER",
              TAKEOFF: "TAKEOFF", GUIDED: "GUIDED"}  # the modes the shim flies
# every number Plane::mode_from_mode_num() knows; the rest get "No such mode"
ARDUPLANE_MODE_NUMBERS = frozenset(range(0, 9)) | frozenset(range(10, 27))
ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED, FAILED = (
    mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_TEMPORARILY_REJECTED, mav.MAV_RESULT_DENIED,
    mav.MAV_RESULT_UNSUPPORTED, mav.MAV_RESULT_FAILED)
INFO, WARNING = mav.MAV_SEVERITY_INFO, mav.MAV_SEVERITY_WARNING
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


class GuidedPlane:
    """One ArduPlane in flight, airborne and armed in LOITER around its start point: its state, its
    modes, the steering its guidance asks each tick, and GUIDED's commands as ArduPlane takes them."""

    DEFAULT_INTERVALS_S = DEFAULT_INTERVALS_S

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


def _euler(q) -> tuple[float, float, float]:
    """Roll, pitch and yaw of a quaternion (w, x, y, z), ZYX Euler angles (Quaternion::get_euler_*)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw
