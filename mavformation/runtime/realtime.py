"""`run --realtime`: the tick's thread scheduled ahead of ordinary work (Linux SCHED_FIFO).

ArduPilot's Linux HAL runs its main loop the same way. A SCHED_FIFO thread that wakes takes a
core from any ordinary thread at once, so another job on the machine no longer delays a tick.
The tick's thread alone: every thread and process it starts (the MAVLink I/O thread, preflight's
pool, a shim) is ordinary (SCHED_RESET_ON_FORK resets threads as well as processes). What the
I/O thread reads waits in its sockets; at SCHED_FIFO too it took the core that the SITL shim
beside it needed (docs/speed.md). The kernel still leaves ordinary work 5 % of each core
(sched_rt_runtime_us), so a tick that spun could not hang the machine.
"""
from __future__ import annotations

import contextlib
import os
from typing import Iterator

PRIORITY = 10  # SCHED_FIFO's 1-99: above every ordinary thread, below the kernel's own (50 and up)


def problem(priority: int) -> str | None:
    """Why this thread cannot be scheduled SCHED_FIFO at ``priority``, or None (tried, then put back)."""
    if not hasattr(os, "SCHED_FIFO"):
        return "--realtime needs Linux's SCHED_FIFO scheduling, which this system does not have"
    try:
        with scheduled(priority):
            pass
    except PermissionError:
        return (f"--realtime: SCHED_FIFO at priority {priority} is not permitted here (it needs root, "
                f"CAP_SYS_NICE, or `ulimit -r {priority}` or more)")
    return None


@contextlib.contextmanager
def scheduled(priority: int | None) -> Iterator[None]:
    """The calling thread SCHED_FIFO at ``priority`` inside the block, the threads and processes it
    starts there ordinary; as before once the block ends. None: unchanged. PermissionError if not
    allowed."""
    if priority is None:
        yield
        return
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)   # 0: the calling thread
    os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority))
    try:
        yield
    finally:
        os.sched_setscheduler(0, policy, param)
