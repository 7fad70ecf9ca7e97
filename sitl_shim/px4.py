"""PX4 fixed-wing, as a controller flying it in OFFBOARD sees it.

The same aeroplane as :class:`sitl_shim.autopilot.Plane`, speaking PX4's dialect:
- HEARTBEAT with autopilot MAV_AUTOPILOT_PX4 and PX4's custom_mode (main mode in
  bits 16-23, sub mode in bits 24-31); DO_SET_MODE takes the main mode in param2
  and the sub mode in param3.
- OFFBOARD is entered only while SET_ATTITUDE_TARGET has been streaming for a second
  (gaps under 0.5 s); otherwise TEMPORARILY_REJECTED. In OFFBOARD the attitude and
  thrust are flown; when the stream stops for COM_OF_LOSS_T (default 1 s) the plane
  falls back to HOLD (AUTO.LOITER) where it is, and says so in a STATUSTEXT.
- Parameters under PX4's names: FW_R_LIM, FW_AIRSPD_MIN/TRIM/MAX, FW_THR_TRIM (0..1),
  FW_P_LIM_MAX/MIN, FW_R_TC, NAV_LOITER_RAD, COM_OF_LOSS_T, MAV_SYS_ID.
- No GUIDED_CHANGE_HEADING/ALTITUDE: UNSUPPORTED.
Internally the modes keep ArduPlane's numbers (GUIDED stands for OFFBOARD, LOITER
for HOLD) so that the world flies both the same way.
"""
from __future__ import annotations

from mavformation.mav.autopilots import PX4_AUTO_SUB, PX4_MAIN, px4_custom_mode, px4_main_sub

from .autopilot import (ACCEPTED, DENIED, GUIDED, LOITER, MANUAL, RTL, TEMP_REJECTED, UNSUPPORTED, Plane,
                        Steering)
from .mavlink import mav

OFFBOARD_MAIN, AUTO_MAIN, MANUAL_MAIN = PX4_MAIN["OFFBOARD"], PX4_MAIN["AUTO"], PX4_MAIN["MANUAL"]
AUTO_LOITER, AUTO_RTL = PX4_AUTO_SUB["LOITER"], PX4_AUTO_SUB["RTL"]
STREAM_GAP_S = 0.5       # a longer gap breaks the setpoint stream (PX4 wants more than 2 Hz)
STREAM_LEAD_S = 1.0      # how long it must have flowed before OFFBOARD is accepted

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

    FIRMWARE = ((1, 15, 0), 0x26AC, 0x0011)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.params["COM_OF_LOSS_T"] = 1.0
        self._stream_since_s: float | None = None
        self._last_setpoint_s = -1e9

    def _setpoint_received(self, t_s: float) -> None:
        if t_s - self._last_setpoint_s > STREAM_GAP_S:
            self._stream_since_s = t_s  # a new stream starts
        self._last_setpoint_s = t_s

    def steering(self, t_s: float, x_m: float, y_m: float) -> Steering:
        if self.mode == GUIDED and t_s - self._last_setpoint_s > self.params["COM_OF_LOSS_T"]:
            # offboard lost: PX4's failsafe, here HOLD where the plane is
            self.notes.append("Offboard lost: HOLD")
            self._set_mode(LOITER, x_m, y_m)
        return super().steering(t_s, x_m, y_m)

    def handle(self, msg, t_s: float, x_m: float, y_m: float, link) -> list:
        if msg.get_type() == "SET_MODE":
            self._set_px4_mode(*px4_main_sub(msg.custom_mode), t_s, x_m, y_m)
            return []
        return super().handle(msg, t_s, x_m, y_m, link)

    def _command(self, command: int, p, t_s, x_m, y_m, link) -> list:
        if command == mav.MAV_CMD_DO_SET_MODE:
            return [link.command_ack_encode(command, self._set_px4_mode(int(p[1]), int(p[2]), t_s, x_m, y_m))]
        if command in (mav.MAV_CMD_GUIDED_CHANGE_HEADING, mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE):
            return [link.command_ack_encode(command, UNSUPPORTED)]
        return super()._command(command, p, t_s, x_m, y_m, link)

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
            if self.mode != GUIDED:
                return self._set_mode(GUIDED, x_m, y_m)
            return ACCEPTED
        return self._set_mode(internal, x_m, y_m)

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
