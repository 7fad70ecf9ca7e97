"""One vehicle as a ground station knows it: telemetry with ages, params, commands.

Written by the router's I/O thread, read by the control loop: every field is
replaced whole under a lock, and readers take copies. Commands wait for their
COMMAND_ACK and are retried; parameters are read with PARAM_REQUEST_READ.
"""
from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass

from . import mav
from .autopilots import ARDUPILOT, LIMITS, Flavour, flavour_of
from .links import Router


@dataclass(frozen=True)
class Position:
    """GLOBAL_POSITION_INT, decoded: degrees, metres, m/s (north, east), time of boot."""
    lat_deg: float
    lon_deg: float
    rel_alt_m: float
    vn_mps: float
    ve_mps: float
    heading_deg: float | None
    boot_s: float        # the vehicle's clock (simulated time on the shim)
    wall_s: float        # when we received it (time.monotonic)


@dataclass(frozen=True)
class Attitude:
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    yawspeed_rps: float
    boot_s: float


class Vehicle:
    def __init__(self, sysid: int, router: Router):
        self.sysid, self.router = sysid, router
        self._lock = threading.Condition()
        self.heartbeat_wall_s: float | None = None
        self.autopilot: int | None = None   # HEARTBEAT.autopilot: which flavour of modes and params
        self.mode: int | None = None
        self.armed = False
        self.position: Position | None = None
        self.attitude: Attitude | None = None
        self.airspeed_mps: float | None = None
        self.params: dict[str, float] = {}
        self._acks: dict[int, tuple[int, int]] = {}  # command -> (result, serial)
        self._serial = 0
        self.statustext: deque[str] = deque(maxlen=50)

    # ----- from the I/O thread ---------------------------------------------
    def on_message(self, msg) -> None:
        kind = msg.get_type()
        now = time.monotonic()
        with self._lock:
            if kind == "HEARTBEAT":
                if msg.type == mav.MAV_TYPE_GCS:
                    return
                self.heartbeat_wall_s = now
                self.autopilot = msg.autopilot
                self.mode = msg.custom_mode
                self.armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            elif kind == "GLOBAL_POSITION_INT":
                self.position = decode_position(msg, now)
            elif kind == "ATTITUDE":
                self.attitude = Attitude(msg.roll, msg.pitch, msg.yaw, msg.yawspeed, msg.time_boot_ms / 1000.0)
            elif kind == "VFR_HUD":
                self.airspeed_mps = msg.airspeed
            elif kind == "PARAM_VALUE":
                self.params[msg.param_id] = msg.param_value
            elif kind == "COMMAND_ACK":
                self._serial += 1
                self._acks[msg.command] = (msg.result, self._serial)
            elif kind == "STATUSTEXT":
                self.statustext.append(msg.text)
            else:
                return
            self._lock.notify_all()

    # ----- from the control side -------------------------------------------
    @property
    def flavour(self) -> Flavour | None:
        """ArduPlane or PX4, from the heartbeat; None before one is heard or for another autopilot."""
        return None if self.autopilot is None else flavour_of(self.autopilot)

    @property
    def mode_name(self) -> str:
        return (self.flavour or ARDUPILOT).mode_name(self.mode)

    def in_control_mode(self) -> bool:
        """In the mode where it takes our setpoints (GUIDED, OFFBOARD)."""
        return self.flavour is not None and self.flavour.in_control(self.mode)

    def heard_within(self, seconds: float) -> bool:
        return self.heartbeat_wall_s is not None and time.monotonic() - self.heartbeat_wall_s <= seconds

    def command(self, command: int, *params: float, retries: int = 3, timeout_s: float = 1.0) -> int | None:
        """COMMAND_LONG, resent until ACKed (``retries`` more times); the result, or None."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(retries + 1):
            with self._lock:
                before = self._serial  # an ACK counted after this answers this send
            self.router.send(self.sysid, lambda enc, n=attempt: enc.command_long_encode(self.sysid, 1, command, n, *p))
            deadline = time.monotonic() + timeout_s
            with self._lock:
                while time.monotonic() < deadline:
                    ack = self._acks.get(command)
                    if ack is not None and ack[1] > before:
                        return ack[0]
                    self._lock.wait(max(0.0, deadline - time.monotonic()))
        return None

    def set_mode(self, name: str, retries: int = 3) -> int | None:
        """DO_SET_MODE by a neutral name ("CONTROL", "LOITER", "RTL") or the autopilot's own."""
        return self.command(mav.MAV_CMD_DO_SET_MODE, *(self.flavour or ARDUPILOT).set_mode_params(name),
                            retries=retries)

    def read_limits(self) -> tuple[dict[str, float], list[str]]:
        """The parameters of :data:`LIMITS` in SI units, by meaning; and the names not readable."""
        flavour = self.flavour or ARDUPILOT
        values, missing = {}, []
        for meaning in LIMITS:
            name, scale = flavour.params[meaning]
            optional = meaning in flavour.optional
            value = self.read_param(name, retries=1 if optional else 3)
            if value is None:
                if not optional:
                    missing.append(name)
            else:
                values[meaning] = value * scale
        return values, missing

    def set_message_rate(self, msg_id: int, hz: float) -> int | None:
        return self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    def read_param(self, name: str, timeout_s: float = 1.0, retries: int = 3) -> float | None:
        for _ in range(retries + 1):
            self.router.send(self.sysid, lambda enc: enc.param_request_read_encode(self.sysid, 1, name.encode(), -1))
            deadline = time.monotonic() + timeout_s
            with self._lock:
                while time.monotonic() < deadline:
                    if name in self.params:
                        return self.params[name]
                    self._lock.wait(max(0.0, deadline - time.monotonic()))
        return None

    def send_attitude(self, roll_rad: float, pitch_rad: float, thrust: float, boot_ms: int) -> None:
        """SET_ATTITUDE_TARGET: roll and pitch in the quaternion (ArduPlane obeys both), thrust."""
        cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
        cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
        q = [cr * cp, sr * cp, cr * sp, -sr * sp]
        mask = (mav.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE | mav.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                | mav.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)
        self.router.send(self.sysid, lambda enc: enc.set_attitude_target_encode(
            boot_ms, self.sysid, 1, mask, q, 0.0, 0.0, 0.0, thrust))

    def send_heading(self, heading_deg: float, lateral_accel_mps2: float) -> None:
        """MAV_CMD_GUIDED_CHANGE_HEADING (course over ground), not waiting for its ACK: it is re-sent."""
        self.router.send(self.sysid, lambda enc: enc.command_long_encode(
            self.sysid, 1, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 1, heading_deg, lateral_accel_mps2, 0, 0, 0, 0))

    def wait(self, predicate, timeout_s: float) -> bool:
        """Block until ``predicate(self)`` holds (re-checked on every message), or time out."""
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while not predicate(self):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._lock.wait(min(left, 0.2))
        return True


def decode_position(msg, wall_s: float) -> Position:
    return Position(msg.lat / 1e7, msg.lon / 1e7, msg.relative_alt / 1000.0, msg.vx / 100.0, msg.vy / 100.0,
                    None if msg.hdg == 65535 else msg.hdg / 100.0, msg.time_boot_ms / 1000.0, wall_s)


class TargetFeed:
    """Reported target positions, queued for the control loop's estimator."""

    def __init__(self, sysid: int):
        self.sysid = sysid
        self._queue: deque[Position] = deque(maxlen=1000)
        self._lock = threading.Lock()
        self.reports = 0

    def on_message(self, msg) -> None:
        if msg.get_type() == "GLOBAL_POSITION_INT":
            with self._lock:
                self._queue.append(decode_position(msg, time.monotonic()))
                self.reports += 1

    def drain(self) -> list[Position]:
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
        return out

