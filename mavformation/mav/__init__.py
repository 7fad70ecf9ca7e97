"""The MAVLink link layer: transports, routing, vehicles' telemetry, setpoints.

No control maths here. pymavlink is set up once for MAVLink 2 (signing needs it):
import ``mav`` from this package, not from pymavlink directly.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported, or it speaks MAVLink 1
# mavutil's own default is "all": 40-65 ms more of every run's start to import, for messages the
# dialect read here does not know. Its connections (TCP, serial, logs) then read what this one reads
os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

__all__ = ["mav", "load_key"]


def load_key(path: str | Path) -> bytes:
    """A 32-byte signing key: 64 hex digits, or any passphrase (SHA-256, as MAVProxy's)."""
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
