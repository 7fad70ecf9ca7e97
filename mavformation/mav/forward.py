"""Other ground stations on the same vehicles: ``run --out CONN``, as MAVProxy's ``--out``.

Every frame the router accepts from a vehicle or the target on its own link is
relayed to each output as it arrived (a signed frame stays signed; nothing is
re-packed). What a ground station sends on an output goes to the system it is
addressed to (``target_system``; 0 or none: every vehicle link), never into the
controller's own handlers, and the controller's own frames are not echoed to the
outputs. A ground station cannot starve the control loop: each output forwards at
most :data:`UP_FRAMES_PER_S` frames a second, and beyond that its socket is left
unread until the next second, whose backlog is then dropped, counted. While the
controller flies a vehicle, stream-rate requests to it (REQUEST_DATA_STREAM,
SET_MESSAGE_INTERVAL: MAVProxy sends them every 15 s) are held back, counted: they
would change the telemetry the controller steers by. Once the vehicle is taken by a
pilot or lost, they pass.

Outputs, as MAVProxy spells them for ``--out``: ``udpout:HOST:PORT`` and ``udp:HOST:PORT``
(we send there first), ``udpin:HOST:PORT`` (we listen and answer the last address heard),
``tcpin:HOST:PORT`` (we listen; every client gets everything), ``tcp:HOST:PORT`` (we connect).
"""
from __future__ import annotations

import selectors
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

from . import mav
from .links import LinkError, split_host_port

UP_FRAMES_PER_S = 200        # frames from one output forwarded per second of wall time
BACKLOG_DROP_LIMIT = 10_000  # datagrams (or reads) dropped at most per resume: bounded work
TCP_PENDING_MAX_BYTES = 1 << 16  # what a slow TCP client may owe before frames to it are dropped
CONNECT_TIMEOUT_S = 2.0
HELD_COMMANDS = frozenset({mav.MAV_CMD_SET_MESSAGE_INTERVAL})
OUTPUT_KINDS = ("udpout:", "udp:", "udpin:", "tcpin:", "tcp:")


class OutputError(ValueError):
    """An --out connection string that cannot be opened; the message names it."""


@dataclass
class OutputCounts:
    """One output's traffic: bytes each way, and what was not forwarded, by reason."""
    bytes_down: int = 0      # to the ground station: what the vehicles and the target sent
    bytes_up: int = 0        # from it, forwarded to a vehicle or the target
    frames_up: int = 0
    dropped_up: int = 0      # datagrams or reads beyond UP_FRAMES_PER_S: dropped unread
    held_up: int = 0         # stream-rate requests to a vehicle the controller flies
    unaddressed_up: int = 0  # to a system on none of the controller's links
    bad_frames_up: int = 0   # garbage, CRC
    foreign_up: int = 0      # udpout/udp: from an address other than the one we send to
    dropped_down_bytes: int = 0  # what a TCP client was too slow to take, or a send that failed


def _host_port(spec: str) -> tuple[str, str, int]:
    """KIND:HOST:PORT as the links read it; its error said as an --out error."""
    try:
        return split_host_port(spec)
    except LinkError as exc:
        raise OutputError(f"--out {exc}") from None


class _Peer:
    """One ground station's socket (a TCP client, or a UDP output's one socket): a parser each."""

    def __init__(self, sock: socket.socket):
        self.sock = sock
        self.parser = mav.MAVLink(None)   # no key: it only frames; the vehicle checks signatures
        self.parser.robust_parsing = True
        self.pending = b""                # TCP: what the kernel did not take yet


class Output:
    """One ``--out``: its sockets, what arrives on them, what is sent to them."""

    def __init__(self, spec: str):
        self.spec, self.counts = spec, OutputCounts()
        if not spec.startswith(OUTPUT_KINDS):
            raise OutputError(f"--out {spec}: expected udpout:, udp:, udpin:, tcpin: or tcp: HOST:PORT")
        kind, host, port = _host_port(spec)
        self.kind = kind
        self.listener: socket.socket | None = None        # tcpin
        self.peers: dict[int, _Peer] = {}                 # fileno -> peer
        self.send_to: tuple[str, int] | None = None       # UDP: where datagrams go
        try:
            self._open(kind, host, port)
        except OSError as exc:
            self.close()
            raise OutputError(f"--out {spec}: {exc.strerror or exc}") from None

    def _open(self, kind: str, host: str, port: int) -> None:
        if kind in ("udpout", "udp", "udpin"):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)  # a burst is counted, not lost unseen
            if kind == "udpin":
                sock.bind((host, port))
            else:
                self.send_to = (socket.gethostbyname(host), port)
                sock.bind(("127.0.0.1" if self.send_to[0].startswith("127.") else "0.0.0.0", 0))
            sock.setblocking(False)
            self.peers[sock.fileno()] = _Peer(sock)
        elif kind == "tcpin":
            self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.listener.bind((host, port))
            self.listener.listen(4)
            self.listener.setblocking(False)
        else:
            sock = socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S)
            sock.setblocking(False)
            self.peers[sock.fileno()] = _Peer(sock)

    def sockets(self) -> list[socket.socket]:
        return ([self.listener] if self.listener is not None else []) + [p.sock for p in self.peers.values()]

    def accept(self) -> socket.socket | None:
        """tcpin: a new client, or None."""
        assert self.listener is not None
        try:
            sock, _ = self.listener.accept()
        except OSError:
            return None
        sock.setblocking(False)
        self.peers[sock.fileno()] = _Peer(sock)
        return sock

    def read(self, fd: int) -> list[Any]:
        """The frames one socket holds now (one read or datagram), parsed; [] when it closed."""
        peer = self.peers[fd]
        try:
            data, addr = peer.sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError:
            data, addr = b"", None
        if self.kind in ("tcp", "tcpin") and not data:
            self.drop_peer(fd)
            return []
        if self.kind == "udpin":
            self.send_to = addr            # as MAVProxy's udpin: answer the last address heard
        elif self.kind in ("udpout", "udp") and addr != self.send_to:
            self.counts.foreign_up += 1
            return []
        msgs = [m for m in peer.parser.parse_buffer(data) or []]
        good = [m for m in msgs if m.get_type() != "BAD_DATA"]
        self.counts.bad_frames_up += len(msgs) - len(good)
        return good

    def discard(self, fd: int) -> int:
        """Drop what one socket holds, unread; how many datagrams or reads that was."""
        sock, n = self.peers[fd].sock, 0
        while n < BACKLOG_DROP_LIMIT:
            try:
                if not sock.recv(65535) and self.kind in ("tcp", "tcpin"):
                    self.drop_peer(fd)
                    break
            except OSError:
                break
            n += 1
        return n

    def drop_peer(self, fd: int) -> None:
        peer = self.peers.pop(fd, None)
        if peer is not None:
            peer.sock.close()

    def send(self, frame: bytes) -> None:
        """A frame to the ground station(s); never blocks."""
        for peer in list(self.peers.values()):
            if self.kind in ("tcp", "tcpin"):
                self._send_stream(peer, frame)
                continue
            if self.send_to is None:
                return                     # udpin: nobody has spoken yet
            try:
                peer.sock.sendto(frame, self.send_to)
                self.counts.bytes_down += len(frame)
            except OSError:
                self.counts.dropped_down_bytes += len(frame)

    def _send_stream(self, peer: _Peer, frame: bytes) -> None:
        if len(peer.pending) + len(frame) > TCP_PENDING_MAX_BYTES:
            self.counts.dropped_down_bytes += len(frame)
            return
        peer.pending += frame
        self.counts.bytes_down += len(frame)
        try:
            sent = peer.sock.send(peer.pending)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self.counts.dropped_down_bytes += len(peer.pending)
            peer.pending = b""
            return
        peer.pending = peer.pending[sent:]

    def close(self) -> None:
        for fd in list(self.peers):
            self.drop_peer(fd)
        if self.listener is not None:
            self.listener.close()


def target_of(msg: Any) -> int:
    """The system a ground station's message is addressed to; 0: everyone (or no target field)."""
    return int(getattr(msg, "target_system", 0) or 0)


def is_stream_request(msg: Any) -> bool:
    """A request that changes which telemetry a vehicle sends, and how often."""
    kind = msg.get_type()
    if kind == "REQUEST_DATA_STREAM":
        return True
    return kind in ("COMMAND_LONG", "COMMAND_INT") and msg.command in HELD_COMMANDS


class Forwarder:
    """Every ``--out``, served by a thread of its own.

    ``send_up(frame, target_sysid, kind)`` hands a ground station's frame to the router (False:
    no link carries that system); ``flown(sysid)`` says whether the controller still flies a
    vehicle, whose stream-rate requests are then held.
    """

    def __init__(self, specs: list[str] | tuple[str, ...], send_up: Callable[[bytes, int, str], bool],
                 flown: Callable[[int], bool]):
        self.send_up, self.flown = send_up, flown
        self.outputs: list[Output] = []
        try:
            for spec in specs:
                self.outputs.append(Output(spec))
        except OutputError:
            self.close()
            raise
        self._sel = selectors.DefaultSelector()
        self._budget: dict[int, int] = {}            # output index -> frames left this second
        self._paused: set[int] = set()               # outputs left unread until the second ends
        self._window_end = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="mavlink-forward", daemon=True)
        for k, out in enumerate(self.outputs):
            for sock in out.sockets():
                self._sel.register(sock, selectors.EVENT_READ, k)

    def start(self) -> None:
        if self.outputs:
            self._thread.start()

    def relay(self, frame: bytes) -> None:
        """A frame accepted from a vehicle or the target, to every output (from the router's thread)."""
        for out in self.outputs:
            out.send(frame)

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._new_window()
            try:
                events = self._sel.select(0.1)
            except (OSError, ValueError):
                return   # closed under us
            for key, _ in events:
                self._readable(key.data, key.fileobj)  # type: ignore[arg-type]

    def _new_window(self) -> None:
        """Each second: every output's budget back; a paused one's backlog dropped, counted, and read again."""
        now = time.monotonic()
        if now < self._window_end:
            return
        self._window_end = now + 1.0
        for k in sorted(self._paused):
            out = self.outputs[k]
            for fd in list(out.peers):
                out.counts.dropped_up += out.discard(fd)
            for sock in out.sockets():
                self._sel.register(sock, selectors.EVENT_READ, k)
        self._paused.clear()
        self._budget = {k: UP_FRAMES_PER_S for k in range(len(self.outputs))}

    def _readable(self, k: int, sock: socket.socket) -> None:
        out = self.outputs[k]
        if sock is out.listener:
            client = out.accept()
            if client is not None:
                self._sel.register(client, selectors.EVENT_READ, k)
            return
        fd = sock.fileno()
        if self._budget.get(k, 0) <= 0:
            self._pause(k)
            return
        msgs = out.read(fd)
        if fd not in out.peers:
            self._sel.unregister(sock)    # a TCP client that left
            return
        for msg in msgs:
            self._budget[k] -= 1
            self._up(out, msg)

    def _pause(self, k: int) -> None:
        """Over its budget: none of the output's sockets is read until the second ends."""
        if k in self._paused:
            return
        self._paused.add(k)
        for sock in self.outputs[k].sockets():
            self._sel.unregister(sock)

    def _up(self, out: Output, msg: Any) -> None:
        """One ground station's message to the system it is addressed to."""
        target = target_of(msg)
        if is_stream_request(msg) and (self.flown(target) if target else self.flown(0)):
            out.counts.held_up += 1
            return
        frame = bytes(msg.get_msgbuf())
        if not self.send_up(frame, target, msg.get_type()):
            out.counts.unaddressed_up += 1
            return
        out.counts.frames_up += 1
        out.counts.bytes_up += len(frame)

    def counts(self) -> dict[str, dict[str, int]]:
        return {out.spec: dict(vars(out.counts)) for out in self.outputs}

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        for out in self.outputs:
            out.close()
        if hasattr(self, "_sel"):
            self._sel.close()
