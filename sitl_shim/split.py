"""One shim over several processes, each flying a share of the vehicles on a core of its own.

A shim process is one thread: at 250 vehicles it keeps up with 3-4x real time on this
project's 2-core machine, a core full (docs/speed.md). The vehicles do not
interact (each has its socket, its state and its draws), so the world is cut into
parts of consecutive vehicles before it flies (:meth:`World.part`); the first part also
flies the targets. Every socket is bound before the parts are forked, so the ports and
the printed connections are those of the whole world; each part then keeps only its
own sockets.

Real time: every part runs its own clock, all started at the same instant. Lock-step:
this process keeps the STEP port and the barrier, sends each part the time to step to
and answers ``AT T`` once every part has reached it, so a split world steps exactly as
the whole one does.
"""
from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import signal
import socket
import struct
import time
from collections.abc import Callable, Iterator
from multiprocessing.connection import wait
from typing import Any

import numpy as np

from .lockstep import StepBarrier, serve_asks
from .world import World

# Real time: one process keeps up with about 1000 vehicle-speedups on this project's machine
# (bench_shim: 250 vehicles at 4.3x, 100 at 10x); a part is given half that, room for a busy
# machine. At 1x one process flies all 250: more processes would only take cores from the
# controller beside it (benchmarks/scaling.py, 250 at 50 Hz: tick p99 11-19 ms whole, 21-28 split).
VEHICLE_SPEEDUP_PER_PART = 500.0
STOP_WAIT_S = 10.0         # how long a stopped part may take to close before it is killed


def auto_parts(vehicles: int, speedup: float | None, cores: int | None = None) -> int:
    """``--processes auto`` for ``vehicles`` at ``speedup``: as many parts as the load needs, at
    most one a core. Lock-step (None) stays whole: a controller flying 250 vehicles is the slower
    side there, and a split shim only took cores from it (a 20 s flight at 50 Hz, 3 runs each:
    0.72-0.79x real time whole, 0.71-0.81x split; ``scaling.py --cell 250 50 20 --lockstep``)."""
    if speedup is None:
        return 1
    wanted = math.ceil(vehicles * speedup / VEHICLE_SPEEDUP_PER_PART)
    return max(1, min(usable_cores() if cores is None else cores, wanted, vehicles))


def usable_cores() -> int:
    """The cores this process may run on (Linux), else the machine's."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def cut(world: World, parts: int) -> list[World]:
    """The world as ``parts`` worlds of consecutive vehicles (the first with the targets)."""
    shares = np.array_split(np.arange(len(world.planes)), parts)
    return [world.part(index, with_rovers=(j == 0)) for j, index in enumerate(shares)]


def _own_sockets_only(world: World, part: World) -> None:
    mine = {id(ep) for ep in part._all_eps}
    for ep in world._all_eps:
        if id(ep) not in mine:
            ep.close()


def _start(world: World, parts: list[World], body: Callable[[int, World], None]) -> list[Any]:
    """A process for each part running ``body(j, part)``; this process then closes every
    vehicle's socket, which only the parts read."""
    ctx = multiprocessing.get_context("fork")  # the bound sockets are inherited
    procs = []
    for j, part in enumerate(parts):
        def main(j: int = j, part: World = part) -> None:
            _own_sockets_only(world, part)
            body(j, part)
        proc = ctx.Process(target=main, name=f"sitl_shim part {j}", daemon=False)
        proc.start()
        procs.append(proc)
    for ep in world._all_eps:
        ep.close()
    return procs


def _stop(procs: list[Any]) -> None:
    for proc in procs:
        if proc.is_alive():
            proc.terminate()
    deadline = time.monotonic() + STOP_WAIT_S
    for proc in procs:
        proc.join(max(0.0, deadline - time.monotonic()))
        if proc.is_alive():
            proc.kill()
            proc.join()


def _failed(procs: list[Any]) -> str | None:
    bad = [p for p in procs if p.exitcode not in (None, 0)]
    return ", ".join(f"{p.name} exited with {p.exitcode}" for p in bad) or None


class _StopRequested(Exception):
    pass


@contextlib.contextmanager
def _supervising(procs: list[Any]) -> Iterator[None]:
    """The block runs until it ends or SIGINT/SIGTERM cuts it short; then every part is stopped."""
    def stop(*_: Any) -> None:
        raise _StopRequested
    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    except _StopRequested:
        pass
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        _stop(procs)


def run_split(world: World, parts: int, speedup: float, duration_s: float | None) -> str | None:
    """Fly ``world`` in ``parts`` processes in real time (``speedup``) until a signal, the
    duration, or a part's failure; every part is stopped on the way out. None, or what failed."""
    wall0 = time.monotonic() + 0.2  # after every part has started: none begins behind the others
    parent = os.getpid()
    procs = _start(world, cut(world, parts),
                   lambda j, part: part.run(speedup, duration_s, wall0, lambda: os.getppid() != parent))
    with _supervising(procs):
        while True:
            wait([p.sentinel for p in procs])
            failure = _failed(procs)
            if failure or all(p.exitcode is not None for p in procs):
                return failure
    return None


def run_split_lockstep(world: World, parts: int, control: socket.socket, duration_s: float | None,
                       clients: int = 1) -> str | None:
    """Lock-step over ``parts`` processes: STEP requests on ``control`` are served here and
    relayed to every part (see the module's docstring). None, or what failed."""
    pipes = [socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET) for _ in range(parts)]

    def body(j: int, part: World) -> None:
        control.close()
        for k, (mine, theirs) in enumerate(pipes):
            mine.close()
            if k != j:
                theirs.close()
        part.serve_steps(pipes[j][1], duration_s)
    procs = _start(world, cut(world, parts), body)
    for _, theirs in pipes:
        theirs.close()
    ends = [mine for mine, _ in pipes]
    barrier, t_s = StepBarrier(clients), 0.0
    try:
        with _supervising(procs):
            while duration_s is None or t_s < duration_s:
                ready = wait([control] + [p.sentinel for p in procs], timeout=1.0)
                failure = _failed(procs)
                if failure:
                    return failure
                if control in ready:
                    t_s, _ = serve_asks(control, barrier, t_s, lambda until_s: _step_parts(ends, until_s, procs))
    except ConnectionError as exc:
        return f"a part stopped answering: {exc}"
    finally:
        for end in ends:
            end.close()
    return None


def _step_parts(ends: list[socket.socket], until_s: float, procs: list[Any]) -> float:
    """Every part stepped to ``until_s``; the time they reached (the same for all: the same
    steps from the same start)."""
    for end in ends:
        end.send(struct.pack("<d", until_s))
    reached = set()
    for end in ends:
        data = end.recv(8)
        if not data:
            raise ConnectionError(_failed(procs) or "a part closed its pipe")
        reached.add(struct.unpack("<d", data)[0])
    assert len(reached) == 1, f"the parts disagree on the time: {sorted(reached)}"
    return reached.pop()
