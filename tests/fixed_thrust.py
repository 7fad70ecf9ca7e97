"""Fly one real autopilot at a fixed thrust in its control mode and read the airspeed it settles at.

A test-side probe, not the controller: SET_ATTITUDE_TARGET with a bank, a pitch that holds the
height it started at, and a fixed thrust, each setting for a span of vehicle time; the mean
VFR_HUD airspeed of the span's last seconds is what that thrust holds. Used to check the shim's
longitudinal model against ArduPlane SITL's `plane` (tests/test_real_sitl.py).
"""
from __future__ import annotations

import math
import os
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

mav = mavutil.mavlink
GUIDED = 15
LOITER = 12
HEIGHT_KP, CLIMB_KD, PITCH_LIMIT = 0.01, 0.05, 0.3   # rad per m, rad per m/s, rad
SEND_PERIOD_S = 0.1                                  # vehicle seconds between setpoints
IGNORE_RATES = 0b00000111                            # roll, pitch, yaw rates ignored: the quaternion and thrust flown


def quaternion(roll_rad: float, pitch_rad: float) -> list[float]:
    cr, sr, cp, sp = math.cos(roll_rad / 2), math.sin(roll_rad / 2), math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    return [cr * cp, sr * cp, cr * sp, -sr * sp]


class FixedThrust:
    """One vehicle on ``conn``, in GUIDED, held level by pitch; ``speedup``: the SITL's."""

    def __init__(self, conn: str, sysid: int, speedup: float):
        self.link = mavutil.mavlink_connection(conn, source_system=255, source_component=190)
        self.link.wait_heartbeat(timeout=30)
        self.sysid, self.speedup, self.last = sysid, speedup, {}
        for msg_id, hz in ((mav.MAVLINK_MSG_ID_VFR_HUD, 10), (mav.MAVLINK_MSG_ID_ATTITUDE, 10),
                           (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 5)):
            self.link.mav.command_long_send(sysid, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / hz,
                                            0, 0, 0, 0, 0)
        self._read(1.0)
        self.height_m = self.last["GLOBAL_POSITION_INT"].relative_alt / 1000.0
        self.set_mode(GUIDED)

    def param(self, name: str, wall_s: float = 10.0) -> float:
        end = time.monotonic() + wall_s
        while time.monotonic() < end:
            self.link.mav.param_request_read_send(self.sysid, 1, name.encode(), -1)
            msg = self.link.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            if msg is not None and msg.param_id == name:
                return float(msg.param_value)
        raise TimeoutError(f"no PARAM_VALUE for {name}")

    def set_mode(self, mode: int) -> None:
        self.link.mav.command_long_send(self.sysid, 1, mav.MAV_CMD_DO_SET_MODE, 0,
                                        mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode, 0, 0, 0, 0, 0)

    def _read(self, wall_s: float) -> list[tuple[float, float]]:
        """Messages for ``wall_s``; (vehicle seconds, airspeed) of each VFR_HUD."""
        out, end = [], time.monotonic() + wall_s
        while time.monotonic() < end:
            msg = self.link.recv_match(blocking=True, timeout=0.02)
            if msg is None or msg.get_srcSystem() != self.sysid:
                continue
            self.last[msg.get_type()] = msg
            if msg.get_type() == "VFR_HUD" and "ATTITUDE" in self.last:
                out.append((self.last["ATTITUDE"].time_boot_ms / 1000.0, float(msg.airspeed)))
        return out

    def settle(self, thrust: float, bank_deg: float, span_s: float, tail_s: float) -> float:
        """Fly ``thrust`` at ``bank_deg`` for ``span_s`` vehicle seconds; the mean airspeed of the last ``tail_s``."""
        rows: list[tuple[float, float]] = []
        start = None
        while start is None or rows[-1][0] - start < span_s:
            gpi, hud = self.last.get("GLOBAL_POSITION_INT"), self.last.get("VFR_HUD")
            height = gpi.relative_alt / 1000.0 if gpi else self.height_m
            climb = hud.climb if hud else 0.0
            pitch = max(-PITCH_LIMIT, min(PITCH_LIMIT, HEIGHT_KP * (self.height_m - height) - CLIMB_KD * climb))
            self.link.mav.set_attitude_target_send(0, self.sysid, 1, IGNORE_RATES,
                                                   quaternion(math.radians(bank_deg), pitch), 0, 0, 0, thrust)
            rows += self._read(SEND_PERIOD_S / self.speedup)
            if rows and start is None:
                start = rows[0][0]
        tail = [v for t, v in rows if t >= rows[-1][0] - tail_s]
        return sum(tail) / len(tail)

    def close(self) -> None:
        self.set_mode(LOITER)
        self.link.close()
