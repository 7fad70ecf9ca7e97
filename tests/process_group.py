"""Child processes that start children of their own (MAVProxy forks its modules' processes)."""
from __future__ import annotations

import os
import signal
import subprocess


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
