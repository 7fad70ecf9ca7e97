"""PX4 fixed-wing, as a controller flying it in OFFBOARD sees it.

The same aeroplane as :class:`sitl_shim.autopilot.Plane`, speaking PX4's dialect
(the source read is PX4-Autopilot's src/modules/mavlink and src/modules/commander):
- HEARTBEAT with autopilot MAV_AUTOPILOT_PX4 and PX4's custom_mode (main mode in
  bits 16-23, sub mode in bits 24-31); DO_SET_MODE takes the main mode in param2
  and the sub mode in param3.
- OFFBOARD is entered only while SET_ATTITUDE_TARGET has been streaming for a second
  (gaps under 0.5 s); otherwise TEMPORARILY_REJECTED. A setpoint counts only with a
  thrust (MavlinkReceiver::handle_message_set_attitude_target()). In OFFBOARD the
  attitude and thrust are flown; when the stream stops for COM_OF_LOSS_T (default
  1 s) the plane falls back to RTL, as PX4 SITL did with no RC (failsafe.cpp: the
  offboard-loss action, position mode, cannot run without RC and ends in RTL).
- Parameters under PX4's names: FW_R_LIM, FW_AIRSPD_MIN/TRIM/MAX, FW_THR_TRIM (0..1),
  FW_P_LIM_MAX/MIN, FW_R_TC, NAV_LOITER_RAD, COM_OF_LOSS_T, MAV_SYS_ID.
- No GUIDED_CHANGE_HEADING/ALTITUDE/SPEED: UNSUPPORTED.
Internally the modes keep ArduPlane's numbers (GUIDED stands for OFFBOARD, LOITER
for HOLD) so that the world flies both the same way.
"""
from __future__ import annotations

import math
from typing import Any

from .autopilot import (ACCEPTED, BACKGROUND, DENIED, FAILED, GUIDED, INFO, LOITER, MANUAL, REQUESTABLE, RTL,
                        SCHEDULABLE, TEMP_REJECTED, UNSUPPORTED, WIND, WIND_COV, Forced, Plane, Steering, _euler,
                        as_int)
from .mavlink import mav

TIMESYNC = mav.MAVLINK_MSG_ID_TIMESYNC

# PX4's custom_mode (src/modules/commander/px4_custom_mode.h): main mode in byte 2, sub mode in byte 3
PX4_MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6, "STABILIZED": 7}
PX4_AUTO_SUB = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """union px4_custom_mode: {uint16 reserved; uint8 main_mode; uint8 sub_mode} as a uint32."""
    return ((main & 0xFF) << 16) | ((sub & 0xFF) << 24)


def px4_main_sub(custom_mode: int) -> tuple[int, int]:
    """PX4's (main mode, sub mode) of a custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


OFFBOARD_MAIN, AUTO_MAIN, MANUAL_MAIN = PX4_MAIN["OFFBOARD"], PX4_MAIN["AUTO"], PX4_MAIN["MANUAL"]
AUTO_LOITER, AUTO_RTL = PX4_AUTO_SUB["LOITER"], PX4_AUTO_SUB["RTL"]
STREAM_GAP_S = 0.5       # a longer gap breaks the setpoint stream (PX4 wants more than 2 Hz)
STREAM_LEAD_S = 1.0      # how long it must have flowed before OFFBOARD is accepted
TYPEMASK_ROLL_RATE_IGNORE, TYPEMASK_PITCH_RATE_IGNORE = 1, 2
TYPEMASK_THRUST_BODY_SET, TYPEMASK_THROTTLE_IGNORE, TYPEMASK_ATTITUDE_IGNORE = 32, 64, 128

# internal mode -> (main, sub)
_ENCODE = {GUIDED: (OFFBOARD_MAIN, 0), LOITER: (AUTO_MAIN, AUTO_LOITER), RTL: (AUTO_MAIN, AUTO_RTL),
           MANUAL: (MANUAL_MAIN, 0)}
_DECODE = {v: k for k, v in _ENCODE.items()}


class Px4Plane(Plane):
    """One PX4 fixed-wing, airborne and armed in HOLD around its start point."""

    ALIASES = {
        "FW_R_LIM": ("ROLL_LIMIT_DEG", 1.0), "FW_AIRSPD_MIN": ("AIRSPEED_MIN", 1.0),
        "FW_AIRSPD_TRIM": ("AIRSPEED_CRUISE", 1.0), "FW_AIRSPD_MAX": ("AIRSPEED_MAX", 1.0),
        "FW_THR_TRIM": ("TRIM_THROTTLE", 0.01), "FW_P_LIM_MAX": ("PTCH_LIM_MAX_DEG", 1.0),
        "FW_P_LIM_MIN": ("PTCH_LIM_MIN_DEG", 1.0), "FW_R_TC": ("RLL2SRV_TCONST", 1.0),
        "NAV_LOITER_RAD": ("WP_LOITER_RAD", 1.0), "COM_OF_LOSS_T": ("COM_OF_LOSS_T", 1.0),
        "MAV_SYS_ID": ("SYSID_THISMAV", 1.0),
    }
    DEFAULT_INTERVALS_S = {**{k: v for k, v in Plane.DEFAULT_INTERVALS_S.items() if k not in BACKGROUND and k != WIND},
                           **dict.fromkeys(
        (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_VFR_HUD,
         mav.MAVLINK_MSG_ID_SYS_STATUS, mav.MAVLINK_MSG_ID_GPS_RAW_INT), 0.5),  # the shim's choice
                           # streams/WIND_COV.hpp, off until SET_MESSAGE_INTERVAL asks (PX4's NORMAL mode
                           # would stream it at 0.5 Hz; of PX4's default stream table the shim models
                           # only TIMESYNC, below)
                           WIND_COV: None,
                           # streams/TIMESYNC.hpp: its own round-trip requests (tc1 0, ts1 its boot
                           # time in ns), configured at 10 Hz on every link mode (mavlink_main.cpp);
                           # 249 B/s on SIH's onboard link, measured
                           TIMESYNC: 0.1}
    SCHEDULABLE = (SCHEDULABLE - {WIND}) | {WIND_COV, TIMESYNC}   # WIND is ardupilotmega's: PX4 has no stream of it
    REQUESTABLE = (REQUESTABLE - {WIND}) | {WIND_COV}
    PARAM_INDEX_BY_NAME = True
    FIRMWARE = ((1, 15, 0), 0x26AC, 0x0011)
    FIRMWARE_TYPE = mav.FIRMWARE_VERSION_TYPE_OFFICIAL

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.params["COM_OF_LOSS_T"] = 1.0
        self._stream_since_s: float | None = None
        self._last_setpoint_s = -1e9

    def gps_time_usec(self, boot_s: float, utc_s: float) -> int:
        # streams/GPS_RAW_INT.hpp: the fix's UTC time once the receiver has one
        return int(utc_s * 1e6)

    def _throttle_obeyed(self) -> bool:
        return True  # OFFBOARD flies the setpoint's thrust whatever FW_THR_TRIM is

    def _setpoint_received(self, t_s: float) -> None:
        if t_s - self._last_setpoint_s > STREAM_GAP_S:
            self._stream_since_s = t_s  # a new stream starts
        self._last_setpoint_s = t_s

    def _set_attitude_target(self, msg, t_s: float) -> None:
        """MavlinkReceiver::handle_message_set_attitude_target(): the stream is kept alive by an
        attitude or body rates with a thrust; the attitude and thrust are flown in OFFBOARD."""
        mask = msg.type_mask
        attitude = not mask & TYPEMASK_ATTITUDE_IGNORE
        body_rates = not mask & TYPEMASK_ROLL_RATE_IGNORE and not mask & TYPEMASK_PITCH_RATE_IGNORE
        thrust_body = bool(mask & TYPEMASK_THRUST_BODY_SET)
        has_thrust = thrust_body or not mask & TYPEMASK_THROTTLE_IGNORE
        if (attitude or body_rates) and has_thrust:
            self._setpoint_received(t_s)
        if attitude and has_thrust and self.mode == GUIDED and all(map(math.isfinite, msg.q)):
            roll, pitch, _ = _euler(msg.q)
            thrust = getattr(msg, "thrust_body", (0.0,))[0] if thrust_body else msg.thrust
            thrust = thrust if math.isfinite(thrust) else 0.0
            for axis, value in (("roll", roll), ("pitch", pitch), ("throttle", float(thrust))):
                self.forced[axis] = Forced(value, t_s)

    def steering(self, t_s: float, x_m: float, y_m: float) -> Steering:
        if self.mode == GUIDED and t_s - self._last_setpoint_s > self.params["COM_OF_LOSS_T"]:
            # offboard lost: PX4's failsafe; with no RC its fallback ends in RTL
            self.notes.append((INFO, "Offboard lost: RTL"))  # the shim's wording
            self._set_mode(RTL, x_m, y_m)
        return super().steering(t_s, x_m, y_m)

    def handle(self, msg, t_s: float, x_m: float, y_m: float, link) -> list:
        if msg.get_type() == "SET_MODE":
            self._set_px4_mode(*px4_main_sub(msg.custom_mode), t_s, x_m, y_m)
            return []
        return super().handle(msg, t_s, x_m, y_m, link)

    def _command(self, command: int, p, frame: int, t_s, x_m, y_m, link) -> list:
        if command == mav.MAV_CMD_DO_SET_MODE:
            return [self._ack(link, command, self._set_px4_mode(as_int(p[1]), as_int(p[2]), t_s, x_m, y_m))]
        if command in (mav.MAV_CMD_GUIDED_CHANGE_HEADING, mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE,
                       mav.MAV_CMD_GUIDED_CHANGE_SPEED):
            return [self._ack(link, command, UNSUPPORTED)]  # Commander: not among its commands
        return super()._command(command, p, frame, t_s, x_m, y_m, link)

    def _disarm_refused(self) -> int:
        return TEMP_REJECTED  # Commander: "Disarming denied: not landed"

    def _do_change_speed(self, p) -> int:
        """Navigator: in any mode, param2 > 0 sets the cruising speed (no range check), else it
        resets it; always ACCEPTED. OFFBOARD flies its thrust, so it shows in HOLD and RTL."""
        self.new_airspeed_mps = float(p[1]) if p[1] > 0 else None
        return ACCEPTED

    def airspeed_target(self, t_s: float) -> float:
        target = self.new_airspeed_mps if self.new_airspeed_mps is not None else self.params["AIRSPEED_CRUISE"]
        self._target_airspeed_mps = target
        return target

    def _enter(self, mode: int, x_m: float, y_m: float) -> None:
        speed = self.new_airspeed_mps
        super()._enter(mode, x_m, y_m)
        self.new_airspeed_mps = speed  # the navigator's cruising speed outlives a mode change
        if mode == RTL:
            self.altitude_target_m = self.alt_m  # the shim's PX4 returns at its altitude

    def _set_message_interval(self, p) -> int:
        """MavlinkReceiver::set_message_interval(): FAILED for an unknown message or a non-zero
        param3, param4 or param7; no main-loop limit; interval 0 is the default rate."""
        msg_id, interval_us = as_int(p[0] + 0.5), p[1]
        # PX4_ISFINITE(param) && (int)(param + 0.5f) != 0: a NaN parameter is no parameter
        unsupported = any(math.isfinite(v) and as_int(v + 0.5) != 0 for v in (p[2], p[3], p[6]))
        if unsupported or msg_id not in self.intervals_s:
            return FAILED
        if interval_us < -0.00001:
            self.intervals_s[msg_id] = None
        elif interval_us > 0.00001:
            self.intervals_s[msg_id] = interval_us / 1e6
        else:
            self.intervals_s[msg_id] = self.DEFAULT_INTERVALS_S[msg_id]
        return ACCEPTED

    def _request_refused(self) -> int:
        return DENIED  # MavlinkReceiver::handle_request_message_command(): no such stream

    def _set_px4_mode(self, main: int, sub: int, t_s: float, x_m: float, y_m: float) -> int:
        if main in (OFFBOARD_MAIN, MANUAL_MAIN):
            sub = 0
        internal = _DECODE.get((main, sub))
        if internal is None:
            return DENIED
        if internal == GUIDED:
            streaming = (t_s - self._last_setpoint_s <= STREAM_GAP_S and self._stream_since_s is not None
                         and t_s - self._stream_since_s >= STREAM_LEAD_S)
            if not (self.armed and streaming):
                return TEMP_REJECTED
        self._set_mode(internal, x_m, y_m)
        return ACCEPTED

    def heartbeat(self, link):
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode in (GUIDED, LOITER, RTL):
            base |= mav.MAV_MODE_FLAG_STABILIZE_ENABLED | mav.MAV_MODE_FLAG_AUTO_ENABLED
        main, sub = _ENCODE.get(self.mode, (MANUAL_MAIN, 0))
        state = mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY
        return link.heartbeat_encode(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_PX4, base,
                                     px4_custom_mode(main, sub), state)
