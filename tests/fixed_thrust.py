"""Fly one real ArduPlane at a fixed thrust in GUIDED and read the airspeed it settles at.

A test-side probe, not the controller: SET_ATTITUDE_TARGET with a bank, a pitch that holds the
height it started at, and a fixed thrust, each setting for a span of vehicle time; the mean
VFR_HUD airspeed of the span's last seconds is what that thrust holds. Used to check the shim's
longitudinal model against ArduPlane SITL's `plane` (tests/test_real_sitl.py). The conversation
(our heartbeat, the vehicle's messages, modes confirmed by its HEARTBEAT) is the take-off
launcher's own ``TakeoffLink``.
"""
from __future__ import annotations

import math
import time

from mavformation.mav.autopilots import ARDUPILOT_MODES
from mavformation.mav.vehicle import AUTOPILOT_COMPID
from mavformation.realsitl.arduplane import TakeoffLink, mavlink  # it sets MAVLINK20 before pymavlink loads

HEIGHT_KP, CLIMB_KD, PITCH_LIMIT = 0.01, 0.05, 0.3   # rad per m, rad per m/s, rad
SEND_PERIOD_S = 0.1                                  # vehicle seconds between setpoints
IGNORE_RATES = 0b00000111                            # roll, pitch, yaw rates ignored: the quaternion and thrust flown
ANSWER_S = 30.0                                      # wall seconds for a mode, a parameter, the first messages


def quaternion(roll_rad: float, pitch_rad: float) -> list[float]:
    cr, sr, cp, sp = math.cos(roll_rad / 2), math.sin(roll_rad / 2), math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    return [cr * cp, sr * cp, cr * sp, -sr * sp]


class FixedThrust:
    """One vehicle on ``conn``, in GUIDED, held level by pitch; ``speedup``: the SITL's."""

    def __init__(self, conn: str, sysid: int, speedup: float):
        self.link = TakeoffLink(conn, sysid, time.monotonic() + ANSWER_S, ANSWER_S)
        self.speedup, self.last = speedup, {}
        self.link.wait_heartbeat()
        for msg_id, hz in ((mavlink.MAVLINK_MSG_ID_VFR_HUD, 10), (mavlink.MAVLINK_MSG_ID_ATTITUDE, 10),
                           (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 5)):
            self.link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
        self.link.wait_position()
        self.height_m = self.link.position.relative_alt / 1000.0
        self._set_mode("GUIDED")

    def _set_mode(self, name: str) -> None:
        self.link.deadline = time.monotonic() + ANSWER_S
        self.link.set_mode(ARDUPILOT_MODES[name])

    def param(self, name: str) -> float:
        self.link.deadline = time.monotonic() + ANSWER_S
        sent_s = -math.inf
        while not self.link.expired():
            if time.monotonic() - sent_s > 1.0:
                self.link.conn.mav.param_request_read_send(self.link.sysid, AUTOPILOT_COMPID, name.encode(), -1)
                sent_s = time.monotonic()
            msg = self.link.poll()
            if msg is not None and msg.get_type() == "PARAM_VALUE" and msg.param_id == name:
                return float(msg.param_value)
        raise self.link.fail(f"no PARAM_VALUE for {name}")

    def _read(self, wall_s: float) -> list[tuple[float, float]]:
        """Messages for ``wall_s``; (vehicle seconds, airspeed) of each VFR_HUD."""
        out, end = [], time.monotonic() + wall_s
        while time.monotonic() < end:
            msg = self.link.poll(0.02)
            if msg is None:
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
            gpi, hud = self.link.position, self.last.get("VFR_HUD")
            climb = hud.climb if hud else 0.0
            pitch = max(-PITCH_LIMIT, min(PITCH_LIMIT, HEIGHT_KP * (self.height_m - gpi.relative_alt / 1000.0)
                                          - CLIMB_KD * climb))
            self.link.conn.mav.set_attitude_target_send(0, self.link.sysid, AUTOPILOT_COMPID, IGNORE_RATES,
                                                        quaternion(math.radians(bank_deg), pitch), 0, 0, 0, thrust)
            rows += self._read(SEND_PERIOD_S / self.speedup)
            if rows and start is None:
                start = rows[0][0]
        tail = [v for t, v in rows if t >= rows[-1][0] - tail_s]
        return sum(tail) / len(tail)

    def close(self) -> None:
        self._set_mode("LOITER")
        self.link.close()
