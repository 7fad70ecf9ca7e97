"""MAVLink 2 framing for the shim's telemetry: pymavlink's bytes, without its per-frame objects.

pymavlink's ``msg.pack(link)`` builds a message object, a header object and a bytearray,
and strips the payload's zero tail one byte at a time, for every frame; at 250 vehicles
that was a quarter of the shim's time (docs/speed.md). :func:`frame` makes the same bytes
from a payload already packed with the message's own ``struct.Struct``: the same trimmed
payload, header, CRC and signature. It reads the link's sequence number and ids and uses
its signing state (the timestamp goes up once a signed frame, as pymavlink's
``sign_packet`` does), so frames made here and frames packed by pymavlink interleave on one
link exactly as if pymavlink had packed them all. ``tests/test_shim_wire.py`` checks that.
"""
from __future__ import annotations

import binascii
import hashlib
import struct
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

from .mavlink import mav

MAVLINK2_STX = 0xFD
INCOMPAT_FLAG_SIGNED = 0x01
HEADER = struct.Struct("<BBBBBBBHB")   # stx, len, incompat, compat, seq, sysid, compid, msgid (24 bits)
CRC = struct.Struct("<H")
SIGNATURE_HEAD = struct.Struct("<BQ")  # link id, then the 48-bit timestamp: the first 7 bytes are kept

# bit-reversal of every byte value, for the reflected CRC through binascii's non-reflected one
_REVERSED = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))


def crc_mcrf4xx_hqx(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX (MAVLink's X.25: reflected poly 0x8408) from binascii's CRC-CCITT (0x1021,
    not reflected): the reflected CRC is the bit-reversed CRC of the bit-reversed bytes, started
    from the bit-reversed value. In C, without fastcrc (pymavlink's own fallback is per byte in Python)."""
    rev = _REVERSED
    out = binascii.crc_hqx(data.translate(rev), (rev[crc & 0xFF] << 8) | rev[crc >> 8])
    return (rev[out & 0xFF] << 8) | rev[out >> 8]


def _fastest_crc() -> Callable[[bytes, int], int]:
    """fastcrc's CRC-16/MCRF4XX (pymavlink's own, when installed) is five times quicker than
    binascii's with the two translations."""
    try:
        from fastcrc.crc16 import mcrf4xx
    except ImportError:
        return crc_mcrf4xx_hqx
    return mcrf4xx


crc_mcrf4xx = _fastest_crc()


def frame(link: Any, msg_id: int, crc_extra: int, payload: bytes) -> bytes:
    """The MAVLink 2 frame pymavlink's ``_pack`` makes of ``payload`` (its message's
    fields in wire order) on ``link`` (a pymavlink ``MAVLink``), whose sequence number then
    moves on, as ArduPilot's does with every frame it sends on a channel (a gap in them is
    how a ground station counts lost frames)."""
    # MAVLink 2 drops the payload's trailing zero bytes, but always keeps one byte
    payload = payload.rstrip(b"\0") or payload[:1]
    signing = link.signing
    signed = signing.sign_outgoing
    buf = HEADER.pack(MAVLINK2_STX, len(payload), INCOMPAT_FLAG_SIGNED if signed else 0, 0, link.seq,
                      link.srcSystem, link.srcComponent, msg_id & 0xFFFF, msg_id >> 16) + payload
    # the CRC covers all but the start byte, then CRC_EXTRA (the message definition's checksum)
    buf += CRC.pack(crc_mcrf4xx(buf[1:] + bytes((crc_extra,)), 0xFFFF))
    if signed:
        buf += SIGNATURE_HEAD.pack(signing.link_id, signing.timestamp)[:7]
        buf += hashlib.sha256(signing.secret_key + buf).digest()[:6]
        signing.timestamp += 1
    link.seq = (link.seq + 1) % 256
    return buf


class Packer:
    """One message type's wire layout, taken from pymavlink's class for it: its id, CRC_EXTRA
    and payload struct (fields in wire order: largest type first, extensions last)."""

    def __init__(self, cls: Any):
        self.msg_id: int = cls.id
        self.crc_extra: int = cls.crc_extra
        self.struct: struct.Struct = cls.unpacker

    def payload(self, *fields: Any) -> bytes:
        """The payload of ``fields``, given in wire order (not the ``*_encode`` order)."""
        return self.struct.pack(*fields)


class Constant(NamedTuple):
    """A payload that never changes, packed once (each frame of it still gets its own sequence number)."""
    packer: Packer
    payload: bytes


def frames(link: Any, packed: Sequence[tuple[Packer, bytes]]) -> list[bytes]:
    """:func:`frame` of each (packer, payload), in order. No frame is kept to send again:
    each carries the next sequence number (a constant's payload is packed once, though)."""
    return [frame(link, packer.msg_id, packer.crc_extra, payload) for packer, payload in packed]


def payload_of(msg: Any) -> bytes:
    """A pymavlink message's payload as pymavlink packs it (trimmed): for messages whose
    content never changes, packed once and framed many times."""
    buf = msg.pack(mav.MAVLink(None))
    return bytes(buf[10:10 + buf[1]])  # after the 10-byte MAVLink 2 header


# ----- reading: the frames a controller sends at the tick rate ----------------------------
MAVLINK2_OVERHEAD = 12   # 10-byte header, 2-byte CRC; unsigned
# what arrives once a tick from every controlled vehicle's ground station: pymavlink's parsing of
# them was 14 % of the shim's samples at 250 vehicles and 50 Hz (docs/speed.md)
READ_FAST = (mav.MAVLink_set_attitude_target_message,)


def _slots(cls: Any) -> tuple[tuple[int, int], ...]:
    """Where each field (in the definition's order) sits in the unpacked wire tuple, and how many
    values it takes (arrays, such as a quaternion, take several)."""
    return tuple((sum(cls.lengths[:order]), cls.lengths[order]) for order in cls.orders)


_READ_FAST_BY_ID = {cls.id: (cls, _slots(cls), bytes((cls.crc_extra,))) for cls in READ_FAST}


def read_one(data: bytes) -> Any | None:
    """The message pymavlink's parser (robust parsing, no key, nothing held) makes of ``data``
    when ``data`` is exactly one unsigned MAVLink 2 frame of a type in :data:`READ_FAST` with a
    good CRC; None for anything else (the parser reads it then). The same object: its fields,
    header, payload, CRC and buffer are what ``MAVLink.decode`` sets; ``tests/test_shim_wire.py``
    compares the two on random streams."""
    n = len(data)
    if n < MAVLINK2_OVERHEAD or data[0] != MAVLINK2_STX or data[2] != 0 or n != data[1] + MAVLINK2_OVERHEAD:
        return None
    msg_id = data[7] | (data[8] << 8) | (data[9] << 16)
    known = _READ_FAST_BY_ID.get(msg_id)
    if known is None:
        return None
    cls, slots, crc_extra = known
    crc = data[n - 2] | (data[n - 1] << 8)
    if crc_mcrf4xx(data[1:n - 2] + crc_extra, 0xFFFF) != crc:
        return None
    size = cls.unpacker.size
    payload = data[10:n - 2]
    # MAVLink 2 trims the payload's zero tail; a longer one (a newer dialect's extensions) is cut
    payload = payload[:size] if len(payload) >= size else payload + bytes(size - len(payload))
    wire = cls.unpacker.unpack(payload)
    # wire order (largest type first) back to the definition's
    msg = cls(*[wire[at] if count == 1 else list(wire[at:at + count]) for at, count in slots])
    msgbuf = bytearray(data)
    msg._signed = False
    msg._msgbuf = msgbuf
    msg._payload = msgbuf[6:n - 2]   # as decode() sets it (6 is the MAVLink 1 header's length)
    msg._crc = crc
    msg._header = mav.MAVLink_header(msg_id, 0, data[3], data[1], data[4], data[5], data[6])
    return msg
