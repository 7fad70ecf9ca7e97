"""Who may move a lock-step world's time, and to when.

One controller steps the world to the time it asks (``STEP T``, answered ``AT T``).
Several controllers (one companion per vehicle) share one world: it moves only as far
as the slowest has asked, so none of them sees another's vehicle ahead of its own
time, and each is answered once the world has reached its ask. A controller that
stops asking holds the others back until their own STEP waits time out, so all the
clients must fly the same span.
"""
from __future__ import annotations

import socket
from collections.abc import Callable, Iterable

from .mavlink import datagrams

Address = tuple[str, int]


def parse_step(data: bytes) -> float | None:
    """``STEP T`` as T in seconds; None for anything else."""
    words = data.split()
    if len(words) != 2 or words[0] != b"STEP":
        return None
    try:
        return float(words[1])
    except ValueError:
        return None


class StepBarrier:
    """The pending asks of ``clients`` controllers, by the address they ask from."""

    def __init__(self, clients: int = 1):
        if clients < 1:
            raise ValueError("--lockstep-clients must be at least 1")
        self.clients = clients
        self.asks: dict[Address, float] = {}

    def ask(self, addr: Address, until_s: float) -> None:
        self.asks[addr] = until_s

    def step_to(self, now_s: float) -> float | None:
        """How far the world may step now: the earliest ask once every client has one
        pending (an ask already met needs no step: ``now_s``); None: wait for the others."""
        if any(until <= now_s + 1e-9 for until in self.asks.values()):
            return now_s
        if len(self.asks) < self.clients:
            return None
        return min(self.asks.values())

    def answered(self, now_s: float) -> Iterable[Address]:
        """The clients whose ask the world has reached (each is then forgotten until it asks again)."""
        done = [addr for addr, until in self.asks.items() if until <= now_s + 1e-9]
        for addr in done:
            del self.asks[addr]
        return done


def serve_asks(control: socket.socket, barrier: StepBarrier, now_s: float,
               advance: Callable[[float], float]) -> tuple[float, bool]:
    """The ``STEP T`` asks waiting on ``control`` (non-blocking) given to ``barrier``; then, as far
    as it lets the world move, ``advance(until)`` (returning the time reached) and ``AT T`` to
    each client reached. The world's time after, and whether any client was answered."""
    for data, addr in datagrams(control, 16):
        until = parse_step(data)
        if until is not None:
            barrier.ask(addr, until)
    served = False
    while (until := barrier.step_to(now_s)) is not None:
        now_s = advance(until)
        for addr in barrier.answered(now_s):
            control.sendto(b"AT %.9f" % now_s, addr)
            served = True
    return now_s, served
