"""Connections to MAVLink systems, and routing of what they send by source ids.

A link is one transport: ``udpout:HOST:PORT`` (we send first, as to ArduPilot SITL
or the shim), ``udpin:HOST:PORT`` (we listen; several peers may share the port),
``tcp:HOST:PORT`` (ArduPilot SITL instance i is tcp:127.0.0.1:5760+10i) or a serial
device (``/dev/ttyUSB0[,baud]``). UDP keeps one parser per remote address, so two
vehicles on one port never corrupt each other's frames; every message is routed
by its source system id. The :class:`Router` reads every link in one I/O thread.
"""
from __future__ import annotations

import selectors
import socket
import threading
import time
from collections import defaultdict
from typing import Callable

from . import mav

GCS_SYSID, GCS_COMPID = 255, 190


def datagrams(sock: socket.socket, limit: int):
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


class UdpLink:
    """``udpout:`` or ``udpin:`` over one socket, a parser per peer address."""

    def __init__(self, spec: str, key: bytes | None = None, sysid: int = GCS_SYSID):
        kind, host, port = spec.split(":")
        self.spec = spec
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.peers: set[tuple] = set()
        if kind == "udpin":
            self.sock.bind((host, int(port)))
        else:
            self.sock.bind(("0.0.0.0" if host not in ("127.0.0.1", "localhost") else "127.0.0.1", 0))
            self.peers.add((socket.gethostbyname(host), int(port)))
        self.sock.setblocking(False)
        self.key = key
        self.encoder = _mavlink(sysid, key, sign=True)
        self._parsers: dict[tuple, object] = {}
        self.bad_frames = 0

    def fileno(self) -> int:
        return self.sock.fileno()

    def read(self) -> list:
        out = []
        for data, addr in datagrams(self.sock, 500):
            self.peers.add(addr)
            parser = self._parsers.get(addr)
            if parser is None:
                parser = self._parsers[addr] = _mavlink(GCS_SYSID, self.key, sign=False)
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "BAD_DATA":
                    self.bad_frames += 1
                else:
                    out.append(msg)
        return out

    def send(self, msg) -> bytes:
        buf = msg.pack(self.encoder)
        for addr in list(self.peers):
            try:
                self.sock.sendto(buf, addr)
            except OSError:
                pass
        return buf

    def close(self) -> None:
        self.sock.close()


class StreamLink:
    """``tcp:`` and serial devices through pymavlink's mavutil (one peer per stream)."""

    def __init__(self, spec: str, key: bytes | None = None, sysid: int = GCS_SYSID):
        from pymavlink import mavutil
        self.spec = spec
        device, _, baud = spec.partition(",")
        self.conn = mavutil.mavlink_connection(device, baud=int(baud or 57600), source_system=sysid,
                                               source_component=GCS_COMPID, dialect="ardupilotmega",
                                               autoreconnect=True)
        if key:
            self.conn.setup_signing(key, sign_outgoing=True)
        self.encoder = self.conn.mav
        self._lock = threading.Lock()

    def fileno(self) -> int:
        return self.conn.fd

    def read(self) -> list:
        out = []
        for _ in range(500):
            msg = self.conn.recv_msg()
            if msg is None:
                break
            if msg.get_type() != "BAD_DATA":
                out.append(msg)
        return out

    def send(self, msg) -> bytes:
        with self._lock:
            buf = msg.pack(self.encoder)
            self.conn.write(buf)
        return buf

    def close(self) -> None:
        self.conn.close()


def open_link(spec: str, key: bytes | None = None):
    """A link from a pymavlink-style connection string."""
    if spec.startswith(("udpout:", "udpin:")):
        return UdpLink(spec, key)
    return StreamLink(spec, key)


def _mavlink(sysid: int, key: bytes | None, sign: bool):
    m = mav.MAVLink(None, srcSystem=sysid, srcComponent=GCS_COMPID)
    m.robust_parsing = True
    if key:
        m.signing.secret_key = key
        if sign:
            m.signing.sign_outgoing = True
            m.signing.timestamp = int((time.time() - 1420070400) * 1e5)
    return m


class Router:
    """Reads every link in one thread; hands each message to the handler of its sysid.

    Also sends the ground station's HEARTBEAT on every link at 1 Hz, and remembers
    which link each system was last heard on, so that replies go back there.
    """

    def __init__(self, links: list, handler: Callable[[object, object], None], tlog=None):
        self.links = links
        self.handler = handler
        self.tlog = tlog
        self.link_of: dict[int, object] = {}
        self.heard: dict[int, int] = defaultdict(int)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="mavlink-io", daemon=True)
        self._sel = selectors.DefaultSelector()
        for link in links:
            self._sel.register(link, selectors.EVENT_READ, link)
        self._next_heartbeat = 0.0

    def start(self) -> None:
        self._heartbeat()
        self._thread.start()

    def _heartbeat(self) -> None:
        now = time.monotonic()
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + 1.0
            for link in self.links:
                self._log(link.send(link.encoder.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID,
                                                                  0, 0, mav.MAV_STATE_ACTIVE)))

    def _loop(self) -> None:
        while not self._stop.is_set():
            for key, _ in self._sel.select(0.05):
                link = key.data
                for msg in link.read():
                    self._log(msg.get_msgbuf())
                    sysid = msg.get_srcSystem()
                    self.link_of[sysid] = link
                    self.heard[sysid] += 1
                    self.handler(link, msg)
            self._heartbeat()

    def send(self, sysid: int, build: Callable[[object], object]) -> bool:
        """Send ``build(encoder)`` on the link ``sysid`` was heard on; False if never heard."""
        link = self.link_of.get(sysid)
        if link is None:
            return False
        self._log(link.send(build(link.encoder)))
        return True

    def _log(self, packet) -> None:
        if self.tlog is not None:
            self.tlog.write(packet)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        self._sel.close()
        for link in self.links:
            link.close()
        if self.tlog is not None:
            self.tlog.close()
