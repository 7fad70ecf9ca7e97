"""The link layer over real UDP sockets: who is answered, what is believed."""
from __future__ import annotations

import os
import socket
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from mavformation.mav.links import Router, Signing, UdpLink, open_link, signing_time_now  # noqa: E402
from mission_files import MISSIONS  # noqa: E402

KEY = bytes(range(32))


def udp(port: int = 0) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.settimeout(0.05)
    return s


def frame(sysid: int, key: bytes | None = None, n: int = 1, link_id: int = 0) -> list[bytes]:
    enc = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key:
        enc.signing.secret_key, enc.signing.sign_outgoing = key, True
        enc.signing.link_id, enc.signing.timestamp = link_id, signing_time_now()
    return [enc.heartbeat_encode(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 12, 4).pack(enc)
            for _ in range(n)]


def drain(link, seconds: float = 0.3) -> list:
    out, deadline = [], time.monotonic() + seconds
    while time.monotonic() < deadline:
        out += link.read()
        time.sleep(0.01)
    return out


def received(sock: socket.socket) -> int:
    n = 0
    while True:
        try:
            sock.recvfrom(65535)
            n += 1
        except (socket.timeout, BlockingIOError):
            return n


def test_udpout_hears_and_answers_only_its_endpoint():
    vehicle, stranger = udp(), udp()
    link = UdpLink(f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", Signing())
    here = link.sock.getsockname()
    stranger.sendto(frame(1)[0], here)
    vehicle.sendto(frame(1)[0], here)
    msgs = drain(link)
    assert len(msgs) == 1 and link.counts.foreign_datagrams == 1
    link.send(link.encoder.heartbeat_encode(6, 8, 0, 0, 4))
    assert received(vehicle) == 1 and received(stranger) == 0


def test_udpin_answers_each_system_at_the_first_address_only():
    link = UdpLink("udpin:127.0.0.1:0", Signing(), expected={1, 2})
    port = link.sock.getsockname()[1]
    v1, v2, impostor = udp(), udp(), udp()
    flooders = [udp() for _ in range(20)]
    v1.sendto(frame(1)[0], ("127.0.0.1", port))
    v2.sendto(frame(2)[0], ("127.0.0.1", port))
    drain(link, 0.2)
    for f in flooders:  # garbage, and a valid frame from a system the link does not carry
        f.sendto(os.urandom(40), ("127.0.0.1", port))
        f.sendto(frame(7)[0], ("127.0.0.1", port))
    impostor.sendto(frame(1)[0], ("127.0.0.1", port))  # vehicle 1's id from another address
    later = drain(link, 0.3)
    assert later == [] and link.counts.foreign_datagrams == 41
    link.send(link.encoder.heartbeat_encode(6, 8, 0, 0, 4))          # a broadcast: each peer once
    link.send(link.encoder.command_long_encode(1, 1, 176, 0, 1, 12, 0, 0, 0, 0, 0), sysid=1)
    assert received(v1) == 2 and received(v2) == 1
    assert received(impostor) == 0 and sum(received(f) for f in flooders) == 0


def test_udpin_latest_policy_follows_a_system_to_its_new_address():
    link = UdpLink("udpin:127.0.0.1:0", Signing(), expected={1}, policy="latest")
    port = link.sock.getsockname()[1]
    old, new = udp(), udp()
    old.sendto(frame(1)[0], ("127.0.0.1", port))
    drain(link, 0.2)
    new.sendto(frame(1)[0], ("127.0.0.1", port))
    drain(link, 0.2)
    link.send(link.encoder.command_long_encode(1, 1, 176, 0, 1, 12, 0, 0, 0, 0, 0), sysid=1)
    assert received(new) == 1 and received(old) == 0


def test_signed_frames_replayed_from_another_address_are_refused():
    signing = Signing(KEY)
    link = UdpLink("udpin:127.0.0.1:0", signing, expected={1})
    port = link.sock.getsockname()[1]
    vehicle, replayer = udp(), udp()
    captured = frame(1, KEY, n=5)
    for f in captured:
        vehicle.sendto(f, ("127.0.0.1", port))
    assert len(drain(link)) == 5
    for f in captured:   # the same bytes from a new port: not a peer, and not new either
        replayer.sendto(f, ("127.0.0.1", port))
    assert drain(link) == []
    # a second link sharing the signing state (another vehicle's port) refuses them too
    other = UdpLink("udpout:127.0.0.1:1", signing)
    other.fixed_peer = replayer.getsockname()
    for f in captured:
        replayer.sendto(f, other.sock.getsockname())
    assert drain(other) == [] and other.counts.bad_signature == 5


def test_a_forged_frame_cannot_poison_the_replay_state():
    signing = Signing(KEY)
    vehicle = udp()
    link = UdpLink(f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", signing)
    here = link.sock.getsockname()
    # a frame with a wrong key and a timestamp a day ahead: pymavlink alone would record that
    # timestamp and then refuse every genuine frame as a replay
    enc = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    enc.signing.secret_key, enc.signing.sign_outgoing = bytes(32), True
    enc.signing.timestamp = signing_time_now() + 86400 * 100_000
    vehicle.sendto(enc.heartbeat_encode(1, 3, 0, 0, 4).pack(enc), here)
    for f in frame(1, KEY, n=3):
        vehicle.sendto(f, here)
    assert len(drain(link)) == 3 and link.counts.bad_signature == 1


def test_unsigned_frames_are_counted_by_the_system_they_claim():
    vehicle = udp()
    link = UdpLink(f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", Signing(KEY))
    for f in frame(3, n=4):
        vehicle.sendto(f, link.sock.getsockname())
    assert drain(link) == [] and link.counts.unsigned == 4 and link.counts.unsigned_by_sysid[3] == 4


def test_router_delivers_a_system_only_from_its_own_link():
    a, b = udp(), udp()
    links = {spec: open_link(spec, Signing()) for spec in
             (f"udpout:127.0.0.1:{a.getsockname()[1]}", f"udpout:127.0.0.1:{b.getsockname()[1]}")}
    spec_a, spec_b = sorted(links)
    if links[spec_a].fixed_peer[1] != a.getsockname()[1]:
        spec_a, spec_b = spec_b, spec_a
    got = []
    router = Router(links, {1: spec_a, 2: spec_b}, lambda msg, wall, sysid: got.append(msg.get_srcSystem()))
    router.start()
    try:
        a.sendto(frame(1)[0], links[spec_a].sock.getsockname())
        a.sendto(frame(2)[0], links[spec_a].sock.getsockname())   # vehicle 2 on vehicle 1's link
        b.sendto(frame(2)[0], links[spec_b].sock.getsockname())
        deadline = time.monotonic() + 2.0
        while len(got) < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.1)
    finally:
        router.close()
    assert sorted(got) == [1, 2] and router.counts.misrouted[2] == 1
    assert router.heard_on[spec_a][2] == 1


def _two_vehicle_router(a: socket.socket, b: socket.socket,
                        handler=lambda msg, wall, sysid: None) -> tuple[Router, str, str]:
    links = {spec: open_link(spec, Signing()) for spec in
             (f"udpout:127.0.0.1:{a.getsockname()[1]}", f"udpout:127.0.0.1:{b.getsockname()[1]}")}
    spec_a, spec_b = sorted(links)
    if links[spec_a].fixed_peer[1] != a.getsockname()[1]:
        spec_a, spec_b = spec_b, spec_a
    return Router(links, {1: spec_a, 2: spec_b}, handler), spec_a, spec_b


def _timesync(enc):
    return enc.timesync_encode(0, 7)


def timesyncs(sock: socket.socket) -> list[bytes]:
    """The TIMESYNC frames waiting on ``sock`` (the router's own 1 Hz HEARTBEAT left out)."""
    parser, out = mav.MAVLink(None), []
    sock.settimeout(0.0)
    while True:
        try:
            data = sock.recvfrom(65535)[0]
        except (socket.timeout, BlockingIOError):
            return out
        if parser.parse_buffer(data)[0].get_type() == "TIMESYNC":
            out.append(data)


def test_a_batch_is_held_until_its_end_then_sent_by_the_io_thread_in_order():
    """Inside router.batch() sends are held, not sent; at its end the I/O thread packs and sends them,
    each to its own system's link, in the order they were made, with rising sequence numbers."""
    a, b = udp(), udp()
    router, spec_a, spec_b = _two_vehicle_router(a, b)
    router.start()
    try:
        with router.batch():
            for sysid in (1, 2, 1):
                assert router.send(sysid, _timesync)
            time.sleep(0.2)  # nothing may leave while the batch is open
            assert timesyncs(a) == [] and timesyncs(b) == []
        deadline, got_a, got_b = time.monotonic() + 2.0, [], []
        while (len(got_a) < 2 or not got_b) and time.monotonic() < deadline:
            got_a += timesyncs(a)
            got_b += timesyncs(b)
            time.sleep(0.01)
    finally:
        router.close()
    assert len(got_a) == 2 and len(got_b) == 1 and router.batches_sent == 1
    parser = mav.MAVLink(None)
    seqs = [parser.parse_buffer(f)[0].get_seq() for f in got_a]
    assert seqs[1] == (seqs[0] + 1) % 256  # packed in order on link a's encoder
    assert router.traffic[1][("up", "TIMESYNC")] == 2 * len(got_a[0])


def test_a_held_send_that_cannot_be_packed_is_raised_to_the_sender_not_in_the_io_thread():
    """Packed by the I/O thread, a bad message (a TIMESYNC stamp past int64) must not end that
    thread, which every vehicle's telemetry needs: the next send still goes out, and the sender
    hears of the failure when it asks, once."""
    a, b = udp(), udp()
    router, _, _ = _two_vehicle_router(a, b)
    router.start()
    try:
        with router.batch():
            router.send(1, lambda enc: enc.timesync_encode(0, 2**70))
            router.send(1, _timesync)
        with router.batch():
            router.send(1, _timesync)
        deadline, got = time.monotonic() + 2.0, []
        while len(got) < 2 and time.monotonic() < deadline:
            got += timesyncs(a)
            time.sleep(0.01)
        assert len(got) == 2 and router._thread.is_alive()
        with pytest.raises(RuntimeError, match="could not pack 1 held send"):
            router.raise_pack_failures()
        router.raise_pack_failures()   # said once
    finally:
        router.close()


def test_a_frame_sent_at_once_during_a_batch_leaves_after_the_frames_held_before_it():
    """Another thread's frame on the same link (the I/O thread's heartbeat, a command) while a
    batch holds frames: the held ones go first, so frames leave in the order they were packed
    (a signed frame after a later-signed one is refused by its receiver as a replay)."""
    import threading
    a, b = udp(), udp()
    router, _, _ = _two_vehicle_router(a, b)
    try:
        with router.batch():
            router.send(1, _timesync)
            router.send(1, _timesync)
            other = threading.Thread(target=router.send, args=(1, lambda enc: enc.timesync_encode(0, 9)))
            other.start()
            other.join()
        got = timesyncs(a)
    finally:
        router.close()
    parser = mav.MAVLink(None)
    msgs = [parser.parse_buffer(f)[0] for f in got]
    assert [m.ts1 for m in msgs] == [7, 7, 9]
    assert [m.get_seq() for m in msgs] == sorted(m.get_seq() for m in msgs)


def test_while_a_tick_runs_nothing_is_read_and_its_held_sends_leave_before_the_next_read():
    """Inside router.aside() the I/O thread reads nothing: what vehicles send waits in the sockets.
    When the tick ends, the sends it held leave before anything more is read, even with reads
    already due: behind them, they were still waiting when the next tick wanted the send lock."""
    import select
    a, b = udp(), udp()
    got = []   # (sysid, whether vehicle 2's setpoint had arrived when this one was read)
    router, spec_a, spec_b = _two_vehicle_router(
        a, b, lambda msg, wall, sysid: got.append((msg.get_srcSystem(), bool(select.select([b], [], [], 0)[0]))))
    router.start()
    try:
        time.sleep(0.1)
        timesyncs(b)   # the router's first heartbeat
        with router.aside():
            for data in frame(1, n=20):
                a.sendto(data, router.links[spec_a].sock.getsockname())
            b.sendto(frame(2)[0], router.links[spec_b].sock.getsockname())
            time.sleep(0.3)
            assert got == []   # the I/O thread has seen them ready, and stands aside
            with router.batch():
                router.send(2, _timesync)
        deadline = time.monotonic() + 2.0
        while len(got) < 21 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        router.close()
    assert sorted(sysid for sysid, _ in got) == [1] * 20 + [2]
    assert got[0] == (1, True)   # the held setpoint was out before the first frame was read


def test_from_just_before_a_tick_is_due_nothing_is_read_until_it_has_run():
    """router.ahead_of(T): from AHEAD_S before T the I/O thread reads nothing until the tick has
    ended (its aside() block), so a tick that wakes finds the GIL free; then it reads on. A tick
    that never comes holds it up for TICK_WAIT_S at most."""
    from mavformation.mav.router import AHEAD_S, TICK_WAIT_S
    a, b = udp(), udp()
    got = []
    router, spec_a, _ = _two_vehicle_router(a, b, lambda msg, wall, sysid: got.append(time.monotonic()))
    router.start()
    try:
        time.sleep(0.1)
        router.ahead_of(time.monotonic() + AHEAD_S)   # due now, less than nothing ahead
        sent = time.monotonic()
        a.sendto(frame(1)[0], router.links[spec_a].sock.getsockname())
        time.sleep(0.3 * TICK_WAIT_S)
        assert got == []   # standing aside: the tick is due and has not run
        with router.aside():
            pass   # the tick
        deadline = time.monotonic() + 2.0
        while not got and time.monotonic() < deadline:
            time.sleep(0.005)
        assert len(got) == 1 and got[0] - sent >= 0.3 * TICK_WAIT_S
        got.clear()
        router.ahead_of(time.monotonic())   # a tick due that never runs
        sent = time.monotonic()
        a.sendto(frame(1)[0], router.links[spec_a].sock.getsockname())
        deadline = time.monotonic() + 2.0
        while not got and time.monotonic() < deadline:
            time.sleep(0.005)
        assert len(got) == 1 and 0.5 * TICK_WAIT_S <= got[0] - sent < 10 * TICK_WAIT_S
    finally:
        router.close()


def test_an_undeferred_batch_sends_in_the_caller_before_it_returns():
    """Lock-step: the world may step as soon as the tick returns, so its setpoints leave first."""
    a, b = udp(), udp()
    router, _, _ = _two_vehicle_router(a, b)
    router.start()
    try:
        with router.batch(defer=False):
            router.send(2, _timesync)
        time.sleep(0.05)
        assert len(timesyncs(b)) == 1 and timesyncs(a) == []
    finally:
        router.close()


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_tcpin_listens_and_a_ground_station_link_connects_to_it():
    """``tcpin:`` as pymavlink means it: the controller listens; a vehicle (here a plain TCP
    client speaking MAVLink bytes) connects, is heard, and is answered on that connection."""
    port = free_tcp_port()
    link = open_link(f"tcpin:127.0.0.1:{port}", Signing(None))
    try:
        client = socket.create_connection(("127.0.0.1", port), timeout=2.0)
        deadline = time.monotonic() + 3.0
        heard: list = []
        while not heard and time.monotonic() < deadline:
            client.sendall(frame(7)[0])
            heard = [m for m in drain(link, 0.2) if m.get_type() == "HEARTBEAT"]
        assert heard and heard[0].get_srcSystem() == 7
        link.send(link.encoder.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 4))
        parser = mav.MAVLink(None)
        back = [m for m in parser.parse_buffer(client.recv(4096)) or [] if m.get_type() == "HEARTBEAT"]
        assert back and back[0].type == mav.MAV_TYPE_GCS
        client.close()
    finally:
        link.close()


def test_every_pymavlink_connection_kind_is_a_mission_link(tmp_mission):
    """The mission's links: take the strings pymavlink takes (and still refuse others)."""
    from mavformation.mission import MissionError, load_mission
    base = (MISSIONS / "fixed-wing" / "cyclic-three.yaml").read_text()
    text = base + ("links: {1: 'tcpin:0.0.0.0:5760', 2: 'udpbcast:192.168.1.255:14550', 3: 'mcast:', "
                   "target: 'udp:0.0.0.0:14550'}\n")
    m = load_mission(tmp_mission(text))
    assert m.links[1] == "tcpin:0.0.0.0:5760" and m.links[3] == "mcast:"
    try:
        load_mission(tmp_mission(base + "links: {1: 'ws://x:1'}\n"))
    except MissionError as exc:
        assert "links.1: expected a connection string (udpout:HOST:PORT" in str(exc) and "tcpin:" in str(exc)
    else:
        raise AssertionError("a ws:// link was accepted")
