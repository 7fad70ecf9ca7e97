"""One UDP endpoint per MAVLink system on 127.0.0.1, one loop for them all.

An endpoint answers every peer it has heard from (as ArduPilot's udpin does),
with one parser per remote address so that two clients never share parser
state, signs what it sends when a key is set and refuses what is unsigned or
badly signed. Everything runs in one thread: a selector over the sockets and a
fixed-step simulation clock that runs ``speedup`` times faster than the wall.
"""
from __future__ import annotations

import heapq
import itertools
import random
import selectors
import socket
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from .mavlink import datagrams, is_signed, mav
from .wire import Packer, frame, frames, read_one

PEER_TIMEOUT_S = 10.0       # wall seconds: a peer not heard for this long gets no telemetry
MAX_DATAGRAMS_PER_WAKE = 200  # a flood cannot starve the simulation clock


@dataclass
class Counters:
    datagrams: int = 0
    messages: int = 0
    bad_data: int = 0        # garbage, truncated frames, CRC failures
    other_sysid: int = 0     # addressed to another system: ignored
    unsigned: int = 0        # refused: signing is on
    bad_signature: int = 0   # refused: wrong key or replayed
    sent: int = 0


@dataclass
class Impairment:
    """A radio emulated in simulated time: each message, either way, is lost with
    probability ``loss`` or arrives ``latency_s`` of simulated time late. In simulated
    time, not wall time, so a lock-step run through it stays deterministic."""
    loss: float
    latency_s: float
    rng: random.Random = field(default_factory=random.Random)

    def lost(self) -> bool:
        return self.loss > 0 and self.rng.random() < self.loss


@dataclass
class Peer:
    parser: Any  # a pymavlink MAVLink decoder (pymavlink has no type hints)
    last_heard_s: float
    errors_seen: int = 0


class Endpoint:
    """A MAVLink system's socket: decode per peer, encode with the system's ids."""

    def __init__(self, sysid: int, compid: int, port: int, key: bytes | None = None, name: int | None = None):
        self.sysid, self.compid, self.key = sysid, compid, key
        self.name = sysid if name is None else name   # the mission's id for it (its sysid unless it gives one)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.link = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)  # encoder
        if key:
            self.link.signing.secret_key = key
            self.link.signing.sign_outgoing = True
            self.link.signing.link_id = 0
            self.link.signing.timestamp = _signing_timestamp()
        self.peers: dict[tuple, Peer] = {}
        self.counters = Counters()
        self.muted = False  # a simulated radio loss: nothing sent, nothing delivered
        self.new_peer = False
        self.impair: Impairment | None = None
        self.sim_t_s = 0.0    # the world's time, for the impairment's delays
        self._outbox: list = []   # (due s, n, packet) held by the impairment's latency
        self._inbox: list = []    # (due s, n, message) likewise, towards the autopilot
        self._order = itertools.count()

    @property
    def connection_string(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def _parser(self, addr) -> Peer:
        peer = self.peers.get(addr)
        if peer is None:
            parser = mav.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
            parser.robust_parsing = True  # garbage becomes bad_data, not an exception
            if self.key:
                parser.signing.secret_key = self.key
            peer = self.peers[addr] = Peer(parser, time.monotonic())
            self.new_peer = True   # lock-step: a frozen world greets it (see World.run_lockstep)
        return peer

    def receive(self) -> list:
        """Drain the socket (bounded); returns decoded messages for this system."""
        out: list[Any] = []
        for data, addr in datagrams(self.sock, MAX_DATAGRAMS_PER_WAKE):
            self.counters.datagrams += 1
            peer = self._parser(addr)
            peer.last_heard_s = time.monotonic()
            fast = None if self.key or peer.parser.buf_len() else read_one(data)  # a setpoint, most often
            if fast is not None:
                self._take(fast, out)
                continue
            try:
                msgs = peer.parser.parse_buffer(data) or []
            except mav.MAVError:
                # with a key, pymavlink refuses the frame; tell unsigned from badly signed
                if is_signed(data):
                    self.counters.bad_signature += 1
                else:
                    self.counters.unsigned += 1
                peer.parser.buf = bytearray()  # resynchronise on the next datagram
                peer.parser.buf_index = 0
                continue
            errors = peer.parser.total_receive_errors
            if errors > peer.errors_seen:
                self.counters.bad_data += errors - peer.errors_seen
                peer.errors_seen = errors
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    # robust parsing hands refused frames back: tell signing refusals apart
                    if "signature" in str(getattr(msg, "reason", "")).lower():
                        self.counters.bad_data -= 1  # counted above as a receive error
                        if is_signed(bytes(getattr(msg, "data", b""))):
                            self.counters.bad_signature += 1
                        else:
                            self.counters.unsigned += 1
                    continue
                self._take(msg, out)
        return out

    def _take(self, msg: Any, out: list) -> None:
        """``msg`` to ``out``, unless it is addressed to another system (counted, ignored)."""
        if getattr(msg, "target_system", 0) not in (0, self.sysid):
            self.counters.other_sysid += 1
            return
        self.counters.messages += 1
        out.append(msg)

    def admit(self, msgs: list, now_s: float | None = None) -> list:
        """What arrives of ``msgs`` now, through the impairment; the delayed are held for :meth:`due`.

        ``now_s``: the simulated time they were read at, in real time (None: the world's step).
        The world's last step is up to a step behind it, more on a busy machine catching up;
        held from that step, a round trip at 5x came back in 0.188 wall s for 2 x 0.5 s."""
        if self.impair is None:
            return msgs
        kept = [m for m in msgs if not self.impair.lost()]
        if self.impair.latency_s <= 0:
            return kept
        arrived_s = self.sim_t_s if now_s is None else max(self.sim_t_s, now_s)
        for m in kept:
            heapq.heappush(self._inbox, (arrived_s + self.impair.latency_s, next(self._order), m))
        return []

    def due(self, t_s: float) -> list:
        """At simulated time ``t_s``: send the held packets that are due; return the held messages due."""
        self.sim_t_s = t_s
        while self._outbox and self._outbox[0][0] <= t_s + 1e-9:
            self._transmit(heapq.heappop(self._outbox)[2])
        out = []
        while self._inbox and self._inbox[0][0] <= t_s + 1e-9:
            out.append(heapq.heappop(self._inbox)[2])
        return out

    def send(self, msg) -> None:
        """Pack once and send to every peer heard recently (through the impairment, if any)."""
        link = self.link
        if self.muted:  # sent into a dead radio: its sequence number moves on, no signing timestamp
            link.seq = (link.seq + 1) % 256
            return
        buf = msg.pack(link)
        link.seq = (link.seq + 1) % 256  # as ArduPilot's, with every frame (pymavlink's pack does not)
        self._route(buf)

    def send_payloads(self, packed: list[tuple[Packer, bytes]]) -> None:
        """As :meth:`send` for each, in order, of payloads already packed (see :mod:`sitl_shim.wire`):
        the same bytes, without a pymavlink message object per frame, and without an impairment
        to the peers looked up once for them all."""
        link = self.link
        if self.muted or not packed:
            link.seq = (link.seq + len(packed)) % 256
            return
        if self.impair is not None:  # each message its own draw, in order
            for packer, payload in packed:
                self._route(frame(link, packer.msg_id, packer.crc_extra, payload))
            return
        self._transmit_all(frames(link, packed))

    def _route(self, buf: bytes) -> None:
        if self.impair is not None:
            if self.impair.lost():
                return
            if self.impair.latency_s > 0:
                heapq.heappush(self._outbox, (self.sim_t_s + self.impair.latency_s, next(self._order), buf))
                return
        self._transmit(buf)

    def _transmit(self, buf: bytes) -> None:
        self._transmit_all((buf,))

    def _transmit_all(self, bufs: Sequence[bytes]) -> None:
        now = time.monotonic()
        live = [addr for addr, peer in self.peers.items() if now - peer.last_heard_s <= PEER_TIMEOUT_S]
        for buf in bufs:
            for addr in live:
                try:
                    self.sock.sendto(buf, addr)
                    self.counters.sent += 1
                except OSError:
                    pass  # a peer that went away: dropped when its timeout passes

    def close(self) -> None:
        self.sock.close()


def _signing_timestamp() -> int:
    """MAVLink signing time: 10 us units since 2015-01-01."""
    return int((time.time() - 1420070400) * 1e5)


class Clock:
    """Simulated time running ``speedup`` times faster than the wall clock."""

    def __init__(self, speedup: float, wall0: float | None = None):
        self.speedup = speedup
        # a shim split over processes (sitl_shim.split) starts every part's clock at one instant
        self._wall0 = time.monotonic() if wall0 is None else wall0

    def now_s(self) -> float:
        return (time.monotonic() - self._wall0) * self.speedup

    def wall_until(self, sim_t_s: float) -> float:
        return max(0.0, (sim_t_s - self.now_s()) / self.speedup)


def make_selector(endpoints) -> selectors.DefaultSelector:
    sel = selectors.DefaultSelector()
    for ep in endpoints:
        sel.register(ep.sock, selectors.EVENT_READ, ep)
    return sel

