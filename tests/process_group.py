"""Child processes that start children of their own (MAVProxy forks its modules' processes)."""
from __future__ import annotations

import os
import signal
import subprocess

# MAVProxy 1.8 headless with its stdin a pipe does not exit on SIGTERM, nor on its own "exit": still
# running 60 s after either (2026-12-22). Its main thread blocks reading stdin. A longer grace only
# waits; what it logs is flushed as it goes when told "set flushlogs 1"
MAVPROXY_GRACE_S = 1.0


def stop_group(proc: subprocess.Popen, grace_s: float = 10.0) -> None:
    """End ``proc`` and every process of its group (it was started with ``start_new_session=True``):
    SIGTERM, then SIGKILL after ``grace_s``. Killing the leader alone left MAVProxy's forked
    children running, one a test, for as long as the machine stayed up."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    try:
        proc.wait(grace_s)
    except subprocess.TimeoutExpired:
        pass
    try:  # the leader if it did not stop, and the children it leaves either way
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()
