"""The shim's fast telemetry path sends pymavlink's bytes, frame for frame.

sitl_shim.wire frames payloads itself and sitl_shim.telemetry packs the streamed messages
from the fleet's arrays (docs/speed.md: pymavlink's per-message objects were the shim's
cost at 250 vehicles). Every frame must stay what pymavlink made of ``World._telemetry``'s
message: the same trimmed payload, sequence number, CRC and signature. Checked here against
pymavlink itself, over random field values and random fleet states, signed and not.
"""
import math
import socket
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20.ardupilotmega import _x25crc_slow

from sitl_shim import wire
from sitl_shim.autopilot import BACKGROUND, TELEMETRY, background_message
from sitl_shim.mavlink import mav
from sitl_shim.world import build_world
from mavformation.mission import load_mission

KEY = bytes(range(32))
SETTINGS = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def twin_links(sysid: int, compid: int, seq: int, key: bytes | None, timestamp: int = 0, link_id: int = 0):
    """Two pymavlink links in the same state: one packs with pymavlink, one is framed by wire."""
    links = []
    for _ in range(2):
        link = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        link.seq = seq
        if key:
            link.signing.secret_key, link.signing.sign_outgoing = key, True
            link.signing.link_id, link.signing.timestamp = link_id, timestamp
        links.append(link)
    return links


def sent(msg, link) -> bytes:
    """``msg`` as pymavlink's ``MAVLink.send`` frames it: packed, then the sequence number moves on."""
    buf = msg.pack(link)
    link.seq = (link.seq + 1) % 256
    return buf


@given(st.binary(max_size=300), st.integers(0, 0xFFFF))
@SETTINGS
def test_both_crcs_are_pymavlinks_x25(data, start):
    crc = _x25crc_slow()
    crc.crc = start
    crc.accumulate(data)
    assert wire.crc_mcrf4xx_hqx(data, start) == crc.crc
    assert wire.crc_mcrf4xx(data, start) == crc.crc


def field_values(cls):
    """A strategy for every field of pymavlink message class ``cls``, in wire order."""
    ranges = {"B": (0, 2**8 - 1), "b": (-2**7, 2**7 - 1), "H": (0, 2**16 - 1), "h": (-2**15, 2**15 - 1),
              "I": (0, 2**32 - 1), "i": (-2**31, 2**31 - 1), "Q": (0, 2**64 - 1), "q": (-2**63, 2**63 - 1)}
    out = []
    for code in cls.unpacker.format[1:]:
        if code in ranges:
            lo, hi = ranges[code]
            out.append(st.one_of(st.just(0), st.integers(lo, hi)))  # zeros: the payload's tail is cut
        elif code == "f":
            out.append(st.floats(width=32, allow_nan=False))
        else:
            out.append(st.floats(allow_nan=False))
    return st.tuples(*out)


STREAMED = [mav.mavlink_map[m] for m in TELEMETRY] + [mav.MAVLink_heartbeat_message]


@pytest.mark.parametrize("cls", STREAMED, ids=lambda c: c.msgname)
@given(data=st.data(), sysid=st.integers(1, 255), compid=st.integers(0, 255), seq=st.integers(0, 255),
       signed=st.booleans(), timestamp=st.integers(0, 2**48 - 2), link_id=st.integers(0, 255))
@SETTINGS
def test_a_frame_is_pymavlinks_frame(cls, data, sysid, compid, seq, signed, timestamp, link_id):
    values = data.draw(field_values(cls))
    ours, theirs = twin_links(sysid, compid, seq, KEY if signed else None, timestamp, link_id)
    msg = cls(*(values[cls.ordered_fieldnames.index(name)] for name in cls.fieldnames))
    packer = wire.Packer(cls)
    assert wire.frame(ours, packer.msg_id, packer.crc_extra, packer.payload(*values)) == sent(msg, theirs)
    assert ours.signing.timestamp == theirs.signing.timestamp and ours.seq == theirs.seq == (seq + 1) % 256


@pytest.mark.parametrize("msg_id", sorted(BACKGROUND), ids=lambda m: BACKGROUND[m])
@pytest.mark.parametrize("signed", [False, True])
def test_a_constant_payload_frames_as_pymavlink_packs_it(msg_id, signed):
    ours, theirs = twin_links(7, 1, 0, KEY if signed else None, 12345)
    packer = wire.Packer(mav.mavlink_map[msg_id])
    payload = wire.payload_of(background_message(msg_id))
    for _ in range(3):  # the signing timestamp and the sequence number move on alike
        assert wire.frame(ours, packer.msg_id, packer.crc_extra, payload) == sent(background_message(msg_id), theirs)


def test_an_all_zero_payload_keeps_one_byte_as_pymavlink_does():
    ours, theirs = twin_links(1, 1, 0, None)
    packer = wire.Packer(mav.MAVLink_system_time_message)
    assert wire.frame(ours, packer.msg_id, packer.crc_extra, packer.payload(0, 0)) == \
        sent(mav.MAVLink_system_time_message(0, 0), theirs)


def worlds():
    """An ArduPlane ring and a PX4 mission (its GPS time is UTC), signed and not."""
    return [(None, None), (None, KEY), ("missions/fixed-wing/cyclic-three-px4.yaml", KEY)]


def fleet_state():
    angle = st.one_of(st.floats(-20.0, 20.0), st.sampled_from([0.0, -0.0, math.pi, -math.pi, 2 * math.pi,
                                                               math.nextafter(math.pi, 0), 1e-300]))
    return st.fixed_dictionaries({
        "x_m": st.floats(-60_000, 60_000), "y_m": st.floats(-60_000, 60_000), "alt_m": st.floats(-500, 8000),
        "heading_rad": angle, "bank_rad": st.floats(-1.5, 1.5), "pitch_rad": angle.map(lambda a: a / 30),
        "airspeed_mps": st.floats(0, 80), "throttle": st.floats(0, 1), "throttle_direct": st.booleans(),
        "bank_rate_rps": st.floats(-10, 10), "pitch_rate_rps": st.floats(-10, 10), "yaw_rate_rps": st.floats(-10, 10),
        "eas2tas": st.floats(0.5, 2.0)})


@pytest.mark.parametrize("mission,key", worlds())
@given(states=st.lists(fleet_state(), min_size=3, max_size=3), wind=st.tuples(st.floats(-20, 20), st.floats(-20, 20)),
       t_s=st.floats(0, 100_000), seq=st.integers(0, 255))
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_streamed_telemetry_is_telemetrys_message_packed_by_pymavlink(mission, key, states, wind, t_s, seq):
    world = build_world(load_mission(mission) if mission else None, 3, base_port=0, key=key, wind=wind,
                        utc_start_s=1_800_000_000.0)
    try:
        for field in states[0]:
            getattr(world.fleet, field)[:] = [s[field] for s in states]
        world.t_s = t_s
        for k, (plane, ep) in enumerate(zip(world.planes, world.endpoints)):
            frames_out: list[bytes] = []
            ep._transmit_all = frames_out.extend
            ep.link.seq = seq
            ref = twin_links(ep.sysid, ep.compid, seq, key, ep.link.signing.timestamp)[0]
            for msg_id in list(TELEMETRY) + sorted(BACKGROUND):
                for _ in range(2):  # twice: the second with the next sequence number
                    ep.send_payloads([world._packed(k, plane, msg_id, ep, [])])
                    assert frames_out.pop() == sent(world._telemetry(k, msg_id, ref), ref), mav.mavlink_map[msg_id].msgname
    finally:
        for ep in world.endpoints + [rv.ep for rv in world.rovers]:
            ep.close()


def run_and_record(skip: bool, changes: list, key: bytes | None, ticks: int = 250) -> list[bytes]:
    """Every frame a world sends in ``ticks`` ticks, with interval ``changes`` (tick, plane, msg, s)
    made as a client's SET_MESSAGE_INTERVAL makes them; ``skip=False`` works out every plane's
    intervals at every tick, as the shim did before it skipped planes with nothing due."""
    world = build_world(None, 4, base_port=0, key=key, utc_start_s=1_800_000_000.0)
    sent: list[bytes] = []
    for ep in world.endpoints + [rv.ep for rv in world.rovers]:
        ep._transmit_all = sent.extend
        ep.link.signing.timestamp = 1000
    try:
        for tick in range(ticks):
            for when, k, msg_id, interval in changes:
                if when == tick:
                    world.planes[k].intervals_s[msg_id] = interval
            if not skip:
                world._next_due = [-math.inf] * len(world.planes)
            world.step()
            world.emit()
    finally:
        for ep in world.endpoints + [rv.ep for rv in world.rovers]:
            ep.close()
    return sent


@given(st.lists(st.tuples(st.integers(0, 249), st.integers(0, 3), st.sampled_from(sorted(TELEMETRY) + sorted(BACKGROUND)),
                          st.one_of(st.none(), st.sampled_from([0.0, 0.02, 0.05, 0.1, 0.3, 1.0, 2.5]))),
                max_size=12), st.booleans())
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_skipping_planes_with_nothing_due_sends_the_same_frames(changes, signed):
    key = KEY if signed else None
    assert run_and_record(True, changes, key) == run_and_record(False, changes, key)


@pytest.mark.parametrize("loss,latency_s", [(0.3, 0.0), (0.3, 0.2)])
def test_through_an_impairment_packed_payloads_fare_as_messages_do(loss, latency_s):
    """Each message its own draw of the radio's loss, in order, and the same delay."""
    import random

    from sitl_shim.network import Endpoint, Impairment
    eps = [Endpoint(5, 1, 0, KEY), Endpoint(5, 1, 0, KEY)]
    sent: list[list[bytes]] = [[], []]
    for ep, out in zip(eps, sent):
        ep.impair = Impairment(loss, latency_s, random.Random(4))
        ep.link.signing.timestamp = 77
        ep._transmit_all = out.extend
    packer = wire.Packer(mav.MAVLink_system_time_message)
    try:
        for i in range(40):
            eps[0].send_payloads([(packer, packer.payload(i, 2 * i)), (packer, packer.payload(0, i))])
            eps[1].send(mav.MAVLink_system_time_message(i, 2 * i))
            eps[1].send(mav.MAVLink_system_time_message(0, i))
            for ep in eps:
                ep.due(i * 0.1)
        assert sent[0] == sent[1] and 0 < len(sent[0]) < 80
    finally:
        for ep in eps:
            ep.close()


@pytest.mark.parametrize("signed", [False, True])
def test_sequence_numbers_rise_by_one_a_frame_and_across_a_dead_radio(signed):
    """As ArduPilot's: every frame a system sends takes the next sequence number (mod 256), and
    frames sent into a muted radio take theirs too, so the receiver sees the gap as loss."""
    world = build_world(None, 1, base_port=0, key=KEY if signed else None)
    try:
        ep, plane = world.endpoints[0], world.planes[0]
        got: list[bytes] = []
        ep._transmit_all = got.extend
        ep.link.seq = 250
        items = [world._packed(0, plane, m, ep, []) for m in sorted(BACKGROUND)[:4]]
        ep.send_payloads(items)               # 250..253
        ep.muted = True
        ep.send_payloads(items[:2])           # 254, 255: never arrive
        ep.send(plane.heartbeat(ep.link))     # 0: never arrives
        ep.muted = False
        ep.send(plane.heartbeat(ep.link))     # 1
        ep.send_payloads(items[:1])           # 2
        parser = mav.MAVLink(None)
        if signed:
            parser.signing.secret_key = KEY
        assert [parser.parse_buffer(f)[0].get_seq() for f in got] == [250, 251, 252, 253, 1, 2]
    finally:
        for e in world.endpoints + [rv.ep for rv in world.rovers]:
            e.close()


# ----- reading: the controller's setpoints, without pymavlink's parser ------------------------
def setpoint_frame(data, sysid: int, compid: int, seq: int, target: int) -> bytes:
    link = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    link.seq = seq
    f = st.floats(width=32, allow_nan=True, allow_infinity=True)
    q = [data.draw(f) for _ in range(4)]
    rates = [data.draw(f) for _ in range(4)]
    msg = link.set_attitude_target_encode(data.draw(st.integers(0, 2**32 - 1)), target, data.draw(st.integers(0, 255)),
                                          data.draw(st.integers(0, 255)), q, *rates)
    return bytes(msg.pack(link))


def datagram(data) -> tuple[bytes, bool]:
    """A setpoint as a ground station sends it, or damaged, grown, signed, doubled or another
    message; and whether it is a single clean setpoint (the fast path must take those)."""
    good = setpoint_frame(data, data.draw(st.integers(1, 255)), data.draw(st.integers(0, 255)),
                          data.draw(st.integers(0, 255)), data.draw(st.sampled_from([0, 1, 2])))
    cls = mav.MAVLink_set_attitude_target_message
    kind = data.draw(st.sampled_from(["clean", "flip", "cut", "grown", "signed flag", "two", "garbage first",
                                      "heartbeat", "v1"]))
    if kind == "clean":
        return good, True
    if kind == "flip":
        at = data.draw(st.integers(0, len(good) - 1))
        return good[:at] + bytes((good[at] ^ data.draw(st.integers(1, 255)),)) + good[at + 1:], False
    if kind == "cut":
        return good[:data.draw(st.integers(0, len(good) - 1))], False
    if kind == "grown":  # a newer dialect's extension (thrust_body): longer than this one reads
        link = mav.MAVLink(None, srcSystem=good[5], srcComponent=good[6])
        link.seq = good[4]
        grown = good[10:-2].ljust(cls.unpacker.size, b"\0") + data.draw(st.binary(min_size=1, max_size=12))
        return wire.frame(link, cls.id, cls.crc_extra, grown), True
    if kind == "signed flag":
        return good[:2] + bytes((good[2] | 1,)) + good[3:] + bytes(13), False
    if kind == "two":
        return good + good, False
    if kind == "garbage first":
        return data.draw(st.binary(min_size=1, max_size=5)) + good, False
    if kind == "heartbeat":
        link = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        return bytes(link.heartbeat_encode(6, 8, 0, 0, 4).pack(link)), False
    link = mav.MAVLink(None, srcSystem=255, srcComponent=190)  # MAVLink 1
    return bytes(link.set_attitude_target_encode(1, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(link, force_mavlink1=True)), False


def as_read(msg) -> tuple:
    """Everything of a message that MAVLink.decode sets (repr: NaN equals NaN)."""
    h, payload = msg._header, msg._payload   # an unknown message id (a flipped byte) has no payload
    return (msg.get_type(), repr(msg.to_dict()), msg._signed, bytes(msg._msgbuf),
            None if payload is None else bytes(payload), msg._crc,
            (h.msgId, h.incompat_flags, h.compat_flags, h.mlen, h.seq, h.srcSystem, h.srcComponent))


@SETTINGS
@given(st.data())
def test_a_setpoint_is_read_as_pymavlink_reads_it(data):
    """read_one gives what pymavlink's parser gives for the datagram, or None; and it takes every
    single clean setpoint (the fast path is not skipped)."""
    gram, clean = datagram(data)
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    reference = parser.parse_buffer(gram) or []
    fast = wire.read_one(gram)
    if fast is not None:
        assert [as_read(m) for m in reference] == [as_read(fast)]
    assert (fast is not None) == clean


@settings(max_examples=100, deadline=None)
@given(st.data(), st.integers(1, 12), st.booleans())
def test_an_endpoint_reads_any_datagrams_as_its_parser_alone_would(data, count, keyed):
    """Over a real socket, in order: a datagram the parser holds part of a frame from is not
    read ahead of it, other systems' setpoints are counted and left out, and with a key every
    datagram goes through the parser (that checks signatures)."""
    from sitl_shim.network import Endpoint
    key = KEY if keyed else None
    ep = Endpoint(1, 1, 0, key)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sent_grams = []
        for _ in range(count):
            gram, _ = datagram(data)
            if data.draw(st.booleans()):   # half a frame: the parser holds it, to join the next
                gram = gram[:len(gram) // 2]
            sent_grams.append(gram)
            sender.sendto(gram, ("127.0.0.1", ep.port))
        got: list = []
        deadline = time.monotonic() + 5.0
        while ep.counters.datagrams < len(sent_grams) and time.monotonic() < deadline:
            got += ep.receive()
        parser = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        parser.robust_parsing = True
        if key:
            parser.signing.secret_key = key
        expected = []
        for gram in sent_grams:
            try:
                msgs = parser.parse_buffer(gram) or []
            except mav.MAVError:
                parser.buf, parser.buf_index = bytearray(), 0
                continue
            expected += [m for m in msgs if m.get_type() != "BAD_DATA" and getattr(m, "target_system", 0) in (0, 1)]
        assert [as_read(m) for m in got] == [as_read(m) for m in expected]
    finally:
        sender.close()
        ep.close()
