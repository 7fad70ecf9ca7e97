"""MAVLink 2 signing: the key and the replay state every parser and encoder of a run shares,
and a parser that checks a frame's signature before it believes the frame's timestamp."""
from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field

from . import mav
from .wire import FrameReader

GCS_SYSID, GCS_COMPID = 255, 190
SIGNING_EPOCH_S = 1420070400  # MAVLink signing time counts 10 us units from 2015-01-01


def is_signed(frame: bytes) -> bool:
    """Whether a raw MAVLink 2 frame carries a signature (incompat flag bit 0)."""
    return len(frame) > 2 and frame[0] == mav.PROTOCOL_MARKER_V2 and bool(frame[2] & mav.MAVLINK_IFLAG_SIGNED)


def frame_sysid(frame: bytes) -> int | None:
    """The source system id in a raw MAVLink 2 (byte 5) or 1 (byte 3) frame's header."""
    if len(frame) > 5 and frame[0] == mav.PROTOCOL_MARKER_V2:
        return frame[5]
    if len(frame) > 3 and frame[0] == mav.PROTOCOL_MARKER_V1:
        return frame[3]
    return None


def signing_time_now() -> int:
    return int((time.time() - SIGNING_EPOCH_S) * 1e5)


class _GuardedMAVLink(mav.MAVLink):  # type: ignore[misc]
    """pymavlink's parser with the signature checked before the replay timestamp is believed.

    pymavlink records a frame's timestamp before it compares the signature, so one
    forged frame with a timestamp far ahead would make every genuine frame after it
    look like a replay. Here the hash comes first, and the timestamps live in one
    dict shared by every parser of the controller: a frame captured on one address
    and replayed from another is as old there as here.
    """

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        key = self.signing.secret_key
        digest = hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            return False
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        stream = (msgbuf[-13], srcSystem, srcComponent)
        seen = self.signing.stream_timestamps
        if stream in seen:
            if timestamp <= seen[stream]:
                return False   # replayed, or reordered on the way: not new
        elif timestamp + 6_000_000 < signing_time_now():
            return False       # a new stream more than a minute old: a recording
        seen[stream] = timestamp
        self.signing.timestamp = max(self.signing.timestamp, timestamp)
        return True


@dataclass
class Signing:
    """The key (or none) and the replay state that every parser and encoder shares."""
    key: bytes | None = None
    stream_timestamps: dict = field(default_factory=dict)

    def parser(self) -> mav.MAVLink:
        m = _GuardedMAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        m.robust_parsing = True   # garbage becomes BAD_DATA, never an exception
        if self.key:
            m.signing.secret_key = self.key
            m.signing.stream_timestamps = self.stream_timestamps
            m.signing.timestamp = signing_time_now()
        return m

    def reader(self) -> FrameReader:
        """A parser for one address or stream, reading whole frames where it can (:mod:`.wire`)."""
        return FrameReader(self.parser())

    def encoder(self, sysid: int = GCS_SYSID) -> mav.MAVLink:
        m = mav.MAVLink(None, srcSystem=sysid, srcComponent=GCS_COMPID)
        if self.key:
            m.signing.secret_key = self.key
            m.signing.sign_outgoing = True
            m.signing.timestamp = signing_time_now()
        return m
