"""The controller's whole-frame reader and setpoint framer agree with pymavlink, byte for byte.

mavformation.mav.wire reads streamed frames in a few struct calls and hands anything else
to pymavlink's parser (docs/speed.md). Whatever arrives (good frames of many types, signed
with our key, another key or none, replays, garbage, flipped bytes, frames cut short, split
across reads anywhere), the messages and BAD_DATA out of it must be exactly pymavlink's:
same types, fields, bytes, headers and signature verdicts. The messages here are built by
pymavlink's own classes from field values drawn by type, and framed by pymavlink.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavformation.mav import mav
from mavformation.mav.links import Signing, _packed, signing_time_now
from mavformation.mav.wire import LAYOUTS, SET_ATTITUDE_TARGET, STREAMED_KINDS, frame_payload, payloads

KEY, OTHER_KEY = bytes(range(32)), bytes(range(1, 33))
RUNS = settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# streamed (read whole) and not (arrays, strings: pymavlink's path), as the vehicles send them
KINDS = [mav.MAVLink_heartbeat_message, mav.MAVLink_global_position_int_message, mav.MAVLink_attitude_message,
         mav.MAVLink_vfr_hud_message, mav.MAVLink_timesync_message, mav.MAVLink_command_ack_message,
         mav.MAVLink_sys_status_message, mav.MAVLink_gps_raw_int_message, mav.MAVLink_param_value_message,
         mav.MAVLink_statustext_message, mav.MAVLink_named_value_float_message,
         mav.MAVLink_set_attitude_target_message]

_INTS = {"uint8_t": (0, 2**8 - 1), "int8_t": (-2**7, 2**7 - 1), "uint16_t": (0, 2**16 - 1),
         "int16_t": (-2**15, 2**15 - 1), "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1),
         "uint64_t": (0, 2**64 - 1), "int64_t": (-2**63, 2**63 - 1)}


def one_value(kind: str) -> st.SearchStrategy:
    if kind in _INTS:
        return st.one_of(st.just(0), st.integers(*_INTS[kind]))   # zeros: MAVLink 2 trims the tail
    if kind == "float":
        return st.floats(width=32)
    return st.floats()


def field_value(kind: str, count: int) -> st.SearchStrategy:
    if kind == "char":
        return st.binary(max_size=max(count, 1)).map(lambda b: b.replace(b"\0", b"a"))
    if count:
        return st.lists(one_value(kind), min_size=count, max_size=count)
    return one_value(kind)


@st.composite
def message(draw: st.DrawFn) -> object:
    """A pymavlink message of a random kind, each field drawn by its type."""
    cls = draw(st.sampled_from(KINDS))
    counts = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    values = [draw(field_value(kind, counts[name])) for name, kind in zip(cls.fieldnames, cls.fieldtypes)]
    return cls(*values)


@st.composite
def piece(draw: st.DrawFn) -> bytes:
    """What a link may carry: a frame (ours, another key's, unsigned; perhaps a replay), cut
    short or with a byte flipped, or garbage."""
    sign_with = draw(st.sampled_from([None, KEY, OTHER_KEY]))
    enc = mav.MAVLink(None, srcSystem=draw(st.integers(1, 255)), srcComponent=draw(st.sampled_from([1, 0, 190])))
    enc.seq = draw(st.integers(0, 255))
    if sign_with:
        enc.signing.secret_key, enc.signing.sign_outgoing = sign_with, True
        enc.signing.link_id = draw(st.integers(0, 2))
        enc.signing.timestamp = signing_time_now() + draw(st.integers(-3, 3))  # repeats: replays
    frame = bytes(draw(message()).pack(enc))
    damage = draw(st.sampled_from(["none", "none", "none", "cut", "flip", "garbage"]))
    if damage == "cut":
        return frame[:draw(st.integers(0, len(frame) - 1))]
    if damage == "flip":
        at = draw(st.integers(0, len(frame) - 1))
        return frame[:at] + bytes((frame[at] ^ draw(st.integers(1, 255)),)) + frame[at + 1:]
    if damage == "garbage":
        return draw(st.binary(min_size=1, max_size=40))
    return frame


def seen(msg: object) -> tuple:
    """Everything a reader of a parsed message can see."""
    if msg.get_type() == "BAD_DATA":
        return ("BAD_DATA", bytes(msg.data), msg.reason)
    payload_bytes = None if msg._payload is None else bytes(msg._payload)   # None: an unknown id
    return (msg.get_type(), repr(msg.to_dict()), bytes(msg.get_msgbuf()), vars(msg._header), msg._signed,
            msg._link_id, msg._crc, payload_bytes, msg.get_srcSystem(), msg.get_srcComponent())


def read_both(key: bytes | None, reads: list[bytes]) -> tuple[list, list]:
    fast, plain = Signing(key).reader(), Signing(key).parser()
    got = [seen(m) for data in reads for m in fast.parse(data)]
    want = [seen(m) for data in reads for m in plain.parse_buffer(data) or []]
    return got, want


@pytest.mark.parametrize("key", [None, KEY], ids=["no key", "signing"])
@given(pieces=st.lists(piece(), min_size=1, max_size=12))
@RUNS
def test_datagrams_read_as_pymavlink_reads_them(key, pieces):
    got, want = read_both(key, pieces)   # one piece a datagram, as the shim and PX4 send them
    assert got == want


@pytest.mark.parametrize("key", [None, KEY], ids=["no key", "signing"])
@given(pieces=st.lists(piece(), min_size=1, max_size=12), cuts=st.lists(st.integers(0, 2000), max_size=6))
@RUNS
def test_a_stream_cut_anywhere_reads_as_pymavlink_reads_it(key, pieces, cuts):
    stream = b"".join(pieces)  # TCP and serial: reads end anywhere, mid-frame included
    edges = sorted({0, len(stream), *(c % (len(stream) + 1) for c in cuts)})
    got, want = read_both(key, [stream[a:b] for a, b in zip(edges, edges[1:])])
    assert got == want


CLASS_BY_NAME = {cls.msgname: cls for cls in mav.mavlink_map.values()}


def read_as_a_link(msg: object) -> tuple:
    """What the controller reads of a message: its type, fields by name, frame and source ids."""
    if msg.get_type() == "BAD_DATA":
        return ("BAD_DATA", bytes(msg.data), msg.reason)
    cls = CLASS_BY_NAME.get(msg.get_type())   # None: an unknown id (pymavlink's UNKNOWN_n)
    fields = msg.to_dict() if cls is None else [(name, getattr(msg, name)) for name in cls.fieldnames]
    return (msg.get_type(), repr(fields), bytes(msg.get_msgbuf()), msg.get_srcSystem(), msg.get_srcComponent())


@pytest.mark.parametrize("key", [None, KEY], ids=["no key", "signing"])
@given(pieces=st.lists(piece(), min_size=1, max_size=12))
@RUNS
def test_a_link_reads_streamed_messages_as_pymavlink_reads_them(key, pieces):
    """A UDP link tries ``streamed`` first and ``parse`` when it declines (a frame held from an
    earlier read, a signature, a key, another kind, damage): what comes out is pymavlink's."""
    fast, plain = Signing(key).reader(), Signing(key).parser()
    got, want, light = [], [], 0
    for data in pieces:
        msg = fast.streamed(data)
        light += msg is not None
        got += [read_as_a_link(msg)] if msg is not None else [read_as_a_link(m) for m in fast.parse(data)]
        want += [read_as_a_link(m) for m in plain.parse_buffer(data) or []]
    assert got == want
    assert key is None or light == 0   # with a key every frame's signature is checked by the parser


@pytest.mark.parametrize("kind", STREAMED_KINDS)
def test_a_streamed_frame_is_read_in_one_go_only_when_nothing_else_is_pending(kind):
    """Whole, unsigned, no key: a light message. A frame begun in an earlier read, a key, or a
    signature: pymavlink's path."""
    cls = mav.mavlink_map[getattr(mav, f"MAVLINK_MSG_ID_{kind}")]
    enc = mav.MAVLink(None, srcSystem=7, srcComponent=1)
    frame = bytes(cls(*range(1, len(cls.fieldnames) + 1)).pack(enc))
    reader = Signing().reader()
    light = reader.streamed(frame)
    assert light is not None and light.get_type() == kind and light.get_msgbuf() == frame
    assert [getattr(light, n) for n in cls.fieldnames] == list(range(1, len(cls.fieldnames) + 1))
    reader.parse(frame[:5])                        # the start of a frame, held by the parser
    assert reader.streamed(frame) is None
    assert Signing(KEY).reader().streamed(frame) is None
    enc.signing.secret_key, enc.signing.sign_outgoing, enc.signing.timestamp = KEY, True, signing_time_now()
    assert Signing().reader().streamed(bytes(cls(*range(1, len(cls.fieldnames) + 1)).pack(enc))) is None


def test_the_streamed_kinds_are_read_whole():
    """The reader would be no faster if what vehicles stream fell through to pymavlink."""
    for cls in (mav.MAVLink_heartbeat_message, mav.MAVLink_global_position_int_message,
                mav.MAVLink_attitude_message, mav.MAVLink_vfr_hud_message, mav.MAVLink_timesync_message):
        assert cls.id in LAYOUTS
    for cls in (mav.MAVLink_statustext_message, mav.MAVLink_param_value_message,
                mav.MAVLink_set_attitude_target_message):   # strings and arrays: pymavlink's
        assert cls.id not in LAYOUTS


SETPOINT = st.tuples(st.integers(1, 255), st.integers(0, 255), st.floats(-math.pi, math.pi),
                     st.floats(-1.0, 1.0), st.floats(0.0, 1.0))   # sysid, type_mask, roll, pitch, thrust


@given(time_ms=st.integers(0, 2**32 - 1), setpoints=st.lists(SETPOINT, min_size=1, max_size=8),
       seq=st.integers(0, 255), signed=st.booleans(), timestamp=st.integers(0, 2**48 - 20),
       link_id=st.integers(0, 255))
@RUNS
def test_a_ticks_setpoint_frames_are_pymavlinks(time_ms, setpoints, seq, signed, timestamp, link_id):
    """One array of payloads for a tick's vehicles, framed one after another on a link, is the
    frames pymavlink's set_attitude_target_encode and pack make of each in turn."""
    ours, theirs = (Signing(KEY if signed else None).encoder() for _ in range(2))
    for enc in (ours, theirs):
        enc.seq, enc.signing.timestamp, enc.signing.link_id = seq, timestamp, link_id
    sysid, mask, roll, pitch, thrust = (list(c) for c in zip(*setpoints))
    q = [[math.cos(r / 2) * math.cos(p / 2), math.sin(r / 2) * math.cos(p / 2), math.cos(r / 2) * math.sin(p / 2),
          -math.sin(r / 2) * math.sin(p / 2)] for r, p in zip(roll, pitch)]
    rows = payloads(SET_ATTITUDE_TARGET, len(setpoints), time_boot_ms=time_ms, q=np.array(q), thrust=np.array(thrust),
                    target_system=sysid, target_component=1, type_mask=mask)
    fast = [frame_payload(ours, SET_ATTITUDE_TARGET, row) for row in rows]
    slow = [_packed(theirs.set_attitude_target_encode(time_ms, s, 1, m, qk, 0.0, 0.0, 0.0, t), theirs)
            for s, m, qk, t in zip(sysid, mask, q, thrust)]
    assert fast == slow
    assert (ours.seq, ours.signing.timestamp) == (theirs.seq, theirs.signing.timestamp)
