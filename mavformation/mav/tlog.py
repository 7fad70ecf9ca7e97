"""MAVLink telemetry logs (.tlog): everything sent and received, as MAVProxy writes them.

A .tlog is a stream of 8-byte big-endian microsecond timestamps, each followed by
one raw packet. (pymavlink's ``mavlogfile.write`` leaves the timestamps out, and
``mavlogdump.py`` then reads garbage, so they are written here.)
"""
from __future__ import annotations

import struct
import threading
import time
from pathlib import Path


class TLog:
    def __init__(self, path: str | Path):
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(path, "wb")
        self._lock = threading.Lock()  # the I/O thread logs what arrives, the control loop what it sends
        self.packets = 0

    def write(self, packet: bytes, unix_s: float | None = None) -> None:
        stamp = int((time.time() if unix_s is None else unix_s) * 1e6)
        with self._lock:
            self._f.write(struct.pack(">Q", stamp) + bytes(packet))
            self.packets += 1

    def close(self) -> None:
        with self._lock:
            self._f.close()
