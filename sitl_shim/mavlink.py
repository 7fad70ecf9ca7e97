"""The shim's own MAVLink setup and wire helpers.

A test double must not share its encoding with the client it tests, or a bug in
one hides in the other: nothing here comes from ``mavformation.mav``.
pymavlink is set up once for MAVLink 2 (signing needs it); import ``mav`` from here.
"""
from __future__ import annotations

import hashlib
import os
import socket
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported, or it speaks MAVLink 1
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

__all__ = ["mav", "load_key", "datagrams", "is_signed"]

MAVLINK2_MARKER = 0xFD
INCOMPAT_FLAG_SIGNED = 0x01  # MAVLink 2 header byte 2, bit 0: a 13-byte signature follows


def load_key(path: str | Path) -> bytes:
    """A 32-byte signing key: 64 hex digits, or any passphrase (SHA-256 of it, as MAVProxy's signing does)."""
    text = Path(path).read_text().strip()
    try:
        raw = bytes.fromhex(text)
        if len(raw) == 32:
            return raw
    except ValueError:
        pass
    if not text:
        raise ValueError(f"{path}: empty signing key file")
    return hashlib.sha256(text.encode()).digest()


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
    """Whether a raw MAVLink 2 frame carries a signature (incompat_flags bit 0)."""
    return len(frame) > 2 and frame[0] == MAVLINK2_MARKER and bool(frame[2] & INCOMPAT_FLAG_SIGNED)
