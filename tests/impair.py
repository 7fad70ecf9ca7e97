"""A UDP impairment proxy and link attacks, for tests, on loopback only.

:class:`ImpairedPath` sits between a controller and one shim system port::

    controller --udpout:127.0.0.1:<path.port>--> [up]   --> upstream (the shim's port)
    controller <--------------------------------  [down] <-- upstream

Each direction has its own :class:`Impairment` (loss, latency, jitter,
duplication, explicit reordering, a cut) drawn from a seeded RNG, so a test
run is reproducible. One selector thread does all the work; it stops by
itself after ``lifetime_s`` or ``max_datagrams``, and on :meth:`close`.
Datagrams keep their boundaries: one in, one (or a duplicate, or none) out.

The attacks (:func:`flood`, :func:`spoof`, :func:`replay`,
:func:`relay_with_offset`) each send from sockets of their own and are bounded
in count and time. Nothing here will send to, or bind on, a non-loopback address.
"""
from __future__ import annotations

import heapq
import json
import ipaddress
import math
import os
import random
import selectors
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, fields, replace
from typing import Any, Callable, Iterable, Sequence

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink, or it encodes MAVLink 1
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

LOOPBACK = "127.0.0.1"
UP, DOWN, BOTH = "up", "down", "both"   # up: client -> upstream; down: upstream -> client
EARTH_RADIUS_M = 6371000.0              # the sphere the shim and the laws use
HOLD_MAX_S = 0.25                       # a held (reordered) datagram with no successor goes out anyway
MAX_PENDING = 50_000                    # scheduled datagrams; beyond this the path drops (memory bound)
MAX_BURST = 100_000                     # datagrams any one attack may send
MAX_SOCKETS = 512                       # source ports one flood may open (file descriptors)
RCVBUF = 1 << 20                        # ask for room: loopback bursts otherwise overflow the kernel queue

Rewrite = Callable[[bytes], bytes]


# --------------------------------------------------------------------------- loopback guard

def loopback(host: str, port: int) -> tuple[str, int]:
    """``(host, port)`` resolved, or ValueError if it is not a loopback address."""
    addr = socket.gethostbyname(host)
    if not ipaddress.ip_address(addr).is_loopback:
        raise ValueError(f"{host} is not a loopback address: impairment tests stay on 127.0.0.1")
    if not 0 < int(port) < 65536:
        raise ValueError(f"bad UDP port {port}")
    return addr, int(port)


def udp_socket(port: int = 0) -> socket.socket:
    """A non-blocking UDP socket bound on loopback (port 0: a free one)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)
        sock.bind((LOOPBACK, port))
        sock.setblocking(False)
    except OSError:
        sock.close()
        raise
    return sock


def drain(sock: socket.socket, limit: int = 512) -> list[tuple[bytes, tuple]]:
    """What ``sock`` holds now, at most ``limit`` datagrams."""
    out = []
    for _ in range(limit):
        try:
            out.append(sock.recvfrom(65535))
        except (BlockingIOError, InterruptedError):
            break
        except OSError:  # ICMP unreachable from an earlier send, or a closed socket
            break
    return out


# --------------------------------------------------------------------------- settings and counters

@dataclass(frozen=True)
class Impairment:
    """What one direction does to each datagram. Probabilities in [0, 1], times in seconds."""
    loss: float = 0.0         # dropped
    latency_s: float = 0.0    # fixed delay
    jitter_s: float = 0.0     # plus uniform(-jitter, +jitter), floored at 0: reorders naturally
    duplicate: float = 0.0    # sent twice (same bytes)
    reorder: float = 0.0      # held and sent just after the next datagram
    blackhole: bool = False   # cut until lifted

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a probability, got {getattr(self, name)}")
        if self.latency_s < 0 or self.jitter_s < 0:
            raise ValueError("latency_s and jitter_s must be >= 0")


@dataclass
class Counters:
    received: int = 0     # datagrams that reached the proxy in this direction
    forwarded: int = 0    # datagrams sent on (duplicates included)
    dropped: int = 0      # lost, cut, or with nowhere to go
    duplicated: int = 0   # extra copies made
    reordered: int = 0    # swaps: a held datagram sent after its successor
    rewritten: int = 0    # datagrams changed by a rewrite hook (relay_with_offset)


class _Direction:
    """One direction's settings, RNG, counters and held datagram (IO thread + setters)."""

    def __init__(self, name: str, impairment: Impairment, seed: int):
        self.name = name
        self.impairment = impairment
        self.rng = random.Random(f"{seed}:{name}")  # per direction: the draws don't depend on the other side's traffic
        self.counters = Counters()
        self.paused_until = 0.0
        self.held: list[bytes] | None = None
        self.held_at = 0.0

    def cut(self, now: float) -> bool:
        return self.impairment.blackhole or now < self.paused_until

    def decide(self, data: bytes, now: float) -> list[tuple[float, bytes]]:
        """(delay, bytes) for each copy to send now; updates the counters. Caller holds the lock."""
        imp, c = self.impairment, self.counters
        c.received += 1
        # the same three draws every time, so that one setting never shifts another's pattern
        u_loss, u_dup, u_reorder = self.rng.random(), self.rng.random(), self.rng.random()
        if self.cut(now) or u_loss < imp.loss:
            c.dropped += 1
            return []
        copies = [data, data] if u_dup < imp.duplicate else [data]
        c.duplicated += len(copies) - 1
        if self.held is not None:
            copies, self.held = copies + self.held, None
            c.reordered += 1
        elif u_reorder < imp.reorder:
            self.held, self.held_at = copies, now
            return []
        return [(self.delay(), d) for d in copies]

    def delay(self) -> float:
        imp = self.impairment
        jitter = self.rng.uniform(-imp.jitter_s, imp.jitter_s) if imp.jitter_s else 0.0
        return max(0.0, imp.latency_s + jitter)

    def stale_hold(self, now: float) -> list[tuple[float, bytes]]:
        """The held datagram, if nothing followed it in time (so reordering never loses one)."""
        if self.held is None or now - self.held_at < HOLD_MAX_S:
            return []
        copies, self.held = self.held, None
        return [(self.delay(), d) for d in copies]


# --------------------------------------------------------------------------- the proxy

class ImpairedPath:
    """A UDP proxy on ``127.0.0.1:<port>`` to ``upstream`` with per-direction impairments.

    ``up``/``down``: the initial :class:`Impairment` of each direction (change them
    with :meth:`set`). ``capture``: keep every datagram sent to the client, in
    ``captured``. ``rewrite``: a function applied to each datagram of
    ``rewrite_direction`` before the impairments (see :func:`relay_with_offset`).
    """

    def __init__(self, upstream: tuple[str, int], *, up: Impairment | None = None,
                 down: Impairment | None = None, seed: int = 0, capture: bool = False,
                 capture_limit: int = 10_000, rewrite: Rewrite | None = None,
                 rewrite_direction: str = DOWN, lifetime_s: float = 30.0,
                 max_datagrams: int = 200_000):
        self.upstream = loopback(*upstream)
        self._dirs = {UP: _Direction(UP, up or Impairment(), seed),
                      DOWN: _Direction(DOWN, down or Impairment(), seed)}
        self._lock = threading.Lock()
        self._client_sock = udp_socket()      # what the controller talks to
        self._upstream_sock = udp_socket()    # what the upstream hears (and answers)
        self.port = self._client_sock.getsockname()[1]
        self.upstream_side_port = self._upstream_sock.getsockname()[1]
        self.client: tuple | None = None      # the address last heard from
        self.capture, self.capture_limit = capture, capture_limit
        self.captured: list[bytes] = []
        self.stray = 0                        # datagrams on the upstream side from someone else
        self._rewrite, self._rewrite_dir = rewrite, _one_direction(rewrite_direction)
        self._pending: list[tuple[float, int, str, bytes]] = []   # (due, order, direction, data)
        self._order = 0
        self._deadline = time.monotonic() + lifetime_s
        self._budget = max_datagrams
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"impaired-path-{self.port}", daemon=True)
        self._thread.start()

    # ---- public API

    @property
    def connection_string(self) -> str:
        """What the controller is told instead of the upstream's address."""
        return f"udpout:{LOOPBACK}:{self.port}"

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def set(self, direction: str = BOTH, **changes) -> None:
        """Change impairments at run time, e.g. ``set(UP, loss=0.5, latency_s=0.2)``."""
        known = {f.name for f in fields(Impairment)}
        unknown = set(changes) - known
        if unknown:
            raise TypeError(f"unknown impairment settings: {sorted(unknown)}")
        with self._lock:
            for d in self._selected(direction):
                d.impairment = replace(d.impairment, **changes)

    def impairment(self, direction: str) -> Impairment:
        return self._dirs[_one_direction(direction)].impairment

    def pause(self, seconds: float, direction: str = BOTH) -> None:
        """Cut ``direction`` for ``seconds`` from now (what arrives meanwhile is dropped)."""
        with self._lock:
            for d in self._selected(direction):
                d.paused_until = time.monotonic() + seconds

    def blackhole(self, on: bool = True, direction: str = BOTH) -> None:
        """Cut ``direction`` until ``blackhole(False)``."""
        self.set(direction, blackhole=on)

    def counters(self, direction: str) -> Counters:
        """A consistent snapshot of one direction's counters."""
        with self._lock:
            return replace(self._dirs[_one_direction(direction)].counters)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(2.0)
        self._close_sockets()

    def __enter__(self) -> "ImpairedPath":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- the IO thread

    def _selected(self, direction: str) -> list[_Direction]:
        return list(self._dirs.values()) if direction == BOTH else [self._dirs[_one_direction(direction)]]

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._client_sock, selectors.EVENT_READ, (self._client_sock, UP))
        sel.register(self._upstream_sock, selectors.EVENT_READ, (self._upstream_sock, DOWN))
        try:
            while not self._stop.is_set() and time.monotonic() < self._deadline and self._budget > 0:
                for key, _ in sel.select(self._wait()):
                    self._receive(*key.data)
                self._release_holds()
                self._send_due()
        except (OSError, ValueError):
            pass  # sockets closed under us by a close() that gave up waiting: stop
        finally:
            sel.close()
            self._close_sockets()  # stopping by itself must not leak the ports

    def _wait(self) -> float:
        """Sleep until the next due datagram, but wake often enough to notice stop and holds."""
        if not self._pending:
            return 0.05
        return min(0.05, max(0.0, self._pending[0][0] - time.monotonic()))

    def _receive(self, sock: socket.socket, direction: str) -> None:
        for data, addr in drain(sock, max(0, min(256, self._budget))):
            self._budget -= 1
            if direction == UP:
                self.client = addr
            elif addr != self.upstream:
                self.stray += 1  # not the upstream: a path forwards only its own peer's traffic
                continue
            if self._rewrite is not None and direction == self._rewrite_dir:
                data = self._rewritten(self._rewrite, data, direction)
            now = time.monotonic()
            with self._lock:
                out = self._dirs[direction].decide(data, now)
            self._schedule(direction, out, now)

    def _rewritten(self, rewrite: Rewrite, data: bytes, direction: str) -> bytes:
        new = rewrite(data)
        if new != data:
            with self._lock:
                self._dirs[direction].counters.rewritten += 1
        return new

    def _schedule(self, direction: str, copies: list[tuple[float, bytes]], now: float) -> None:
        for delay, data in copies:
            if len(self._pending) >= MAX_PENDING:
                with self._lock:
                    self._dirs[direction].counters.dropped += 1
                continue
            self._order += 1  # ties keep arrival order: only jitter or reorder may swap
            heapq.heappush(self._pending, (now + delay, self._order, direction, data))

    def _release_holds(self) -> None:
        now = time.monotonic()
        for name, d in self._dirs.items():
            with self._lock:
                out = d.stale_hold(now)
            self._schedule(name, out, now)

    def _send_due(self) -> None:
        now = time.monotonic()
        while self._pending and self._pending[0][0] <= now:
            _, _, direction, data = heapq.heappop(self._pending)
            self._send(direction, data)

    def _send(self, direction: str, data: bytes) -> None:
        dest: tuple | None
        if direction == UP:
            sock, dest = self._upstream_sock, self.upstream
        else:
            sock, dest = self._client_sock, self.client
        if dest is None:  # upstream spoke before any client did: nowhere to go
            self._count(direction, "dropped")
            return
        try:
            sock.sendto(data, dest)
        except OSError:
            self._count(direction, "dropped")
            return
        self._count(direction, "forwarded")
        if direction == DOWN and self.capture and len(self.captured) < self.capture_limit:
            self.captured.append(data)

    def _count(self, direction: str, name: str) -> None:
        with self._lock:
            c = self._dirs[direction].counters
            setattr(c, name, getattr(c, name) + 1)

    def _close_sockets(self) -> None:
        self._client_sock.close()
        self._upstream_sock.close()


def _one_direction(direction: str) -> str:
    if direction not in (UP, DOWN):
        raise ValueError(f"direction must be {UP!r} or {DOWN!r}, got {direction!r}")
    return direction


# --------------------------------------------------------------------------- MAVLink frames

def north_deg(metres: float) -> float:
    """Degrees of latitude for ``metres`` north on the sphere."""
    return math.degrees(metres / EARTH_RADIUS_M)


def encoder(sysid: int, compid: int = 1) -> mav.MAVLink:
    """An unsigned MAVLink 2 encoder speaking as ``sysid``/``compid`` (anyone can make one)."""
    return mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)


def forge(sysid: int, build: Callable[[mav.MAVLink], Any], compid: int = 1, seq: int = 0) -> bytes:
    """One frame ``build(encoder)`` packed as ``sysid``, e.g. ``lambda m: m.heartbeat_encode(...)``."""
    enc = encoder(sysid, compid)
    enc.seq = seq % 256
    return bytes(build(enc).pack(enc))


def forged_position(sysid: int, lat_deg: float, lon_deg: float, alt_m: float, *,
                    relative_alt_m: float = 100.0, vel_ms: tuple[float, float, float] = (0.0, 0.0, 0.0),
                    hdg_deg: float = 0.0, time_boot_ms: int = 0, seq: int = 0) -> bytes:
    """A GLOBAL_POSITION_INT of ``sysid`` where you choose (e.g. a real fix + ``north_deg(300)``)."""
    vx, vy, vz = (int(round(v * 100)) for v in vel_ms)
    return forge(sysid, lambda m: m.global_position_int_encode(
        time_boot_ms & 0xFFFFFFFF, int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7)),
        int(round(alt_m * 1000)), int(round(relative_alt_m * 1000)), vx, vy, vz,
        int(round(hdg_deg * 100)) % 36000), seq=seq)


def parse_frames(data: bytes) -> list | None:
    """The messages of one datagram, or None unless it is exactly whole, valid frames."""
    parser = mav.MAVLink(None)  # no key: signed frames parse, their signature unchecked
    parser.robust_parsing = True
    try:
        msgs = parser.parse_buffer(data) or []
    except mav.MAVError:
        return None
    if any(m.get_type() == "BAD_DATA" for m in msgs):
        return None
    if sum(len(m.get_msgbuf()) for m in msgs) != len(data):
        return None  # a partial frame left over: don't touch what we don't understand
    return msgs


class PositionOffset:
    """Rewrite hook: ``sysid``'s GLOBAL_POSITION_INT moved ``north_m`` north, re-packed unsigned.

    Other frames keep their exact bytes. The re-packed frame keeps its source ids
    and sequence number, so only a signature check can tell it from the original.
    """

    def __init__(self, sysid: int, north_m: float):
        self.sysid = sysid
        self.dlat_e7 = int(round(north_deg(north_m) * 1e7))
        self._encoders: dict[tuple[int, int], mav.MAVLink] = {}

    def __call__(self, data: bytes) -> bytes:
        msgs = parse_frames(data)
        if msgs is None:
            return data
        return b"".join(self._frame(m) for m in msgs)

    def _frame(self, msg) -> bytes:
        if msg.get_type() != "GLOBAL_POSITION_INT" or msg.get_srcSystem() != self.sysid:
            return bytes(msg.get_msgbuf())
        msg.lat = max(-900_000_000, min(900_000_000, msg.lat + self.dlat_e7))
        ids = (msg.get_srcSystem(), msg.get_srcComponent())
        enc = self._encoders.get(ids) or self._encoders.setdefault(ids, encoder(*ids))
        enc.seq = msg.get_seq()
        return bytes(msg.pack(enc))


def relay_with_offset(upstream: tuple[str, int], sysid: int, north_m: float = 300.0,
                      **path_options) -> ImpairedPath:
    """The "no key" attack: an :class:`ImpairedPath` relaying ``sysid``'s positions ``north_m`` north.

    Its ``counters(DOWN).rewritten`` counts the datagrams it changed.
    """
    return ImpairedPath(upstream, rewrite=PositionOffset(sysid, north_m), rewrite_direction=DOWN,
                        **path_options)


# --------------------------------------------------------------------------- attacks

@dataclass(frozen=True)
class Burst:
    """What an attack did: datagrams sent, from which port, and what came back to it."""
    sent: int
    source_port: int
    bytes_back: int
    replies: tuple[bytes, ...] = ()


def flood(target_port: int, datagrams: int = 1000, source_ports: int = 32, payload_bytes: int = 16, *,
          seed: int = 0, listen_s: float = 0.3, max_s: float = 5.0, host: str = LOOPBACK,
          rate_per_s: float | None = None) -> int:
    """Small random datagrams at ``host:target_port`` from ``source_ports`` sockets, round robin.

    Returns the bytes the victim sent back to those sockets (0: it answered none). Only the
    victim's are counted: a source port is a free one the kernel picked, and another process may
    still be sending to it for the socket that had it before (1629 bytes in one suite run, source not
    recorded: most likely a shim of a test beside this one, whose ground station had gone).
    Stops after ``datagrams`` or ``max_s``, then listens ``listen_s`` for late answers.
    ``rate_per_s``: at most that many a second (None: as fast as this process can send).
    """
    target = loopback(host, target_port)
    _bounded(datagrams, MAX_BURST, "datagrams")
    _bounded(source_ports, MAX_SOCKETS, "source_ports")
    rng = random.Random(seed)
    socks = [udp_socket() for _ in range(source_ports)]
    try:
        start = time.monotonic()
        back, stop = 0, start + max_s
        for i in range(datagrams):
            if time.monotonic() > stop:
                break
            if rate_per_s is not None and i % 64 == 0 and (ahead := i / rate_per_s - (time.monotonic() - start)) > 0:
                time.sleep(ahead)
            _send_quietly(socks[i % source_ports], rng.randbytes(payload_bytes), target)
            if i % 64 == 63:
                back += _bytes_waiting(socks, target)  # keep our own queues from overflowing
        return back + _listen(socks, listen_s, target)
    finally:
        for s in socks:
            s.close()


def flood_apart(target_port: int, **options: Any) -> int:
    """:func:`flood` from a process of its own; returns the same count.

    Flooding from the test's process would hold the interpreter lock the proxies' threads need
    and starve the paths it is not aimed at: vehicles were then lost for want of a frame the
    proxy had not forwarded, not for anything the controller did (the flood tests, 2-core CI).
    """
    here = os.path.dirname(os.path.abspath(__file__))
    code = ("import json, sys; sys.path.insert(0, sys.argv[1]); import impair; "
            "print(impair.flood(int(sys.argv[2]), **json.loads(sys.argv[3])))")
    done = subprocess.run([sys.executable, "-c", code, here, str(target_port), json.dumps(options)],
                          capture_output=True, text=True, check=True,
                          timeout=float(options.get("max_s", 5.0)) + float(options.get("listen_s", 0.3)) + 60.0)
    return int(done.stdout.split()[-1])


def spoof(target_port: int, frames: Iterable[bytes], *, repeat: int = 1, gap_s: float = 0.0,
          listen_s: float = 0.0, max_s: float = 5.0, host: str = LOOPBACK) -> Burst:
    """Send forged ``frames`` (e.g. from :func:`forged_position`) ``repeat`` times from a new port."""
    return _burst(target_port, list(frames) * repeat, gap_s=gap_s, listen_s=listen_s, max_s=max_s, host=host)


def replay(target_port: int, captured: Sequence[bytes], delay_s: float = 0.0, *, gap_s: float = 0.0,
           listen_s: float = 0.0, max_s: float = 10.0, host: str = LOOPBACK) -> Burst:
    """Send ``captured`` datagrams again, byte for byte, ``delay_s`` from now, from a new port."""
    if not 0.0 <= delay_s <= max_s:
        raise ValueError(f"delay_s must be in [0, {max_s}]")
    frames = list(captured)  # a snapshot: the capture may still be growing
    time.sleep(delay_s)
    return _burst(target_port, frames, gap_s=gap_s, listen_s=listen_s, max_s=max_s - delay_s, host=host)


def _burst(target_port: int, frames: list[bytes], *, gap_s: float, listen_s: float, max_s: float,
           host: str) -> Burst:
    """One socket, one datagram per frame, bounded; then listen for answers."""
    target = loopback(host, target_port)
    _bounded(len(frames), MAX_BURST, "frames")
    sock = udp_socket()
    try:
        sent, replies, stop = 0, [], time.monotonic() + max_s
        for frame in frames:
            if time.monotonic() > stop:
                break
            sent += _send_quietly(sock, frame, target)
            replies += [d for d, _ in drain(sock)]
            if gap_s:
                time.sleep(gap_s)
        replies += _listen_replies(sock, listen_s)
        return Burst(sent, sock.getsockname()[1], sum(map(len, replies)), tuple(replies))
    finally:
        sock.close()


def _bounded(n: int, limit: int, name: str) -> None:
    if not 0 <= n <= limit:
        raise ValueError(f"{name} must be in [0, {limit}], got {n}")


def _send_quietly(sock: socket.socket, data: bytes, target: tuple[str, int]) -> int:
    """1 if sent; 0 if the kernel refused (a full queue is part of being flooded)."""
    try:
        sock.sendto(data, target)
        return 1
    except OSError:
        return 0


def _bytes_waiting(socks: list[socket.socket], source: tuple[str, int]) -> int:
    """Bytes waiting on ``socks`` that ``source`` sent (the rest read and dropped)."""
    return sum(len(d) for s in socks for d, addr in drain(s) if addr[:2] == source)


def _listen(socks: list[socket.socket], seconds: float, source: tuple[str, int]) -> int:
    """Bytes from ``source`` arriving on ``socks`` within ``seconds``."""
    back, stop = _bytes_waiting(socks, source), time.monotonic() + seconds
    with selectors.DefaultSelector() as sel:
        for s in socks:
            sel.register(s, selectors.EVENT_READ, s)
        while (left := stop - time.monotonic()) > 0:
            for key, _ in sel.select(left):
                back += _bytes_waiting([key.data], source)
    return back


def _listen_replies(sock: socket.socket, seconds: float) -> list[bytes]:
    out, stop = [d for d, _ in drain(sock)], time.monotonic() + seconds
    with selectors.DefaultSelector() as sel:
        sel.register(sock, selectors.EVENT_READ)
        while (left := stop - time.monotonic()) > 0:
            if sel.select(left):
                out += [d for d, _ in drain(sock)]
    return out
