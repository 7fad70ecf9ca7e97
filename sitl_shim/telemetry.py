"""The streamed telemetry of a fleet, packed straight to payloads (the world's fast path).

:meth:`World._telemetry` builds one plane's pymavlink message, reading each field from the
fleet's arrays as a numpy scalar; that and pymavlink's packing were most of the shim's time at
250 vehicles (docs/speed.md). For the stream, :class:`FleetState` reads the fleet once per
state (one ``tolist`` an array, so the values are Python floats) and the functions here pack
each message's payload with its struct, for :meth:`Endpoint.send_payloads`. The formulas are
``_telemetry``'s, in the same order, on the same float64 values: only the basic arithmetic
(+, -, *, /, %) of float64 is done by numpy on whole arrays, and that is correctly rounded
either way; every transcendental function is called per plane exactly as ``_telemetry`` calls
it. ``tests/test_shim_wire.py`` checks the frames against ``_telemetry``'s, byte for byte.
"""
from __future__ import annotations

import math
from typing import Any

from mavformation.laws.geometry import wrap_pi

from .autopilot import TELEMETRY, WIND, WIND_COV
from .flight import body_rates
from .mavlink import mav
from .wire import Packer

# the six modelled messages, and the wind estimate (its fields in World._wind_fields, encode order = wire order)
PACKERS = {msg_id: Packer(mav.mavlink_map[msg_id]) for msg_id in (*TELEMETRY, WIND, WIND_COV)}
GLOBAL_POSITION_INT = PACKERS[mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT]
ATTITUDE = PACKERS[mav.MAVLINK_MSG_ID_ATTITUDE]
VFR_HUD = PACKERS[mav.MAVLINK_MSG_ID_VFR_HUD]
GPS_RAW_INT = PACKERS[mav.MAVLINK_MSG_ID_GPS_RAW_INT]
SYSTEM_TIME = PACKERS[mav.MAVLINK_MSG_ID_SYSTEM_TIME]


class FleetState:
    """Every plane's telemetry inputs at one state of the world, as lists of Python floats."""

    def __init__(self, world: Any, velocity: tuple) -> None:
        f = world.fleet
        lat, lon = world.frame.to_global(f.x_m, f.y_m)   # arrays: the same arithmetic as per plane
        self.lat, self.lon = lat.tolist(), lon.tolist()
        self.alt_m, self.heading_rad = f.alt_m.tolist(), f.heading_rad.tolist()
        self.ve, self.vn, self.vu = (v.tolist() for v in velocity)
        self.bank_rad, self.pitch_rad = f.bank_rad.tolist(), f.pitch_rad.tolist()
        self.rates = (f.bank_rate_rps.tolist(), f.pitch_rate_rps.tolist(), f.yaw_rate_rps.tolist())
        self.airspeed_mps = f.airspeed_mps.tolist()
        self.throttle, self.throttle_direct = f.throttle.tolist(), f.throttle_direct.tolist()
        self.home_alt_m = world.frame.alt_m


def global_position_int(s: FleetState, k: int, boot_ms: int) -> bytes:
    heading_deg = math.degrees(s.heading_rad[k]) % 360.0
    alt_amsl_mm = int((s.home_alt_m + s.alt_m[k]) * 1000)
    return GLOBAL_POSITION_INT.payload(boot_ms, int(round(s.lat[k] * 1e7)), int(round(s.lon[k] * 1e7)), alt_amsl_mm,
                                       int(s.alt_m[k] * 1000), int(s.vn[k] * 100), int(s.ve[k] * 100),
                                       int(-s.vu[k] * 100), int(heading_deg * 100) % 36000)


def attitude(s: FleetState, k: int, boot_ms: int) -> bytes:
    roll, pitch = s.bank_rad[k], s.pitch_rad[k]
    p, q, r = body_rates(roll, pitch, s.rates[0][k], s.rates[1][k], s.rates[2][k])
    return ATTITUDE.payload(boot_ms, roll, pitch, float(wrap_pi(s.heading_rad[k])), float(p), float(q), float(r))


def vfr_hud(s: FleetState, k: int, trim_throttle_pct: float) -> bytes:
    ve, vn = s.ve[k], s.vn[k]
    heading_deg = math.degrees(s.heading_rad[k]) % 360.0
    throttle = int(100 * (s.throttle[k] if s.throttle_direct[k] else trim_throttle_pct / 100))
    # wire order: the floats first (airspeed, groundspeed, alt, climb), then heading, throttle
    return VFR_HUD.payload(s.airspeed_mps[k], math.hypot(ve, vn), s.home_alt_m + s.alt_m[k], s.vu[k],
                           int(heading_deg), throttle)


def gps_raw_int(s: FleetState, k: int, time_usec: int) -> bytes:
    ve, vn = s.ve[k], s.vn[k]
    cog = int(math.degrees(math.atan2(ve, vn)) % 360 * 100)
    alt_amsl_mm = int((s.home_alt_m + s.alt_m[k]) * 1000)
    # wire order: time, lat, lon, alt, eph, epv, vel, cog, fix type, satellites; extensions all 0
    return GPS_RAW_INT.payload(time_usec, int(round(s.lat[k] * 1e7)), int(round(s.lon[k] * 1e7)), alt_amsl_mm,
                               80, 120, int(math.hypot(ve, vn) * 100), cog, mav.GPS_FIX_TYPE_3D_FIX, 14,
                               0, 0, 0, 0, 0, 0)


def system_time(utc_s: float, boot_ms: int) -> bytes:
    return SYSTEM_TIME.payload(int(utc_s * 1e6), boot_ms)
