"""What differs between ArduPlane and PX4 on the wire: mode numbers and parameter names.

A vehicle's flavour is read from its HEARTBEAT (``autopilot``). Everything above
the link layer speaks in neutral terms: the mode that takes setpoints
(``"CONTROL"``: GUIDED on ArduPlane, OFFBOARD on PX4), ``"LOITER"`` and ``"RTL"``,
and parameters by what they mean (:data:`LIMITS`), in SI units.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from pymavlink import mavutil

from . import mav

AutopilotName = Literal["ardupilot", "px4"]   # the flavours flown (Flavour.name)

# ArduPlane's custom_mode numbers, from pymavlink's table of them (mode_mapping_apm is
# ArduPlane's: MANUAL 0 ... GUIDED 15), not a copy of our own
ARDUPILOT_MODES: dict[str, int] = {name: number for number, name in sorted(mavutil.mode_mapping_apm.items())}

# PX4: custom_mode = main_mode << 16 | sub_mode << 24 (px4_custom_mode.h); the numbers are
# pymavlink's PX4_CUSTOM_* constants, and its px4_map names the modes QGroundControl shows
PX4_MAIN = {name: getattr(mavutil, f"PX4_CUSTOM_MAIN_MODE_{name}")
            for name in ("MANUAL", "ALTCTL", "POSCTL", "AUTO", "ACRO", "OFFBOARD", "STABILIZED")}
PX4_AUTO_SUB = {name: getattr(mavutil, f"PX4_CUSTOM_SUB_MODE_AUTO_{name}")
                for name in ("READY", "TAKEOFF", "LOITER", "MISSION", "RTL", "LAND")}

# what the controller needs to know of a vehicle, by meaning
LIMITS = ("roll_limit_deg", "airspeed_min_mps", "airspeed_max_mps", "trim_throttle",
          "pitch_max_deg", "pitch_min_deg", "roll_time_constant_s", "trim_airspeed_mps")


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def px4_main_sub(custom_mode: int) -> tuple[int, int]:
    """PX4's (main mode, sub mode) of a custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


@dataclass(frozen=True)
class Flavour:
    name: AutopilotName
    control_mode: str                 # the mode in which the vehicle takes our setpoints
    modes: dict[str, int]             # neutral or native name -> custom_mode
    params: dict[str, tuple[str, float]]  # meaning -> (parameter name, scale to SI)
    optional: frozenset[str]          # meanings a vehicle may lack (a default is taken)
    streams_before_control: bool      # setpoints must flow before the mode is entered (PX4)
    # SET_ATTITUDE_TARGET.type_mask for roll, pitch and thrust from us, and nothing else:
    # ArduPlane takes an axis from the quaternion unless ATTITUDE_IGNORE *and* that axis's
    # rate bit are set (GCS_MAVLINK_Plane::handle_set_attitude_target), and sends the yaw
    # straight to the rudder; PX4 drops the whole quaternion on ATTITUDE_IGNORE.
    attitude_type_mask: int = 0

    def custom_mode(self, name: str) -> int:
        if name == "CONTROL":
            name = self.control_mode
        if name not in self.modes:
            raise ValueError(f"{self.name} has no mode {name!r}; known: {', '.join(sorted(self.modes))}")
        return self.modes[name]

    def set_mode_params(self, name: str) -> tuple[float, float, float]:
        """MAV_CMD_DO_SET_MODE param1..3 for a mode: ArduPilot takes its custom_mode whole."""
        return (mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, self.custom_mode(name), 0)

    def mode_name(self, custom_mode: int | None) -> str:
        if custom_mode is None:
            return "?"
        names = [n for n, m in self.modes.items() if m == custom_mode]
        return names[0] if names else str(custom_mode)

    def in_control(self, custom_mode: int | None) -> bool:
        return custom_mode == self.custom_mode("CONTROL")


ARDUPILOT = Flavour(
    "ardupilot", "GUIDED", dict(ARDUPILOT_MODES),
    {"roll_limit_deg": ("ROLL_LIMIT_DEG", 1.0), "airspeed_min_mps": ("AIRSPEED_MIN", 1.0),
     "airspeed_max_mps": ("AIRSPEED_MAX", 1.0), "trim_throttle": ("TRIM_THROTTLE", 0.01),
     "pitch_max_deg": ("PTCH_LIM_MAX_DEG", 1.0), "pitch_min_deg": ("PTCH_LIM_MIN_DEG", 1.0),
     "roll_time_constant_s": ("RLL2SRV_TCONST", 1.0),
     "trim_airspeed_mps": ("AIRSPEED_CRUISE", 1.0)},  # TRIM_ARSPD_CM before 4.5: then the mission's airspeed
    frozenset({"roll_time_constant_s", "trim_airspeed_mps"}), False,
    mav.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE | mav.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)

@dataclass(frozen=True)
class Px4Flavour(Flavour):
    def set_mode_params(self, name: str) -> tuple[float, float, float]:
        """PX4 takes its main and sub mode apart (param2, param3)."""
        return (mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *px4_main_sub(self.custom_mode(name)))


PX4 = Px4Flavour(
    "px4", "OFFBOARD",
    {"HOLD": px4_custom_mode(PX4_MAIN["AUTO"], PX4_AUTO_SUB["LOITER"]),  # first: AUTO.LOITER is shown as HOLD
     **{name: px4_custom_mode(main, sub) for name, (_base, main, sub) in mavutil.px4_map.items()}},
    {"roll_limit_deg": ("FW_R_LIM", 1.0), "airspeed_min_mps": ("FW_AIRSPD_MIN", 1.0),
     "airspeed_max_mps": ("FW_AIRSPD_MAX", 1.0), "trim_throttle": ("FW_THR_TRIM", 1.0),
     "pitch_max_deg": ("FW_P_LIM_MAX", 1.0), "pitch_min_deg": ("FW_P_LIM_MIN", 1.0),
     "roll_time_constant_s": ("FW_R_TC", 1.0), "trim_airspeed_mps": ("FW_AIRSPD_TRIM", 1.0)},
    frozenset({"roll_time_constant_s", "trim_airspeed_mps"}), True,
    mav.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE | mav.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | mav.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)


def flavour_of(autopilot: int) -> Flavour | None:
    """The flavour for a HEARTBEAT's ``autopilot`` field; None for one we do not fly."""
    if autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ARDUPILOT
    if autopilot == mav.MAV_AUTOPILOT_PX4:
        return PX4
    return None
