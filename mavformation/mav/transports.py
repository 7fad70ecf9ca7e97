"""The transports a link is made of: our own UDP socket (peers checked, see ``mav.links``)
or pymavlink's mavutil for TCP, broadcast, multicast and serial; each parses what it reads
with :class:`Signing`'s parsers and counts what it refused."""
from __future__ import annotations

import socket
import threading
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Iterator, Literal, Protocol

from .signing import GCS_COMPID, GCS_SYSID, Signing, frame_sysid, is_signed
from .wire import FrameReader, Layout, frame_payload
from ..connections import EXPECTED, SERIAL_KINDS, STREAM_KINDS, UDP_KINDS

READ_LIMIT = 64          # datagrams (or stream reads) per link per wake: a flood cannot starve the rest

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
