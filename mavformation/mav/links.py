"""Connections to MAVLink systems, and routing of what they send by source ids.

A link is one transport, named by a pymavlink connection string:
- ``udpout:HOST:PORT`` (``udp:`` is pymavlink's ``udpin``): we send first, as to
  ArduPilot's SITL or the shim, and talk to that endpoint only;
- ``udpin:HOST:PORT``: we listen; each system expected on the link is answered at
  the first address it was heard from (``--peer latest`` follows it instead);
- ``tcp:HOST:PORT`` (ArduPilot SITL instance i is tcp:127.0.0.1:5760+10i) or a
  serial device (``/dev/ttyUSB0[,baud]``, ``COM3``): one peer by nature.

Nobody else is ever answered: a datagram from an address that is not a peer is
counted and dropped unread, so a flood from a thousand ports costs a counter, not
a reply. Every link parses with :class:`Signing`'s parsers, which share one replay
state per system across links and addresses. The :class:`Router` reads every link
in one I/O thread, a bounded number of datagrams per link per wake, and delivers
a system's messages only from the link that system was assigned to. While a tick
runs, that thread stands aside (:meth:`Router.aside`).
"""
from __future__ import annotations

import collections
import contextlib
import functools
import hashlib
import os
import queue
import select
import selectors
import socket
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Iterator, Literal, Protocol

from . import mav
from .wire import FrameReader, Layout, frame_payload
from ..connections import EXPECTED, SERIAL_KINDS, STREAM_KINDS, UDP_KINDS

GCS_SYSID, GCS_COMPID = 255, 190
GCS_HEARTBEAT_PERIOD_S = 1.0   # wall time: a signed run lost every vehicle when it was sent by vehicle time
READ_LIMIT = 64          # datagrams (or stream reads) per link per wake: a flood cannot starve the rest
SIGNING_EPOCH_S = 1420070400  # MAVLink signing time counts 10 us units from 2015-01-01

PeerPolicy = Literal["first", "latest"]
MavMessage = Any   # pymavlink's generated message classes carry no useful static type
Encoder = Any


class LinkError(ValueError):
    """A connection string that cannot be opened; the message names it."""


def datagrams(sock: socket.socket, limit: int) -> Iterator[tuple[bytes, Any]]:
    """What a non-blocking UDP socket holds now, at most ``limit`` datagrams, as (data, addr)."""
    for _ in range(limit):
        try:
            yield sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return


def is_signed(frame: bytes) -> bool:
    """Whether a raw MAVLink 2 frame carries a signature (incompat flag bit 0)."""
    return len(frame) > 2 and frame[0] == mav.PROTOCOL_MARKER_V2 and bool(frame[2] & mav.MAVLINK_IFLAG_SIGNED)


def frame_sysid(frame: bytes) -> int | None:
    """The source system id in a raw MAVLink 2 (byte 5) or 1 (byte 3) frame's header."""
    if len(frame) > 5 and frame[0] == mav.PROTOCOL_MARKER_V2:
        return frame[5]
    if len(frame) > 3 and frame[0] == mav.PROTOCOL_MARKER_V1:
        return frame[3]
    return None


def signing_time_now() -> int:
    return int((time.time() - SIGNING_EPOCH_S) * 1e5)


class _GuardedMAVLink(mav.MAVLink):  # type: ignore[misc]
    """pymavlink's parser with the signature checked before the replay timestamp is believed.

    pymavlink records a frame's timestamp before it compares the signature, so one
    forged frame with a timestamp far ahead would make every genuine frame after it
    look like a replay. Here the hash comes first, and the timestamps live in one
    dict shared by every parser of the controller: a frame captured on one address
    and replayed from another is as old there as here.
    """

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        key = self.signing.secret_key
        digest = hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            return False
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        stream = (msgbuf[-13], srcSystem, srcComponent)
        seen = self.signing.stream_timestamps
        if stream in seen:
            if timestamp <= seen[stream]:
                return False   # replayed, or reordered on the way: not new
        elif timestamp + 6_000_000 < signing_time_now():
            return False       # a new stream more than a minute old: a recording
        seen[stream] = timestamp
        self.signing.timestamp = max(self.signing.timestamp, timestamp)
        return True


@dataclass
class Signing:
    """The key (or none) and the replay state that every parser and encoder shares."""
    key: bytes | None = None
    stream_timestamps: dict = field(default_factory=dict)

    def parser(self) -> mav.MAVLink:
        m = _GuardedMAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        m.robust_parsing = True   # garbage becomes BAD_DATA, never an exception
        if self.key:
            m.signing.secret_key = self.key
            m.signing.stream_timestamps = self.stream_timestamps
            m.signing.timestamp = signing_time_now()
        return m

    def reader(self) -> FrameReader:
        """A parser for one address or stream, reading whole frames where it can (:mod:`.wire`)."""
        return FrameReader(self.parser())

    def encoder(self, sysid: int = GCS_SYSID) -> mav.MAVLink:
        m = mav.MAVLink(None, srcSystem=sysid, srcComponent=GCS_COMPID)
        if self.key:
            m.signing.secret_key = self.key
            m.signing.sign_outgoing = True
            m.signing.timestamp = signing_time_now()
        return m


@dataclass
class LinkCounts:
    """What a link refused, by reason; ``by_sysid`` counts refused frames per claimed source."""
    foreign_datagrams: int = 0   # from an address that is not a peer: dropped unread
    bad_frames: int = 0          # garbage, truncated, CRC
    unsigned: int = 0            # refused: signing is on
    bad_signature: int = 0       # refused: wrong key, replayed or reordered
    unsigned_by_sysid: Counter = field(default_factory=Counter)
    bytes_in: int = 0
    bytes_out: int = 0


class Link(Protocol):
    spec: str
    encoder: Encoder
    counts: LinkCounts

    def fileno(self) -> int: ...
    def read(self) -> list[MavMessage]: ...
    def pack(self, msg: MavMessage) -> bytes: ...
    def frame(self, layout: Layout, payload: bytes) -> bytes: ...
    def send(self, msg: MavMessage, sysid: int | None = None) -> bytes: ...
    def send_raw(self, frame: bytes, sysid: int | None = None) -> None: ...
    def close(self) -> None: ...


class _Parsing:
    """Decoding shared by every transport: BAD_DATA counted by reason, good messages out."""

    counts: LinkCounts

    def _decode(self, reader: FrameReader, data: bytes) -> list[MavMessage]:
        out = []
        self.counts.bytes_in += len(data)
        for msg in reader.parse(data):
            if msg.get_type() != "BAD_DATA":
                out.append(msg)
                continue
            frame = bytes(getattr(msg, "data", b""))
            if "signature" in str(getattr(msg, "reason", "")).lower():
                if is_signed(frame):
                    self.counts.bad_signature += 1
                else:
                    self.counts.unsigned += 1
                    self.counts.unsigned_by_sysid[frame_sysid(frame)] += 1
            else:
                self.counts.bad_frames += 1
        return out


def _packed(msg: MavMessage, encoder: Encoder) -> bytes:
    """``msg`` framed by ``encoder``, whose sequence number then moves on, as pymavlink's own
    send does (packing alone does not: every frame went out as sequence 0, and an autopilot
    counts a gap in them as lost packets)."""
    buf = bytes(msg.pack(encoder))
    encoder.seq = (encoder.seq + 1) % 256
    return buf


def split_host_port(spec: str) -> tuple[str, str, int]:
    kind, _, rest = spec.partition(":")
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise LinkError(f"{spec}: expected {kind}:HOST:PORT with a port from 0 to 65535")
    return kind, host, int(port)


class UdpLink(_Parsing):
    """``udpout:``/``udpin:``: one socket; peers by the policy described in the module doc."""

    def __init__(self, spec: str, signing: Signing, expected: set[int] | None = None,
                 policy: PeerPolicy = "first"):
        kind, host, port = split_host_port(spec)
        self.spec, self.signing, self.policy = spec, signing, policy
        self.expected = expected   # the systems this link carries; None: any
        self.counts = LinkCounts()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.fixed_peer: tuple[str, int] | None = None
        try:
            if kind in ("udpin", "udp"):
                self.sock.bind((host, port))
            else:
                self.fixed_peer = (socket.gethostbyname(host), port)
                self.sock.bind(("127.0.0.1" if self.fixed_peer[0].startswith("127.") else "0.0.0.0", 0))
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"{spec}: {exc.strerror or exc}") from None
        self.sock.setblocking(False)
        self.encoder = signing.encoder()
        self.peer_of: dict[int, tuple[str, int]] = {}     # udpin: sysid -> the address it is answered at
        self._parsers: dict[tuple[str, int], FrameReader] = {}
        self._lock = threading.Lock()   # the control loop and the hold stream both send

    def fileno(self) -> int:
        return self.sock.fileno()

    def read(self) -> list[MavMessage]:
        out: list[MavMessage] = []
        parsers, fixed, counts = self._parsers, self.fixed_peer, self.counts
        for data, addr in datagrams(self.sock, READ_LIMIT):
            if addr == fixed or (fixed is None and addr in parsers):
                reader = parsers.get(addr) or parsers.setdefault(addr, self.signing.reader())
                msg = reader.streamed(data)   # a position, attitude or airspeed, read in one go
                if msg is None:
                    out.extend(self._decode(reader, data))
                else:
                    counts.bytes_in += len(data)
                    out.append(msg)
            elif fixed:
                counts.foreign_datagrams += 1
            else:
                out.extend(self._probe(data, addr))
        return out

    def _probe(self, data: bytes, addr: tuple[str, int]) -> list[MavMessage]:
        """udpin: a datagram from a new address. It becomes a system's peer only if it holds
        a valid (and, with a key, correctly signed) frame from a system this link expects."""
        msgs = self._decode(self.signing.reader(), data)   # a throw-away parser: no state kept
        claimed = [m for m in msgs if self.expected is None or m.get_srcSystem() in self.expected]
        taken = []
        for m in claimed:
            sysid = m.get_srcSystem()
            if sysid not in self.peer_of or self.policy == "latest":
                self._adopt(sysid, addr)
            if self.peer_of.get(sysid) == addr:
                taken.append(m)
        if not taken:
            self.counts.foreign_datagrams += 1
        return taken

    def _adopt(self, sysid: int, addr: tuple[str, int]) -> None:
        old = self.peer_of.get(sysid)
        self.peer_of[sysid] = addr
        self._parsers.setdefault(addr, self.signing.reader())
        if old is not None and old != addr and old not in self.peer_of.values():
            self._parsers.pop(old, None)   # "latest": the old address is no longer anyone's peer

    def _addresses(self, sysid: int | None) -> list[tuple[str, int]]:
        if self.fixed_peer:
            return [self.fixed_peer]
        if sysid is not None:
            addr = self.peer_of.get(sysid)
            return [addr] if addr else []
        return sorted(set(self.peer_of.values()))

    def pack(self, msg: MavMessage) -> bytes:
        """The frame, with this link's sequence number (and signature): sent later by send_raw."""
        with self._lock:   # signing timestamps must rise strictly: one pack at a time
            return _packed(msg, self.encoder)

    def frame(self, layout: Layout, payload: bytes) -> bytes:
        """As :meth:`pack`, for a payload packed in wire order."""
        with self._lock:
            return frame_payload(self.encoder, layout, payload)

    def send(self, msg: MavMessage, sysid: int | None = None) -> bytes:
        """Pack once; send to ``sysid``'s peer (or, for a broadcast such as HEARTBEAT, to
        each peer address once). Packed and sent under one lock: a signed frame must leave
        after every frame signed before it, or the receiver refuses it as a replay."""
        with self._lock:
            buf = _packed(msg, self.encoder)
            self.send_raw(buf, sysid)  # a peer that went away: the vehicle's heartbeat timeout says so
        return buf

    def send_raw(self, frame: bytes, sysid: int | None = None) -> None:
        """A frame packed elsewhere (another ground station's, forwarded), to ``sysid``'s peer
        or to every peer."""
        for addr in self._addresses(sysid):
            try:
                self.sock.sendto(frame, addr)
                self.counts.bytes_out += len(frame)
            except OSError:
                pass

    def close(self) -> None:
        self.sock.close()


class StreamLink(_Parsing):
    """``tcp:``, ``tcpin:``, ``udpbcast:``, ``mcast:`` and serial devices: pymavlink's mavutil
    moves the bytes (as it means each of them), our parser reads them."""

    def __init__(self, spec: str, signing: Signing):
        from pymavlink import mavutil
        self.spec, self.signing = spec, signing
        self.counts = LinkCounts()
        device, _, baud = spec.partition(",")
        if spec.startswith(("tcp:", "tcpin:", "udpbcast:")):
            split_host_port(device)
        if baud and not baud.isdigit():
            raise LinkError(f"{spec}: the baud rate after ',' must be a whole number")
        try:
            self.conn = mavutil.mavlink_connection(device, baud=int(baud or 57600), source_system=GCS_SYSID,
                                                   source_component=GCS_COMPID, autoreconnect=True, retries=1)
        except (OSError, ValueError) as exc:
            raise LinkError(f"{spec}: {getattr(exc, 'strerror', None) or exc}") from None
        self.encoder = signing.encoder()
        self.reader = signing.reader()
        self._lock = threading.Lock()

    def fileno(self) -> int:
        return int(self.conn.fd)

    def read(self) -> list[MavMessage]:
        out: list[MavMessage] = []
        for _ in range(READ_LIMIT):
            try:
                data = self.conn.recv(4096)
            except OSError:
                break
            if not data:
                break
            out.extend(self._decode(self.reader, bytes(data)))
        return out

    def pack(self, msg: MavMessage) -> bytes:
        with self._lock:
            return _packed(msg, self.encoder)

    def frame(self, layout: Layout, payload: bytes) -> bytes:
        with self._lock:
            return frame_payload(self.encoder, layout, payload)

    def send(self, msg: MavMessage, sysid: int | None = None) -> bytes:
        with self._lock:
            buf = _packed(msg, self.encoder)
            self.conn.write(buf)
            self.counts.bytes_out += len(buf)
        return buf

    def send_raw(self, frame: bytes, sysid: int | None = None) -> None:
        with self._lock:   # whole frames, never interleaved with the controller's
            self.conn.write(frame)
            self.counts.bytes_out += len(frame)

    def close(self) -> None:
        self.conn.close()


def open_link(spec: str, signing: Signing, expected: set[int] | None = None,
              policy: PeerPolicy = "first") -> Link:
    """A link from a pymavlink-style connection string; :class:`LinkError` names a bad one."""
    if spec.startswith(UDP_KINDS):
        return UdpLink(spec, signing, expected, policy)
    if spec.startswith(STREAM_KINDS + SERIAL_KINDS):
        return StreamLink(spec, signing)
    raise LinkError(f"{spec}: expected {EXPECTED}")


@dataclass
class RouteCounts:
    """Messages the router refused: from a system on a link not its own, or from nobody expected."""
    misrouted: Counter = field(default_factory=Counter)     # sysid -> count
    unexpected: Counter = field(default_factory=Counter)    # sysid -> count


class Router:
    """Reads every link in one thread; hands each message to the handler of its sysid.

    ``assign`` names, for every system the controller knows (vehicles and target),
    the one link it is flown on. A message is delivered only if it came from its
    system's link; replies go back on that link only. Also sends the ground
    station's HEARTBEAT on every link at 1 Hz (of wall time).
    """

    def __init__(self, links: dict[str, Link], assign: dict[int, str],
                 handler: Callable[[MavMessage, float], None], tlog: Any = None):
        self.links, self.assign = links, assign
        self.handler, self.tlog = handler, tlog
        self.relay: Callable[[bytes], None] | None = None  # --out: every accepted frame, as it arrived
        self.counts = RouteCounts()
        self.heard_on: dict[str, Counter] = {spec: Counter() for spec in links}  # spec -> sysids heard
        # bytes that crossed each system's link, by (direction, message): the radio budget
        self.traffic: dict[int, Counter] = {sysid: Counter() for sysid in assign}
        self._sharing = {spec: [s for s, own in assign.items() if own == spec] for spec in links}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="mavlink-io", daemon=True)
        self._sel = selectors.DefaultSelector()
        for spec, link in links.items():
            self._sel.register(link.fileno(), selectors.EVENT_READ, spec)
        self._wake_r, self._wake_w = os.pipe()   # sync() wakes the I/O thread through this
        self._sel.register(self._wake_r, selectors.EVENT_READ, None)
        self._syncs: queue.SimpleQueue[threading.Event] = queue.SimpleQueue()
        self._reading = threading.Event()   # cleared while a tick runs (aside)
        self._reading.set()
        self._next_heartbeat = 0.0
        # a tick's sends, held by the tick, packed and sent by the I/O thread (see batch)
        self._outbox: collections.deque[tuple[str, Iterable[tuple[int, Callable[[], bytes]]]]] = collections.deque()
        self._batching: int | None = None  # the thread id whose sends are held, while it batches
        # held frames leave before any frame packed after them (signing timestamps, sequence numbers)
        self._send_lock = threading.Lock()
        self.batches_sent = 0  # batches the I/O thread (or the batching thread) has sent
        self.pack_failures: list[str] = []   # held sends that could not be packed (raise_pack_failures)

    def start(self) -> None:
        self._heartbeat()
        self._thread.start()

    def _heartbeat(self) -> None:
        now = time.monotonic()
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + GCS_HEARTBEAT_PERIOD_S
            for spec, link in self.links.items():
                msg = link.encoder.heartbeat_encode(
                    mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)
                with self._send_lock:  # after any frame held before it
                    self._drain_outbox()
                    packet = link.send(msg, None)
                self._log(packet)
                for sysid in self._sharing[spec]:  # one heartbeat a link: each system's share of it
                    # a fraction of a byte: a Counter adds floats as well (typeshed says int only)
                    share = len(packet) / len(self._sharing[spec])
                    self.traffic[sysid][("up", "HEARTBEAT")] += share  # type: ignore[assignment]

    def _loop(self) -> None:
        while not self._stop.is_set():
            for key, _ in self._sel.select(0.05):
                if key.data is None:
                    self._on_wake()
                    continue
                if not self._reading.is_set():  # a tick is running: stand aside (see aside)
                    self._reading.wait()
                if self._outbox:
                    # a tick's held sends before the next read: behind a backlog of reads they were
                    # still waiting to go when the next tick came, and it waited on them
                    self._flush_outbox()
                self._read(key.data)
            self._reading.wait()  # nor the heartbeat's send lock, while a tick runs
            self._heartbeat()

    def sync(self, timeout_s: float = 10.0) -> None:
        """Return once everything already queued on every link has been handled (lock-step:
        the world has stepped, and the tick must see all it said)."""
        done = threading.Event()
        self._syncs.put(done)
        os.write(self._wake_w, b"s")
        if not done.wait(timeout_s):
            raise RuntimeError("the MAVLink I/O thread did not catch up")

    @contextlib.contextmanager
    def aside(self) -> Iterator[None]:
        """The I/O thread reads nothing inside the block (what arrives waits in its socket), so a tick
        does not share the GIL with it: at 250 vehicles, the other core busy, tick p99 3.7-4.2 ms
        against 4.6-5.6 reading on (docs/speed.md)."""
        self._reading.clear()
        try:
            yield
        finally:
            self._reading.set()

    @contextlib.contextmanager
    def batch(self, defer: bool = True) -> Iterator[None]:
        """The sends of this thread inside the block are held, then packed and sent together by
        the I/O thread when it ends (``defer``), or here at its end. Each send is a system call,
        and each gives the GIL to the busy I/O thread and waits to get it back: 250 of them
        a tick made most of a tick's time at 250 vehicles; framing them was a third of what was
        left (docs/speed.md)."""
        self._batching = threading.get_ident()
        try:
            yield
        finally:
            self._batching = None
            if defer and self._thread.is_alive():
                os.write(self._wake_w, b"o")
            else:
                self._flush_outbox()

    def _on_wake(self) -> None:
        os.read(self._wake_r, 4096)
        self._flush_outbox()
        if not self._syncs.empty():
            self._serve_syncs()

    def _flush_outbox(self) -> None:
        with self._send_lock:
            self._drain_outbox()

    def _drain_outbox(self) -> None:
        """The held sends, packed and sent in the order they were made (the send lock held). One
        that cannot be packed is kept in :attr:`pack_failures`, not raised: raised here it would
        end the I/O thread, and every vehicle would be lost for want of reading."""
        if not self._outbox:
            return
        while self._outbox:
            kind, frames = self._outbox.popleft()
            try:
                self._pack_and_send(kind, frames)
            except Exception as exc:  # noqa: BLE001 - said by raise_pack_failures, in the sender's thread
                self.pack_failures.append(f"{kind}: {type(exc).__name__}: {exc}")
        self.batches_sent += 1

    def raise_pack_failures(self) -> None:
        """Raise, in the caller's thread, what held sends could not be packed since the last call."""
        if self.pack_failures:
            failures, self.pack_failures = self.pack_failures, []
            raise RuntimeError(f"could not pack {len(failures)} held send(s): {failures[0]}")

    def _serve_syncs(self) -> None:
        for spec, link in self.links.items():
            for _ in range(10_000):  # bounded: a flood cannot hold a tick for ever
                if not select.select([link.fileno()], [], [], 0)[0]:
                    break
                self._read(spec)
        while not self._syncs.empty():
            self._syncs.get().set()

    def _read(self, spec: str) -> None:
        received = time.monotonic()
        heard, assign, traffic, handler = self.heard_on[spec], self.assign, self.traffic, self.handler
        for msg in self.links[spec].read():
            sysid = msg.get_srcSystem()
            heard[sysid] += 1
            own = assign.get(sysid)
            if own is None:
                self.counts.unexpected[sysid] += 1
            elif own != spec:
                self.counts.misrouted[sysid] += 1
            else:
                packet = msg.get_msgbuf()
                self._log(packet)
                traffic[sysid]["down", msg.get_type()] += len(packet)
                if self.relay is not None:
                    self.relay(bytes(packet))
                handler(msg, received)

    def send(self, sysid: int, build: Callable[[Encoder], MavMessage]) -> bool:
        """Send ``build(encoder)`` to ``sysid`` on its own link; False if it has none."""
        spec = self.assign.get(sysid)
        if spec is None:
            return False
        link = self.links[spec]
        msg = build(link.encoder)
        self._deliver(msg.get_type(), [(sysid, lambda: link.pack(msg))])
        return True

    def send_payloads(self, layout: Layout, items: Iterable[tuple[int, bytes]]) -> None:
        """Payloads packed in wire order (:func:`.wire.payloads`), each to its system on its own
        link, in one hold of the send lock. The setpoints: 250 a tick at 250 vehicles, without a
        pymavlink object each. No link: not sent. Batching, even the framing waits for the I/O thread."""
        self._deliver(layout.name, ((sysid, functools.partial(self.links[self.assign[sysid]].frame, layout, body))
                                    for sysid, body in items if sysid in self.assign))

    def _deliver(self, kind: str, frames: Iterable[tuple[int, Callable[[], bytes]]]) -> None:
        """Pack and send (or, batching, hold) frames, each to its system on its own link. Packed
        under the send lock, so frames leave in the order they were packed (sequence numbers,
        signing timestamps), after any held before them."""
        with self._send_lock:
            if self._batching == threading.get_ident():
                self._outbox.append((kind, frames))
                return
            self._drain_outbox()
            self._pack_and_send(kind, frames)

    def _pack_and_send(self, kind: str, frames: Iterable[tuple[int, Callable[[], bytes]]]) -> None:
        """Each frame packed, counted and sent (the send lock held): counted before it leaves, so
        whoever receives it finds it counted."""
        for sysid, pack in frames:
            spec, packet = self.assign[sysid], pack()
            self._log(packet)
            self.traffic[sysid][("up", kind)] += len(packet)
            self.links[spec].send_raw(packet, sysid)

    def send_forwarded(self, frame: bytes, sysids: list[int], kind: str) -> bool:
        """Another ground station's frame, as it arrived, to each of ``sysids`` on its own link (once
        a link: to that system's peer, or to every peer for several); False if no link carries
        any of them. Its bytes count in the radio budget as ``KIND (forwarded)``."""
        by_spec: dict[str, list[int]] = {}
        for sysid in sysids:
            if sysid in self.assign:
                by_spec.setdefault(self.assign[sysid], []).append(sysid)
        for spec, shared in sorted(by_spec.items()):
            self.links[spec].send_raw(frame, shared[0] if len(shared) == 1 else None)
            self._log(frame)
            for sysid in shared:  # sent once: each system its share, as for the heartbeat
                self.traffic[sysid][("up", f"{kind} (forwarded)")] += len(frame) / len(shared)  # type: ignore[assignment]
        return bool(by_spec)

    def traffic_now(self) -> dict[int, Counter]:
        """A copy of :attr:`traffic`, to difference against a later one."""
        return {sysid: Counter(c) for sysid, c in self.traffic.items()}

    def _log(self, packet: bytes) -> None:
        if self.tlog is not None:
            self.tlog.write(packet)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        self._sel.close()
        os.close(self._wake_r)
        os.close(self._wake_w)
        for link in self.links.values():
            link.close()
        if self.tlog is not None:
            self.tlog.close()
