"""One vehicle as a ground station knows it: telemetry with ages, params, commands.

Written by the router's I/O thread, read by the control loop: every field is
replaced whole under a lock, and readers take copies. Every timestamp a vehicle
sends is mapped onto the controller's clock through that vehicle's own
:class:`~mavformation.mav.clock.SystemClock`; a report that cannot be true, or is
older than the newest of its kind, is refused there and never replaces a newer one.
Commands wait for their COMMAND_ACK and are retried; "no answer" (None) is kept
apart from a refusal (a MAV_RESULT).
"""
from __future__ import annotations

import math
import threading
import time
from collections import Counter, deque
from typing import Callable, NamedTuple, Sequence

import numpy as np

from . import mav
from .autopilots import ARDUPILOT, LIMITS, Flavour, flavour_of
from .clock import LinkDelay, SystemClock
from .links import GCS_COMPID, GCS_SYSID, MavMessage, Router
from .wire import SET_ATTITUDE_TARGET, payloads

MOTION_T_NAME = "MOTION_T"   # the shim's rover: seconds into the mission's target motion
AUTOPILOT_COMPID = 1   # MAV_COMP_ID_AUTOPILOT1: a camera or gimbal of the same system says nothing of its mode
HDG_UNKNOWN = 65535    # GLOBAL_POSITION_INT.hdg (UINT16_MAX) from a vehicle that does not know its heading
ANSWERS = frozenset({"COMMAND_ACK", "PARAM_VALUE"})   # what command() and read_param() wait for
ANSWER_TIMEOUT_S = 1.0   # wall seconds a command or parameter read waits for its answer before it is sent again (run --answer-timeout)


class Position(NamedTuple):  # a tuple: built 40 times a second a vehicle, 3x cheaper than a frozen dataclass
    """GLOBAL_POSITION_INT, decoded: degrees, metres, m/s (north, east); ``t_s`` on the controller's clock."""
    lat_deg: float
    lon_deg: float
    rel_alt_m: float
    vn_mps: float
    ve_mps: float
    heading_deg: float | None
    t_s: float


class Attitude(NamedTuple):
    """ATTITUDE, decoded; ``t_s`` on the controller's clock."""
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    heading_rate_rps: float   # Euler yaw rate, from the body rates ATTITUDE carries
    t_s: float


def heading_rate_rps(roll_rad: float, pitch_rad: float, q_rps: float, r_rps: float) -> float:
    """psi_dot = (q sin(phi) + r cos(phi)) / cos(theta): ATTITUDE's rates are body rates.

    In a banked turn the body yaw rate r is only psi_dot cos(phi): ArduPlane read
    0.18 rad/s in a 31 deg bank turning at 0.2.
    """
    return (q_rps * math.sin(roll_rad) + r_rps * math.cos(roll_rad)) / max(math.cos(pitch_rad), 1e-3)


def decode_position(msg: MavMessage, t_s: float) -> Position:
    return Position(msg.lat / 1e7, msg.lon / 1e7, msg.relative_alt / 1000.0, msg.vx / 100.0, msg.vy / 100.0,
                    None if msg.hdg == HDG_UNKNOWN else msg.hdg / 100.0, t_s)


REPORT_COLUMNS = ("t_s", "lat_deg", "lon_deg", "ve_mps", "vn_mps", "heading_deg", "rel_alt_m", "airspeed_mps",
                  "heading_rate_rps")


def report_rows(vehicles: Sequence["Vehicle"]) -> np.ndarray:
    """One row a vehicle (:data:`REPORT_COLUMNS`), each kept by its vehicle as its reports arrive:
    the tick takes the fleet's last reports in one copy, where a Python loop over 250 vehicles
    took 0.7 ms of a 2.8 ms tick (docs/speed.md). Not yet heard: NaN (a position with no heading
    has 0)."""
    rows = np.empty((len(vehicles), len(REPORT_COLUMNS)))
    for k, v in enumerate(vehicles):
        with v._mutex:   # the I/O thread writes a row under it: none lost between the copy and the move
            rows[k] = v.row
            v.row = rows[k]   # a view: what the vehicle writes from now on, the fleet's array holds
    return rows


class Vehicle:
    def __init__(self, sysid: int, router: Router, answer_timeout_s: float = ANSWER_TIMEOUT_S):
        self.sysid, self.router = sysid, router   # the mission's id, by which the router knows it
        # what its autopilot is addressed as on its link (target_system): the id, or its sysid
        self.wire_sysid: int = router.wire.get(sysid, sysid) if router is not None else sysid
        self.answer_timeout_s = answer_timeout_s   # a command's or parameter read's wait for its answer, a try
        self.clock = SystemClock()
        self.delay = LinkDelay()
        # the I/O thread takes the plain lock (entered in C); waiters wait on the condition over it
        self._mutex = threading.Lock()
        self._lock = threading.Condition(self._mutex)
        self.heard_wall_s: float | None = None  # when its autopilot was last heard (any message)
        self.heard_s: float | None = None   # the same, on the controller's clock
        self.first_heard_s: float | None = None  # its first word, on the controller's clock
        self.autopilot: int | None = None   # HEARTBEAT.autopilot: which flavour of modes and params
        # ArduPlane or PX4, from the heartbeat; None before one is heard or for another autopilot
        self.flavour: Flavour | None = None
        self._in_control = False   # its last heartbeat's mode is GUIDED or OFFBOARD (read every tick)
        self.mode: int | None = None
        self.armed = False
        self.position: Position | None = None
        self.attitude: Attitude | None = None
        self.airspeed_mps: float | None = None
        self.airspeed_t_s = -math.inf  # when the last airspeed was received (controller's clock)
        self.row = np.full(len(REPORT_COLUMNS), math.nan)   # its last reports as numbers (report_rows)
        # the autopilot's own wind estimate (ArduPilot WIND, PX4 WIND_COV): (received s, east, north) m/s
        self.wind: tuple[float, float, float] | None = None
        self.params: dict[str, float] = {}
        self._acks: dict[int, tuple[int, int]] = {}  # command -> (result, serial)
        self._serial = 0
        self._watching = 0   # threads in wait(): woken by any message, the rest by an answer
        self.statustext: deque[str] = deque(maxlen=50)
        self.kinds_heard: Counter[str] = Counter()  # messages from its autopilot, by type
        self.asks_timesync = False  # it sent TIMESYNC requests of its own (PX4 streams them at 10 Hz)

    # ----- from the I/O thread ---------------------------------------------
    def on_message(self, msg: MavMessage, received_s: float, wall_s: float) -> None:
        """``received_s``: arrival on the controller's clock; ``wall_s``: the same on time.monotonic."""
        if msg.get_srcComponent() != AUTOPILOT_COMPID:
            return
        kind = msg.get_type()
        with self._mutex:
            if kind == "HEARTBEAT" and msg.type == mav.MAV_TYPE_GCS:
                return
            # alive is any word from its autopilot: at 30 % loss three 1 Hz heartbeats in a
            # row go missing now and then, twenty positions a second do not
            self.heard_wall_s, self.heard_s = wall_s, received_s
            if self.first_heard_s is None:
                self.first_heard_s = received_s
            self.kinds_heard[kind] += 1
            if kind == "HEARTBEAT":
                self.autopilot = msg.autopilot
                self.flavour = flavour_of(msg.autopilot)
                self.mode = msg.custom_mode
                self._in_control = self.flavour is not None and self.flavour.in_control(self.mode)
                self.armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            elif kind == "GLOBAL_POSITION_INT":
                t = self.clock.accept(kind, msg.time_boot_ms / 1000.0, received_s)
                if t is None:
                    return
                p = self.position = decode_position(msg, t)
                self.row[:7] = (p.t_s, p.lat_deg, p.lon_deg, p.ve_mps, p.vn_mps, p.heading_deg or 0.0, p.rel_alt_m)
            elif kind == "ATTITUDE":
                t = self.clock.accept(kind, msg.time_boot_ms / 1000.0, received_s)
                if t is None:
                    return
                self.attitude = Attitude(msg.roll, msg.pitch, msg.yaw,
                                         heading_rate_rps(msg.roll, msg.pitch, msg.pitchspeed, msg.yawspeed), t)
                self.row[8] = self.attitude.heading_rate_rps
            elif kind == "VFR_HUD":
                self.airspeed_mps = msg.airspeed
                self.airspeed_t_s = received_s
                self.row[7] = msg.airspeed
            elif kind == "WIND":  # ardupilotmega: the direction it comes from, degrees
                rad = math.radians(msg.direction)
                self.wind = (received_s, -msg.speed * math.sin(rad), -msg.speed * math.cos(rad))
            elif kind == "WIND_COV":  # common: wind_x north, wind_y east (the air moving to)
                self.wind = (received_s, float(msg.wind_y), float(msg.wind_x))
            elif kind == "TIMESYNC":
                self.asks_timesync |= msg.tc1 == 0
                on_timesync(msg, received_s, self.delay, self.clock)
            elif kind == "PARAM_VALUE":
                self.params[msg.param_id] = msg.param_value
            elif kind == "COMMAND_ACK":
                if not for_us(msg):
                    return   # another ground station's answer (forwarded to it by --out)
                self._serial += 1
                self._acks[msg.command] = (msg.result, self._serial)
            elif kind == "STATUSTEXT":
                self.statustext.append(msg.text)
            else:
                return
            if self._watching or kind in ANSWERS:  # a waiter to wake: 250 idle ones cost the GIL
                self._lock.notify_all()

    # ----- from the control side -------------------------------------------

    @property
    def mode_name(self) -> str:
        return (self.flavour or ARDUPILOT).mode_name(self.mode)

    def in_control_mode(self) -> bool:
        """In the mode where it takes our setpoints (GUIDED, OFFBOARD), by its last heartbeat."""
        return self._in_control

    def command(self, command: int, *params: float, retries: int = 3) -> int | None:
        """COMMAND_LONG, resent until ACKed (``retries`` more times, each after ``answer_timeout_s``);
        the result, or None: no answer. A late ACK answers a later try."""
        for attempt in range(retries + 1):
            with self._lock:
                before = self._serial  # an ACK counted after this answers this send
            self.send_command_long(command, attempt, *params)  # confirmation: which try this is
            deadline = time.monotonic() + self.answer_timeout_s
            with self._lock:
                while time.monotonic() < deadline:
                    ack = self._acks.get(command)
                    if ack is not None and ack[1] > before and ack[0] != mav.MAV_RESULT_IN_PROGRESS:
                        return ack[0]
                    self._lock.wait(max(0.0, deadline - time.monotonic()))
        return None

    def set_mode(self, name: str, retries: int = 3) -> int | None:
        """DO_SET_MODE by a neutral name ("CONTROL", "LOITER", "RTL") or the autopilot's own."""
        return self.command(mav.MAV_CMD_DO_SET_MODE, *(self.flavour or ARDUPILOT).set_mode_params(name),
                            retries=retries)

    def read_limits(self, retries: int = 3) -> tuple[dict[str, float], list[str]]:
        """The parameters of :data:`LIMITS` in SI units, by meaning; and the names not readable."""
        flavour = self.flavour or ARDUPILOT
        values, missing = {}, []
        for meaning in LIMITS:
            name, scale = flavour.params[meaning]
            optional = meaning in flavour.optional
            value = self.read_param(name, retries=1 if optional else retries)
            if value is None:
                if not optional:
                    missing.append(name)
            else:
                values[meaning] = value * scale
        return values, missing

    def set_message_rate(self, msg_id: int, hz: float, retries: int = 3) -> int | None:
        return self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz, retries=retries)

    def send_intervals(self, intervals_us: dict[int, float]) -> None:
        """SET_MESSAGE_INTERVAL for each message id (-1 stops it, 0 its default), not waiting for
        the ACKs: they cannot say which message they answer."""
        for msg_id, interval in intervals_us.items():
            self.send_command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval)

    def read_param(self, name: str, retries: int = 3) -> float | None:
        for _ in range(retries + 1):
            self.router.send(self.sysid, lambda enc: enc.param_request_read_encode(
                self.wire_sysid, AUTOPILOT_COMPID, name.encode(), -1))
            deadline = time.monotonic() + self.answer_timeout_s
            with self._lock:
                while time.monotonic() < deadline:
                    if name in self.params:
                        return self.params[name]
                    self._lock.wait(max(0.0, deadline - time.monotonic()))
        return None

    def send_heading(self, heading_deg: float, lateral_accel_mps2: float) -> None:
        """MAV_CMD_GUIDED_CHANGE_HEADING, p1 0: course over ground (HEADING_TYPE; 1 would be the
        nose's heading, which wind makes differ); not waiting for its ACK: it is re-sent."""
        self.send_command_long(mav.MAV_CMD_GUIDED_CHANGE_HEADING, 0, mav.HEADING_TYPE_COURSE_OVER_GROUND,
                               heading_deg, lateral_accel_mps2)

    def send_altitude(self, altitude_m: float) -> None:
        """MAV_CMD_GUIDED_CHANGE_ALTITUDE (relative to home), as COMMAND_INT; not waited for."""
        self.send_command_int(mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE, z=altitude_m)

    def send_command_long(self, command: int, confirmation: int, *params: float) -> None:
        """COMMAND_LONG to its autopilot, params 1..7 (the rest 0); not waiting for an ACK."""
        p = list(params) + [0.0] * (7 - len(params))
        self.router.send(self.sysid, lambda enc: enc.command_long_encode(
            self.wire_sysid, AUTOPILOT_COMPID, command, confirmation, *p))

    def send_command_int(self, frame: int, command: int, *params: float, x: int = 0, y: int = 0,
                         z: float = 0.0) -> None:
        """COMMAND_INT to its autopilot (current and autocontinue 0, params 1..4, the rest 0);
        not waiting for an ACK."""
        p = list(params) + [0.0] * (4 - len(params))
        self.router.send(self.sysid, lambda enc: enc.command_int_encode(
            self.wire_sysid, AUTOPILOT_COMPID, frame, command, 0, 0, *p, x, y, z))

    def wait(self, predicate: Callable[["Vehicle"], bool], timeout_s: float) -> bool:
        """Block until ``predicate(self)`` holds (re-checked on every message), or time out."""
        deadline = time.monotonic() + timeout_s
        with self._lock:
            self._watching += 1
            try:
                while not predicate(self):
                    left = deadline - time.monotonic()
                    if left <= 0:
                        return False
                    self._lock.wait(min(left, 0.2))
            finally:
                self._watching -= 1
        return True


def attitude_target_payloads(sysids: Sequence[int], type_masks: Sequence[int], roll_rad: np.ndarray,
                             pitch_rad: np.ndarray, thrust: np.ndarray, time_ms: int) -> list[bytes]:
    """SET_ATTITUDE_TARGET payloads, one a vehicle, as one array: roll and pitch in the quaternion,
    and thrust; the yaw left to the autopilot (on ArduPlane a yaw in the quaternion would hold
    the rudder for 3 s)."""
    half_roll, half_pitch = np.asarray(roll_rad, dtype=float) / 2, np.asarray(pitch_rad, dtype=float) / 2
    cr, sr, cp, sp = np.cos(half_roll), np.sin(half_roll), np.cos(half_pitch), np.sin(half_pitch)
    return payloads(SET_ATTITUDE_TARGET, len(sysids), time_boot_ms=time_ms & 0xFFFFFFFF,
                    q=np.stack([cr * cp, sr * cp, cr * sp, -sr * sp], axis=-1), thrust=thrust,
                    target_system=sysids, target_component=AUTOPILOT_COMPID, type_mask=type_masks)


def send_attitudes(router: Router, vehicles: Sequence[Vehicle], roll_rad: np.ndarray, pitch_rad: np.ndarray,
                   thrust: np.ndarray, time_ms: int) -> None:
    """SET_ATTITUDE_TARGET to each vehicle, framed in one pass: at 250 vehicles a message object
    each was most of a tick (docs/speed.md)."""
    masks = [(v.flavour or ARDUPILOT).attitude_type_mask for v in vehicles]
    rows = attitude_target_payloads([v.wire_sysid for v in vehicles], masks, roll_rad, pitch_rad, thrust, time_ms)
    router.send_payloads(SET_ATTITUDE_TARGET, zip([v.sysid for v in vehicles], rows))


def for_us(ack: MavMessage) -> bool:
    """A COMMAND_ACK addressed to this ground station (or to nobody in particular: an older
    autopilot leaves the target 0), not to another one on the same vehicle."""
    return (getattr(ack, "target_system", 0) in (0, GCS_SYSID)
            and getattr(ack, "target_component", 0) in (0, GCS_COMPID))


def send_timesync(router: Router, sysid: int, now_s: float) -> None:
    """A TIMESYNC request stamped with our clock: its echo measures the round trip."""
    router.send(sysid, lambda enc: enc.timesync_encode(0, int(now_s * 1e9)))


def on_timesync(msg: MavMessage, received_s: float, delay: LinkDelay, clock: SystemClock) -> None:
    """An answer to our TIMESYNC (tc1 set; PX4 also asks us, with tc1 0: not an answer)."""
    if msg.tc1 != 0:
        delay.on_reply(msg.ts1 / 1e9, received_s)
        clock.latency_s = delay.one_way_s


class TargetFeed:
    """Reported target positions on the controller's clock, queued for the control loop's estimator.

    Only reports newer than the newest one so far are queued: a reordered or replayed
    report never moves the estimate back in time.
    """

    def __init__(self, sysid: int):
        self.sysid = sysid
        self.clock = SystemClock()
        self.delay = LinkDelay()
        self._queue: deque[Position] = deque(maxlen=1000)
        self._lock = threading.Lock()
        self.reports = 0
        self.heard_wall_s: float | None = None
        self.last_report_s: float | None = None   # controller time of the newest report
        self._motion: tuple[float, float] | None = None  # (seconds into its motion, controller time)

    def on_message(self, msg: MavMessage, received_s: float, wall_s: float) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.heard_wall_s = wall_s
        elif kind == "NAMED_VALUE_FLOAT" and msg.name == MOTION_T_NAME:
            self._motion = (float(msg.value), received_s)
        elif kind == "TIMESYNC":
            on_timesync(msg, received_s, self.delay, self.clock)
        if kind != "GLOBAL_POSITION_INT":
            return
        t = self.clock.accept(kind, msg.time_boot_ms / 1000.0, received_s)
        if t is None:
            return
        with self._lock:
            self._queue.append(decode_position(msg, t))
            self.reports += 1
            self.last_report_s = t
            self.heard_wall_s = wall_s

    def motion_t_at(self, now_s: float) -> float | None:
        """How far into the mission's target motion the target is now, if it says (the shim's
        rover does, as NAMED_VALUE_FLOAT "MOTION_T"; a real target does not: None)."""
        if self._motion is None:
            return None
        value, at_s = self._motion
        return value + (now_s - at_s)

    def drain(self) -> list[Position]:
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
        return out
