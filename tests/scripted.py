"""A scripted lock-step world for the controller's decisions: a few ArduPlane-like systems
on real UDP sockets, speaking real MAVLink bytes, each told when to fall silent, stop
reporting its position or refuse a mode. Time moves only on the controller's ``STEP T``
(as ``sitl_shim --lockstep``), so a test says exactly how old every message is.

It owns its constants (ArduPlane's mode numbers, from its mode.h) rather than reading
the controller's tables: a wrong number there would be copied here otherwise.
"""
from __future__ import annotations

import math
import selectors
import socket
import threading
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mav

MANUAL, GUIDED, LOITER = 0, 15, 12  # ArduPlane's Mode::Number
HEARTBEAT_PERIOD_S, POSITION_PERIOD_S = 1.0, 0.25
HOME_LAT, HOME_LON = -35.363261, 149.165230


@dataclass
class Scripted:
    """One system: what it sends, until when, and how it answers mode changes."""
    sysid: int
    mode: int = LOITER
    silent_from_s: float = math.inf       # nothing at all from here on
    positions_until_s: float = math.inf   # heartbeats go on, positions stop
    refuse_modes: set[int] = field(default_factory=set)  # DO_SET_MODE to these is DENIED
    unanswered: float = 0                 # the first this many commands get no ACK (lost on the way)
    commands: list[tuple[int, tuple[float, ...]]] = field(default_factory=list)  # (command, params) received
    command_times: list[float] = field(default_factory=list)  # time.monotonic() of each, as received
    received: list[str] = field(default_factory=list)  # every message type addressed to it, in order

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.peer: tuple[str, int] | None = None
        self.enc = mav.MAVLink(None, srcSystem=self.sysid, srcComponent=1)
        self.enc.robust_parsing = True
        self.next_heartbeat_s = 0.0
        self.next_position_s = 0.0

    @property
    def link(self) -> str:
        return f"udpout:127.0.0.1:{self.sock.getsockname()[1]}"

    def send(self, msg: mav.MAVLink_message) -> None:
        if self.peer is not None:
            self.sock.sendto(msg.pack(self.enc), self.peer)

    def heartbeat(self) -> mav.MAVLink_message:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED
        return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                             self.mode, mav.MAV_STATE_ACTIVE, 3)

    def position(self, t_s: float) -> mav.MAVLink_message:
        north_m = 100.0 * self.sysid   # where it is matters not here: only when it said so
        lat = HOME_LAT + north_m / 111_320.0
        return mav.MAVLink_global_position_int_message(int(t_s * 1000), int(lat * 1e7), int(HOME_LON * 1e7),
                                                       120_000, 120_000, 2000, 0, 0, 9000)

    def advance(self, until_s: float) -> None:
        """Send what falls due up to ``until_s``, each stamped with its own time."""
        while min(self.next_heartbeat_s, self.next_position_s) <= until_s + 1e-9:
            if self.next_heartbeat_s <= self.next_position_s:
                t, self.next_heartbeat_s = self.next_heartbeat_s, self.next_heartbeat_s + HEARTBEAT_PERIOD_S
                if t < self.silent_from_s:
                    self.send(self.heartbeat())
            else:
                t, self.next_position_s = self.next_position_s, self.next_position_s + POSITION_PERIOD_S
                if t < min(self.silent_from_s, self.positions_until_s):
                    self.send(self.position(t))

    def receive(self) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except BlockingIOError:
                return
            self.peer = self.peer or addr
            for msg in self.enc.parse_buffer(data) or []:
                if getattr(msg, "target_system", None) == self.sysid:
                    self.received.append(msg.get_type())
                if msg.get_type() == "COMMAND_LONG" and msg.target_system == self.sysid:
                    self.answer(msg)

    def answer(self, msg: mav.MAVLink_message) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self.commands.append((msg.command, params))
        self.command_times.append(time.monotonic())
        if len(self.commands) <= self.unanswered:
            return
        result = mav.MAV_RESULT_ACCEPTED
        if msg.command == mav.MAV_CMD_DO_SET_MODE:
            wanted = int(msg.param2)
            if wanted in self.refuse_modes:
                result = mav.MAV_RESULT_DENIED
            else:
                self.mode = wanted
        self.send(mav.MAVLink_command_ack_message(msg.command, result, 0, 0, 255, 0))


class ScriptedWorld:
    """The systems, and a STEP port answering ``AT T`` once each has sent what is due by T."""

    def __init__(self, systems: list[Scripted]):
        self.systems = {s.sysid: s for s in systems}
        self.control = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.control.bind(("127.0.0.1", 0))
        self.control.setblocking(False)
        self.t_s = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    @property
    def step_address(self) -> tuple[str, int]:
        return self.control.getsockname()

    def links(self) -> dict[int, str]:
        return {sysid: s.link for sysid, s in self.systems.items()}

    def _serve(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.control, selectors.EVENT_READ, None)
        for s in self.systems.values():
            sel.register(s.sock, selectors.EVENT_READ, s)
        while not self._stop.is_set():
            for key, _ in sel.select(0.1):
                if key.data is not None:
                    key.data.receive()
                    continue
                data, addr = self.control.recvfrom(64)
                words = data.split()
                if len(words) == 2 and words[0] == b"STEP":
                    for s in self.systems.values():   # the commands sent before the step first
                        s.receive()
                    self.t_s = max(self.t_s, float(words[1]))
                    for s in self.systems.values():
                        s.advance(self.t_s)
                    self.control.sendto(b"AT %.9f" % self.t_s, addr)
        sel.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for s in self.systems.values():
            s.sock.close()
        self.control.close()
