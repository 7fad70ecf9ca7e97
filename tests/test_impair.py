"""The impairment proxy and the attack helpers do what they say, on loopback.

Against a small UDP server of our own (not the shim), so that each test sees
exactly what crossed the path. Assertions are on counts and orderings; times
get generous bounds, since both cores may be busy with builds.
"""
from __future__ import annotations

import math
import os
import selectors
import socket
import statistics
import struct
import threading
import time
from collections import Counter
from typing import Callable

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from impair import (  # noqa: E402
    DOWN, HOLD_MAX_S, UP, Impairment, ImpairedPath, drain, flood, forge, forged_position, north_deg,
    relay_with_offset, replay, spoof, udp_socket,
)

LAT, LON = -35.3632621, 149.1652374  # CMAC, where ArduPilot SITL starts


# --------------------------------------------------------------------------- fixtures of our own

class UdpServer:
    """A loopback UDP server thread: records (time, bytes, addr) and answers ``reply(bytes)``."""

    def __init__(self, reply: Callable[[bytes], list[bytes]] | None = None, lifetime_s: float = 15.0):
        self.sock = udp_socket()
        self.port = self.sock.getsockname()[1]
        self.reply = reply or (lambda data: [])
        self.heard: list[tuple[float, bytes, tuple]] = []
        self.bytes_sent = 0
        self._stop = threading.Event()
        self._deadline = time.monotonic() + lifetime_s
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        with selectors.DefaultSelector() as sel:
            sel.register(self.sock, selectors.EVENT_READ)
            while not self._stop.is_set() and time.monotonic() < self._deadline:
                if sel.select(0.05):
                    for data, addr in drain(self.sock):
                        self._answer(data, addr)

    def _answer(self, data: bytes, addr: tuple) -> None:
        self.heard.append((time.monotonic(), data, addr))
        for out in self.reply(data):
            self.sock.sendto(out, addr)
            self.bytes_sent += len(out)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


def echo(data: bytes) -> list[bytes]:
    return [data]


@pytest.fixture
def servers():
    made: list[UdpServer] = []

    def make(reply=None) -> UdpServer:
        made.append(UdpServer(reply))
        return made[-1]
    yield make
    for s in made:
        s.close()


@pytest.fixture
def paths():
    made: list[ImpairedPath] = []

    def make(upstream_port: int, path_factory=ImpairedPath, **options) -> ImpairedPath:
        made.append(path_factory(("127.0.0.1", upstream_port), **options))
        return made[-1]
    yield make
    for p in made:
        p.close()


@pytest.fixture
def client():
    sock = udp_socket()
    yield sock
    sock.close()


def wait_until(predicate: Callable[[], bool], timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.002)
    return predicate()


def numbered(n: int, size: int = 12) -> list[bytes]:
    """Datagrams carrying their index first, padded to ``size``."""
    return [struct.pack("<I", i).ljust(size, b"x") for i in range(n)]


def index(data: bytes) -> int:
    return struct.unpack_from("<I", data)[0]


def send_paced(sock: socket.socket, payloads: list[bytes], port: int, arrived: Callable[[], int],
               batch: int = 50) -> None:
    """Send in batches, each once the last has arrived: no kernel queue overflows on a busy machine."""
    for start in range(0, len(payloads), batch):
        for data in payloads[start:start + batch]:
            sock.sendto(data, ("127.0.0.1", port))
        assert wait_until(lambda: arrived() >= min(start + batch, len(payloads))), "the proxy stopped reading"


def settled(path: ImpairedPath, direction: str = UP):
    """The counters once every datagram received has been forwarded or dropped (none in flight)."""
    def done() -> bool:
        c = path.counters(direction)
        return c.forwarded + c.dropped == c.received + c.duplicated
    assert wait_until(done), "datagrams still in flight"
    return path.counters(direction)


def receive(sock: socket.socket, n: int, timeout: float = 5.0) -> list[bytes]:
    """At least ``n`` datagrams (or what came within ``timeout``)."""
    out: list[bytes] = []
    deadline = time.monotonic() + timeout
    while len(out) < n and time.monotonic() < deadline:
        out += [d for d, _ in drain(sock)]
        time.sleep(0.002)
    return out


def idle(server: UdpServer, quiet_s: float = 0.2, timeout: float = 5.0) -> None:
    """Until ``server`` has heard nothing new for ``quiet_s``."""
    deadline, seen, since = time.monotonic() + timeout, -1, time.monotonic()
    while time.monotonic() < deadline:
        if len(server.heard) != seen:
            seen, since = len(server.heard), time.monotonic()
        elif time.monotonic() - since >= quiet_s:
            return
        time.sleep(0.01)


# --------------------------------------------------------------------------- plain forwarding

def test_forwards_each_datagram_whole_both_ways(servers, paths, client):
    server = servers(echo)
    path = paths(server.port)
    sent = [bytes([i % 256]) * (1 + 13 * i) for i in range(100)]  # 1..1288 bytes, never merged or split
    send_paced(client, sent, path.port, lambda: path.counters(UP).received, batch=10)
    assert receive(client, 100) == sent
    assert {addr for _, _, addr in server.heard} == {("127.0.0.1", path.upstream_side_port)}
    for direction in (UP, DOWN):
        c = path.counters(direction)
        assert (c.received, c.forwarded, c.dropped) == (100, 100, 0)
    assert path.connection_string == f"udpout:127.0.0.1:{path.port}"


# --------------------------------------------------------------------------- impairments

def test_loss_drops_its_share(servers, paths, client):
    server = servers()
    path = paths(server.port, up=Impairment(loss=0.3), seed=1)
    send_paced(client, numbered(2000), path.port, lambda: path.counters(UP).received)
    c = settled(path)
    assert c.received == 2000
    assert 0.26 <= c.dropped / c.received <= 0.34
    assert wait_until(lambda: len(server.heard) == c.forwarded == 2000 - c.dropped)


def test_same_seed_same_losses(servers, paths, client):
    def survivors(seed: int) -> set[int]:
        server = servers()
        path = paths(server.port, up=Impairment(loss=0.5), seed=seed)
        send_paced(client, numbered(200), path.port, lambda: path.counters(UP).received)
        forwarded = settled(path).forwarded
        assert wait_until(lambda: len(server.heard) == forwarded)
        return {index(d) for _, d, _ in server.heard}
    first = survivors(7)
    assert survivors(7) == first
    assert survivors(8) != first


def test_latency_delays_every_datagram(servers, paths, client):
    server = servers()
    path = paths(server.port, up=Impairment(latency_s=0.1))
    sent_at: dict[int, float] = {}
    for i, data in enumerate(numbered(30)):
        sent_at[i] = time.monotonic()
        client.sendto(data, ("127.0.0.1", path.port))
        time.sleep(0.01)
    assert wait_until(lambda: len(server.heard) == 30)
    delays = [t - sent_at[index(d)] for t, d, _ in server.heard]
    assert min(delays) >= 0.1 - 0.002  # never early: due 100 ms after the proxy heard it
    # late only by scheduling: 100 +- 20 ms when idle; a saturated core adds tens of ms to some
    assert statistics.median(delays) <= 0.14
    assert max(delays) <= 0.6


def test_jitter_reorders_some(servers, paths, client):
    server = servers()
    path = paths(server.port, up=Impairment(latency_s=0.06, jitter_s=0.05), seed=3)
    for data in numbered(200):
        client.sendto(data, ("127.0.0.1", path.port))
        time.sleep(0.001)
    assert wait_until(lambda: len(server.heard) == 200)
    order = [index(d) for _, d, _ in server.heard]
    assert sorted(order) == list(range(200))  # none lost, none duplicated
    late = sum(1 for a, b in zip(order, order[1:]) if b < a)
    assert late >= 10


def test_duplication_doubles_its_share(servers, paths, client):
    server = servers()
    path = paths(server.port, up=Impairment(duplicate=0.25), seed=4)
    send_paced(client, numbered(1000), path.port, lambda: path.counters(UP).received)
    c = settled(path)
    assert 0.20 <= c.duplicated / c.received <= 0.30
    assert wait_until(lambda: len(server.heard) == 1000 + c.duplicated == c.forwarded)
    copies = Counter(d for _, d, _ in server.heard)  # duplicates are the same bytes
    assert len(copies) == 1000
    assert sum(1 for n in copies.values() if n == 2) == c.duplicated
    assert max(copies.values()) == 2


def test_reorder_swaps_each_held_datagram_with_the_next(servers, paths, client):
    server = servers()
    path = paths(server.port, up=Impairment(reorder=1.0))
    send_paced(client, numbered(10), path.port, lambda: path.counters(UP).received, batch=1)
    assert wait_until(lambda: len(server.heard) == 10)
    assert [index(d) for _, d, _ in server.heard] == [1, 0, 3, 2, 5, 4, 7, 6, 9, 8]
    assert path.counters(UP).reordered == 5


def test_a_held_datagram_with_no_successor_still_goes(servers, paths, client):
    server = servers()
    path = paths(server.port, up=Impairment(reorder=1.0))
    client.sendto(b"alone", ("127.0.0.1", path.port))
    assert wait_until(lambda: len(server.heard) == 1, timeout=HOLD_MAX_S + 3.0)
    assert path.counters(UP).reordered == 0


def test_impairments_change_at_run_time(servers, paths, client):
    server = servers()
    path = paths(server.port)
    path.set(UP, loss=1.0)
    send_paced(client, numbered(20), path.port, lambda: path.counters(UP).received)
    assert path.counters(UP).dropped == 20
    path.set(UP, loss=0.0)
    send_paced(client, numbered(20), path.port, lambda: path.counters(UP).received)
    assert wait_until(lambda: len(server.heard) == 20)
    assert path.impairment(UP) == Impairment()
    with pytest.raises(TypeError):
        path.set(UP, lost=0.5)


def test_pause_cuts_one_direction_for_a_span(servers, paths, client):
    server = servers(echo)
    path = paths(server.port)
    path.pause(0.5, DOWN)
    send_paced(client, numbered(10), path.port, lambda: path.counters(UP).received)
    assert wait_until(lambda: path.counters(DOWN).dropped == 10)  # the server answered; nothing got back
    assert len(server.heard) == 10 and drain(client) == []
    time.sleep(0.55)
    send_paced(client, numbered(5), path.port, lambda: path.counters(UP).received)
    assert len(receive(client, 5)) == 5


def test_blackhole_cuts_until_lifted(servers, paths, client):
    server = servers(echo)
    path = paths(server.port)
    path.blackhole(True, UP)
    send_paced(client, numbered(5), path.port, lambda: path.counters(UP).received)
    assert path.counters(UP).dropped == 5 and server.heard == []
    path.blackhole(False, UP)
    send_paced(client, numbered(5), path.port, lambda: path.counters(UP).received)
    assert len(receive(client, 5)) == 5


# --------------------------------------------------------------------------- bounds and safety

def test_stops_by_itself_on_time_and_count(servers, paths, client):
    server = servers()
    short = paths(server.port, lifetime_s=0.2)
    assert wait_until(lambda: not short.running, timeout=3.0)
    few = paths(server.port, max_datagrams=5)
    for data in numbered(10):
        client.sendto(data, ("127.0.0.1", few.port))
    assert wait_until(lambda: not few.running, timeout=3.0)
    assert few.counters(UP).received <= 5


def test_close_stops_the_thread(servers):
    path = ImpairedPath(("127.0.0.1", servers().port))
    path.close()
    assert not path.running


def test_only_loopback():
    with pytest.raises(ValueError):
        ImpairedPath(("10.0.0.1", 14550))
    with pytest.raises(ValueError):
        flood(14550, 1, 1, host="192.0.2.1")
    with pytest.raises(ValueError):
        spoof(14550, [b"x"], host="192.0.2.1")


# --------------------------------------------------------------------------- attacks

def test_capture_then_replay_sends_the_same_bytes_from_another_port(servers, paths, client):
    server = servers(echo)
    path = paths(server.port, capture=True)
    frames = [forge(255, lambda m: m.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0), seq=i)
              for i in range(5)]
    send_paced(client, frames, path.port, lambda: path.counters(UP).received)
    assert receive(client, 5) == frames
    assert path.captured == frames
    heard_before = len(server.heard)
    burst = replay(server.port, path.captured, delay_s=0.05, listen_s=0.5)
    replayed = server.heard[heard_before:]
    assert [d for _, d, _ in replayed] == frames
    assert {addr[1] for _, _, addr in replayed} == {burst.source_port}
    assert burst.source_port not in (path.upstream_side_port, path.port)
    assert burst.sent == 5 and burst.bytes_back == sum(map(len, frames))


def test_flood_returns_what_the_victim_sent_back(servers):
    talker = servers(echo)
    back = flood(talker.port, datagrams=2000, source_ports=40, payload_bytes=16, listen_s=1.0)
    assert back > 0 and back == talker.bytes_sent
    assert len({addr for _, _, addr in talker.heard}) == 40
    silent = servers()
    assert flood(silent.port, datagrams=500, source_ports=10, listen_s=0.2) == 0
    assert len(silent.heard) > 0


def test_spoofed_frames_parse_as_the_chosen_system(servers):
    server = servers()
    frame = forged_position(7, LAT + north_deg(300), LON, 584.0, time_boot_ms=0xFFFFFF00)
    burst = spoof(server.port, [frame], repeat=3)
    assert burst.sent == 3
    assert wait_until(lambda: len(server.heard) == 3)
    for _, data, _ in server.heard:
        assert data[0] == mav.PROTOCOL_MARKER_V2 and not data[2] & mav.MAVLINK_IFLAG_SIGNED
        (msg,) = mav.MAVLink(None).parse_buffer(data)
        assert msg.get_type() == "GLOBAL_POSITION_INT"
        assert (msg.get_srcSystem(), msg.get_srcComponent()) == (7, 1)
        assert msg.time_boot_ms == 0xFFFFFF00
        assert msg.lat == round((LAT + 300 / 6371000 * 180 / math.pi) * 1e7)


def vehicle_telemetry(key: bytes) -> Callable[[bytes], list[bytes]]:
    """Answers a poke as the shim might: positions of systems 2 and 3, a heartbeat, one signed frame."""
    def position(enc, time_ms: int):
        return enc.global_position_int_encode(time_ms, int(LAT * 1e7), int(LON * 1e7), 584000, 100000,
                                              1500, -200, 10, 9000)

    def answer(_: bytes) -> list[bytes]:
        two, three = mav.MAVLink(None, 2, 1), mav.MAVLink(None, 3, 1)
        two.seq, three.seq = 41, 17
        mixed = (position(two, 1234).pack(two) + position(three, 1234).pack(three)
                 + two.heartbeat_encode(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4).pack(two))
        signer = mav.MAVLink(None, 2, 1)
        signer.signing.secret_key, signer.signing.sign_outgoing = key, True
        signer.signing.timestamp = 1
        return [bytes(mixed), bytes(position(signer, 5678).pack(signer)), b"\xfd garbage"]
    return answer


def test_relay_with_offset_moves_one_system_north(servers, paths, client):
    key = bytes(range(32))
    server = servers(vehicle_telemetry(key))
    relay = paths(server.port, path_factory=lambda up, **kw: relay_with_offset(up, sysid=2, north_m=300.0, **kw))
    client.sendto(b"poke", ("127.0.0.1", relay.port))
    got = receive(client, 3)
    original = vehicle_telemetry(key)(b"")
    assert len(got) == 3 and got[2] == original[2]  # what it cannot parse passes untouched
    expected_dlat = round(300 / 6371000 * 180 / math.pi * 1e7)  # 300 m north on a 6371 km sphere
    moved, untouched, heartbeat = mav.MAVLink(None).parse_buffer(got[0])
    before = mav.MAVLink(None).parse_buffer(original[0])
    assert moved.get_srcSystem() == 2 and moved.lat - before[0].lat == expected_dlat
    assert (moved.lon, moved.alt, moved.time_boot_ms, moved.vx, moved.get_seq()) == (
        before[0].lon, before[0].alt, 1234, 1500, 41)
    assert untouched.get_msgbuf() == before[1].get_msgbuf() and heartbeat.get_msgbuf() == before[2].get_msgbuf()
    (resigned,) = mav.MAVLink(None).parse_buffer(got[1])
    assert not got[1][2] & mav.MAVLINK_IFLAG_SIGNED  # re-packed without the key: unsigned
    assert resigned.lat - int(LAT * 1e7) == expected_dlat
    assert relay.counters(DOWN).rewritten == 2
    checker = mav.MAVLink(None)
    checker.signing.secret_key = key  # a keyed receiver refuses the relayed frame
    with pytest.raises(mav.MAVError):
        checker.parse_buffer(got[1])
