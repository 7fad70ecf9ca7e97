"""MAVLink 2 frames read and written in a few ``struct`` calls, for the messages that stream.

At 250 vehicles the controller takes in about 11,500 frames a second, and pymavlink's
parser walks each one byte by byte in Python: half of the I/O thread's time, and the GIL
it holds is what the tick waits for (docs/speed.md). :class:`FrameReader` reads a whole
frame at once when it is one it can vouch for: MAVLink 2, a message without arrays or
strings, a good CRC, and either no key (unsigned or signed, as pymavlink takes them) or a
key and a signature the parser's own ``check_signature`` accepts. Anything else (garbage,
MAVLink 1, a message with arrays, a bad CRC, a refused signature, a truncated frame) goes,
with everything after it, to the pymavlink parser it wraps, which decides and counts as it
always did. The messages are pymavlink's own classes with the same fields, bytes and
header, so no reader of them can tell the two paths apart (``tests/test_wire.py``).
:meth:`FrameReader.streamed` is shorter still, for what every vehicle streams (positions,
attitudes, airspeeds) when a datagram is exactly one such frame on a link without a key: the
fields, source ids and frame the controller reads, as one tuple.

:func:`frame_payload` is the other way: a payload packed with its message's own
``struct`` framed as pymavlink's ``_pack`` frames it, for the setpoints a tick sends.
"""
from __future__ import annotations

import functools
import hashlib
import operator
import re
import struct
from typing import Any, NamedTuple, Sequence

import numpy as np
from fastcrc.crc16 import mcrf4xx

from . import mav

STX_V2 = 0xFD
SIGNED = 0x01            # the only incompatibility flag MAVLink 2 defines
HEADER_LEN = 10          # stx, len, incompat, compat, seq, sysid, compid, msgid (3 bytes)
CHECKSUM_LEN = 2
SIGNATURE_LEN = 13       # link id, 6-byte timestamp, 6-byte hash
_HEADER = struct.Struct("<BBBBBBBHB")
_CHECKSUM = struct.Struct("<H")
_SIGN_HEAD = struct.Struct("<BQ")   # link id and timestamp; only the first 7 bytes are sent


class Layout(NamedTuple):
    """What reading or writing one message type takes: its class, id, CRC_EXTRA, payload
    struct (fields in wire order) and the wire position of each field in the class's order."""
    cls: Any
    msg_id: int
    crc_extra: int
    payload: struct.Struct
    order: tuple[int, ...]
    name: str
    extra: bytes   # CRC_EXTRA as the byte the checksum ends with
    wire_fields: tuple[tuple[str, int], ...]   # (name, count) in wire order: what a payload packs


def _layout(cls: Any) -> Layout:
    counts = [max(n, 1) for n in cls.array_lengths]
    return Layout(cls, cls.id, cls.crc_extra, cls.unpacker, tuple(cls.orders), cls.msgname,
                  bytes((cls.crc_extra,)), tuple(zip(cls.ordered_fieldnames, counts)))


def layout_of(cls: Any) -> Layout | None:
    """The layout of a pymavlink message class, or None when it has an array or a string
    (those need pymavlink's own unpacking: lists and trimmed bytes)."""
    if any(n != 1 for n in cls.lengths) or any(t == "char" for t in cls.fieldtypes):
        return None
    return _layout(cls)


# every message of the dialect that can be read whole, by id
LAYOUTS: dict[int, Layout] = {
    msg_id: lay for msg_id, cls in mav.mavlink_map.items() if (lay := layout_of(cls)) is not None}


def _wire_values(lay: Layout, data: bytes, start: int, mlen: int) -> tuple[Any, ...]:
    """The payload of ``mlen`` bytes at ``start``, unpacked in wire order; cut short (MAVLink 2
    trims trailing zeros), it is padded with the zeros the sender trimmed."""
    size = lay.payload.size
    if mlen >= size:
        return lay.payload.unpack_from(data, start)
    return lay.payload.unpack(bytes(data[start:start + mlen]) + bytes(size - mlen))


class FrameReader:
    """A link address's parser: frames read whole where they can be, pymavlink's otherwise."""

    def __init__(self, parser: mav.MAVLink):
        self.parser = parser   # holds the signing state, and any frame begun in an earlier read
        self.keyed = parser.signing.secret_key is not None   # set once, when the parser is made

    def parse(self, data: bytes) -> list[Any]:
        """The messages (and pymavlink's BAD_DATA) in ``data``, in order."""
        if self.parser.buf_len():   # a frame split across reads: pymavlink holds its first part
            return self.parser.parse_buffer(data) or []
        out: list[Any] = []
        i, n = 0, len(data)
        while i < n:
            msg = self._whole(data, i, n) if n - i >= HEADER_LEN + CHECKSUM_LEN else None
            if msg is None:
                out.extend(self.parser.parse_buffer(data[i:]) or [])
                break
            out.append(msg)
            i += len(msg._msgbuf)
        return out

    def streamed(self, data: bytes) -> Any:
        """The message of ``data`` as a streamed message (:data:`STREAMED_KINDS`), when ``data``
        is exactly one frame of one, unsigned, with a good CRC, read without a key and with
        nothing held from an earlier read; else None, and :meth:`parse` reads it. Its fields
        are the ones pymavlink reads (``tests/test_wire.py``)."""
        n = len(data)
        if n < HEADER_LEN + CHECKSUM_LEN or data[0] != STX_V2 or data[2] or data[8] or data[9]:
            return None
        kind = STREAMED.get(data[7])
        mlen = data[1]
        if kind is None or n != HEADER_LEN + mlen + CHECKSUM_LEN or self.keyed or self.parser.buf_len():
            return None
        lay = kind.layout
        if data[-2] | data[-1] << 8 != mcrf4xx(data[1:-2] + lay.extra):
            return None
        return tuple.__new__(kind.cls, _wire_values(lay, data, HEADER_LEN, mlen) + (data[5], data[6], data))

    def _whole(self, data: bytes, i: int, n: int) -> Any:
        """The message of the frame at ``i`` if it is one to read here (pymavlink's class, as its
        ``decode`` makes it), else None."""
        stx, mlen, flags, compat, seq, sysid, compid, id_low, id_high = _HEADER.unpack_from(data, i)
        lay = LAYOUTS.get(id_low | id_high << 16)
        if stx != STX_V2 or flags & ~SIGNED or lay is None:
            return None
        tail = CHECKSUM_LEN + (SIGNATURE_LEN if flags else 0)
        end = i + HEADER_LEN + mlen
        if end + tail > n:
            return None
        view = memoryview(data)
        crc = _CHECKSUM.unpack_from(data, end)[0]
        if crc != mcrf4xx(lay.extra, mcrf4xx(view[i + 1:end])):
            return None
        frame = bytearray(view[i:end + tail])
        signing = self.parser.signing
        if signing.secret_key is not None:
            # with a key only a good signature passes; checked here (it records the timestamp)
            if not flags or not self.parser.check_signature(frame, sysid, compid):
                return None
        wire = _wire_values(lay, data, i + HEADER_LEN, mlen)
        msg = lay.cls(*[wire[k] for k in lay.order])
        if flags and signing.secret_key is not None:
            msg._signed = True
            msg._link_id = frame[-SIGNATURE_LEN]
        msg._msgbuf = frame
        msg._payload = frame[6:-tail]   # as pymavlink's decode slices it
        msg._crc = crc
        msg._header = mav.MAVLink_header(lay.msg_id, flags, compat, mlen, seq, sysid, compid)
        return msg


SET_ATTITUDE_TARGET = _layout(mav.MAVLink_set_attitude_target_message)

# What every vehicle streams many times a second: 87 % of what the controller takes in at 250
# vehicles (docs/speed.md). Their frames are read as Streamed messages, not pymavlink's.
STREAMED_KINDS = ("GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD")


class _StreamedBase(tuple):
    """What the controller reads of a message (its fields by pymavlink's names, its source ids,
    its frame's bytes), as one tuple: read 28,000 times a second at 250 vehicles, in a third
    of the time :meth:`FrameReader.parse` takes to build pymavlink's object (bench_wire)."""
    __slots__ = ()
    msgname = ""

    def get_type(self) -> str:
        return self.msgname

    def get_srcSystem(self) -> int:
        return self[-3]   # type: ignore[no-any-return]

    def get_srcComponent(self) -> int:
        return self[-2]   # type: ignore[no-any-return]

    def get_msgbuf(self) -> bytes:
        return self[-1]   # type: ignore[no-any-return]


def _streamed_class(lay: Layout) -> type:
    """A tuple class for ``lay``'s message: its fields in wire order, then the source system,
    component and the frame; each field by its name as a property."""
    names = [name for name, _ in lay.wire_fields]
    body: dict[str, Any] = {"__slots__": (), "msgname": lay.name}
    for k, name in enumerate(names):
        body[name] = property(operator.itemgetter(k))
    return type(f"Streamed_{lay.name}", (_StreamedBase,), body)


class StreamedLayout(NamedTuple):
    layout: Layout
    cls: type


STREAMED: dict[int, StreamedLayout] = {
    lay.msg_id: StreamedLayout(lay, _streamed_class(lay))
    for lay in (LAYOUTS[getattr(mav, f"MAVLINK_MSG_ID_{kind}")] for kind in STREAMED_KINDS)}


# struct's codes as numpy's little-endian types: a whole tick's payloads in one array
_NUMPY_TYPES = {"B": "u1", "b": "i1", "H": "<u2", "h": "<i2", "I": "<u4", "i": "<i4", "Q": "<u8", "q": "<i8",
                "f": "<f4", "d": "<f8", "c": "S1", "s": "S1"}


@functools.cache   # once a message type, not once a tick
def _dtype(lay: Layout) -> np.dtype:
    """The payload as a packed numpy record: the same bytes as ``lay.payload`` packs."""
    codes = re.findall(r"(\d*)([a-zA-Z])", lay.payload.format.lstrip("<"))
    fields = []
    for (name, count), (_, code) in zip(lay.wire_fields, codes):
        fields.append((name, _NUMPY_TYPES[code], (count,)) if count > 1 else (name, _NUMPY_TYPES[code]))
    dtype = np.dtype(fields)
    assert dtype.itemsize == lay.payload.size   # packed: no padding between fields
    return dtype


def payloads(lay: Layout, n: int, **columns: np.ndarray | Sequence[int] | float | int) -> list[bytes]:
    """``n`` payloads of ``lay``'s message from columns (arrays of n, or one value for all) by
    field name, each as ``lay.payload.pack`` packs it; a field not given (an extension this code
    does not know of) is zero, as pymavlink sends it unset. Values are cast as struct casts them
    (floats rounded to nearest, integers as given)."""
    rows = np.zeros(n, dtype=_dtype(lay))
    for name, column in columns.items():
        rows[name] = column
    buf, size = rows.tobytes(), lay.payload.size
    return [buf[k:k + size] for k in range(0, n * size, size)]


def frame_payload(encoder: mav.MAVLink, lay: Layout, packed: bytes) -> bytes:
    """``packed`` (its fields packed in wire order) framed on ``encoder`` as pymavlink's
    ``_pack`` frames it: trailing zeros trimmed (one byte kept), the encoder's sequence number
    and ids, CRC and, when it signs, the signature (its timestamp then moves on). The
    sequence number moves on too, as :func:`~mavformation.mav.links._packed` does."""
    body = packed.rstrip(b"\0") or packed[:1]
    signing = encoder.signing
    flags = SIGNED if signing.sign_outgoing else 0
    head = _HEADER.pack(STX_V2, len(body), flags, 0, encoder.seq, encoder.srcSystem, encoder.srcComponent,
                        lay.msg_id & 0xFFFF, lay.msg_id >> 16)
    out = head + body
    out += _CHECKSUM.pack(mcrf4xx(lay.extra, mcrf4xx(out[1:])))  # header and payload, then CRC_EXTRA
    encoder.seq = (encoder.seq + 1) % 256
    return out + _signature(signing, out) if flags else out


def _signature(signing: Any, frame: bytes) -> bytes:
    """The 13 bytes a signed frame ends with: link id, 48-bit timestamp, and the first 6 bytes
    of SHA-256 over the key, the frame and those 7; the link's timestamp then moves on."""
    stamp = _SIGN_HEAD.pack(signing.link_id, signing.timestamp)[:7]
    signing.timestamp += 1
    return stamp + hashlib.sha256(signing.secret_key + frame + stamp).digest()[:6]
