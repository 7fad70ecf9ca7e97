"""The router: every link read in one I/O thread, each system's messages delivered only from
the link it was assigned to, and every send of a tick held and sent by that thread."""
from __future__ import annotations

import collections
import contextlib
import functools
import math
import os
import queue
import select
import selectors
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Iterator

from . import mav
from .transports import Encoder, Link, MavMessage
from .wire import Layout

AHEAD_S = 0.002        # the I/O thread stands aside this long before a tick is due (ahead_of)
TICK_WAIT_S = 0.1      # and waits at most this long for it to end
GCS_HEARTBEAT_PERIOD_S = 1.0   # wall time: a signed run lost every vehicle when it was sent by vehicle time


@dataclass
class RouteCounts:
    """Messages the router refused: from a system on a link not its own, or from nobody expected."""
    misrouted: Counter = field(default_factory=Counter)     # sysid -> count
    unexpected: Counter = field(default_factory=Counter)    # sysid -> count


class Router:
    """Reads every link in one thread; hands each message to the handler of its system.

    ``assign`` names, for every system the controller knows (vehicles and target, by the
    mission's id), the one link it is flown on; ``wire`` the system id it has on that link
    where the two differ (a link is a MAVLink network of its own: 500 vehicles are two
    networks of ids 1..250). A message is delivered only if it came from its system's link;
    replies go back on that link only. Also sends the ground station's HEARTBEAT on every
    link at 1 Hz (of wall time).
    """

    def __init__(self, links: dict[str, Link], assign: dict[int, str],
                 handler: Callable[[MavMessage, float, int], None], tlog: Any = None,
                 wire: dict[int, int] | None = None):
        self.links, self.assign = links, assign
        self.handler, self.tlog = handler, tlog
        self.wire = {sysid: (wire or {}).get(sysid, sysid) for sysid in assign}   # id -> system id on its link
        self._system_of = {(spec, self.wire[sysid]): sysid for sysid, spec in assign.items()}
        self._wire_ids = set(self.wire.values())
        self.relay: Callable[[bytes], None] | None = None  # --out: every accepted frame, as it arrived
        self.counts = RouteCounts()
        self.heard_on: dict[str, Counter] = {spec: Counter() for spec in links}  # spec -> sysids heard
        # bytes that crossed each system's link, by (direction, message): the radio budget
        self.traffic: dict[int, Counter] = {sysid: Counter() for sysid in assign}
        self._sharing = {spec: [s for s, own in assign.items() if own == spec] for spec in links}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="mavlink-io", daemon=True)
        self._sel = selectors.DefaultSelector()
        for spec, link in links.items():
            self._sel.register(link.fileno(), selectors.EVENT_READ, spec)
        self._wake_r, self._wake_w = os.pipe()   # sync() wakes the I/O thread through this
        self._sel.register(self._wake_r, selectors.EVENT_READ, None)
        self._syncs: queue.SimpleQueue[threading.Event] = queue.SimpleQueue()
        self._reading = threading.Event()   # cleared while a tick runs (aside)
        self._reading.set()
        # from this time.monotonic() on, the I/O thread waits for the coming tick to end (ahead_of)
        self._ahead_from = math.inf
        self._ticks_ended = 0
        self._tick_ended = threading.Condition()
        self._next_heartbeat = 0.0
        # a tick's sends, held by the tick, packed and sent by the I/O thread (see batch)
        self._outbox: collections.deque[tuple[str, Iterable[tuple[int, Callable[[], bytes]]]]] = collections.deque()
        self._batching: int | None = None  # the thread id whose sends are held, while it batches
        # held frames leave before any frame packed after them (signing timestamps, sequence numbers)
        self._send_lock = threading.Lock()
        self.batches_sent = 0  # batches the I/O thread (or the batching thread) has sent
        self.pack_failures: list[str] = []   # held sends that could not be packed (raise_pack_failures)

    def start(self) -> None:
        self._heartbeat()
        self._thread.start()

    def _heartbeat(self) -> None:
        now = time.monotonic()
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + GCS_HEARTBEAT_PERIOD_S
            for spec, link in self.links.items():
                msg = link.encoder.heartbeat_encode(
                    mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)
                with self._send_lock:  # after any frame held before it
                    self._drain_outbox()
                    packet = link.send(msg, None)
                self._log(packet)
                for sysid in self._sharing[spec]:  # one heartbeat a link: each system's share of it
                    # a fraction of a byte: a Counter adds floats as well (typeshed says int only)
                    share = len(packet) / len(self._sharing[spec])
                    self.traffic[sysid][("up", "HEARTBEAT")] += share  # type: ignore[assignment]

    def _loop(self) -> None:
        while not self._stop.is_set():
            # woken when a tick is due even with nothing to read: standing aside, not in select, the
            # thread is not woken by a datagram during the tick, wanting the GIL, nor by the tick's own
            # wake at its end (250 vehicles at 50 Hz, radio default, the other core busy: that end
            # took 5.5-8.5 ms at p99, then 2.5-4.5; docs/speed.md)
            events = self._sel.select(min(0.05, max(0.0, self._ahead_from - time.monotonic())))
            if time.monotonic() >= self._ahead_from:  # a tick is due: stand aside before it (ahead_of)
                self._wait_for_tick()
            for key, _ in events:
                if key.data is None:
                    self._on_wake()
                    continue
                if time.monotonic() >= self._ahead_from:  # the next tick is due already
                    self._wait_for_tick()
                if not self._reading.is_set():  # a tick is running: stand aside (see aside)
                    self._reading.wait()
                if self._outbox:
                    # a tick's held sends before the next read: behind a backlog of reads they were
                    # still waiting to go when the next tick came, and it waited on them
                    self._flush_outbox()
                self._read(key.data)
            self._reading.wait()  # nor the heartbeat's send lock, while a tick runs
            self._heartbeat()

    def sync(self, timeout_s: float = 10.0) -> None:
        """Return once everything already queued on every link has been handled (lock-step:
        the world has stepped, and the tick must see all it said)."""
        done = threading.Event()
        self._syncs.put(done)
        os.write(self._wake_w, b"s")
        if not done.wait(timeout_s):
            raise RuntimeError("the MAVLink I/O thread did not catch up")

    def ahead_of(self, wall_s: float) -> None:
        """The next tick is due at ``wall_s`` (time.monotonic): from a little before it the I/O thread
        reads nothing until that tick has ended. A tick that woke while the I/O thread held the GIL
        waited for it; on a busy machine that thread, holding it, waits for a core itself."""
        with self._tick_ended:   # set and cleared under one lock: see _wait_for_tick
            self._ahead_from = wall_s - AHEAD_S

    def _wait_for_tick(self) -> None:
        with self._tick_ended:
            ended = self._ticks_ended
            if not self._tick_ended.wait_for(lambda: self._ticks_ended != ended or self._stop.is_set(), TICK_WAIT_S):
                # a tick that never came is not waited for again; one that came cleared it itself, and
                # the next tick's time, set since, is kept
                self._ahead_from = math.inf

    @contextlib.contextmanager
    def aside(self) -> Iterator[None]:
        """The I/O thread reads nothing inside the block (what arrives waits in its socket), so a tick
        does not share the GIL with it: at 250 vehicles, the other core busy, tick p99 3.7-4.2 ms
        against 4.6-5.6 reading on (docs/speed.md)."""
        self._reading.clear()
        try:
            yield
        finally:
            with self._tick_ended:
                self._ticks_ended += 1
                self._ahead_from = math.inf
                self._tick_ended.notify_all()
            self._reading.set()

    @contextlib.contextmanager
    def batch(self, defer: bool = True) -> Iterator[None]:
        """The sends of this thread inside the block are held, then packed and sent together by
        the I/O thread when it ends (``defer``), or here at its end. Each send is a system call,
        and each gives the GIL to the busy I/O thread and waits to get it back: 250 of them
        a tick made most of a tick's time at 250 vehicles; framing them was a third of what was
        left (docs/speed.md)."""
        self._batching = threading.get_ident()
        try:
            yield
        finally:
            self._batching = None
            if defer and self._thread.is_alive():
                os.write(self._wake_w, b"o")
            else:
                self._flush_outbox()

    def _on_wake(self) -> None:
        os.read(self._wake_r, 4096)
        self._flush_outbox()
        if not self._syncs.empty():
            self._serve_syncs()

    def _flush_outbox(self) -> None:
        with self._send_lock:
            self._drain_outbox()

    def _drain_outbox(self) -> None:
        """The held sends, packed and sent in the order they were made (the send lock held). One
        that cannot be packed is kept in :attr:`pack_failures`, not raised: raised here it would
        end the I/O thread, and every vehicle would be lost for want of reading."""
        if not self._outbox:
            return
        while self._outbox:
            kind, frames = self._outbox.popleft()
            try:
                self._pack_and_send(kind, frames)
            except Exception as exc:  # noqa: BLE001 - said by raise_pack_failures, in the sender's thread
                self.pack_failures.append(f"{kind}: {type(exc).__name__}: {exc}")
        self.batches_sent += 1

    def raise_pack_failures(self) -> None:
        """Raise, in the caller's thread, what held sends could not be packed since the last call."""
        if self.pack_failures:
            failures, self.pack_failures = self.pack_failures, []
            raise RuntimeError(f"could not pack {len(failures)} held send(s): {failures[0]}")

    def _serve_syncs(self) -> None:
        for spec, link in self.links.items():
            for _ in range(10_000):  # bounded: a flood cannot hold a tick for ever
                if not select.select([link.fileno()], [], [], 0)[0]:
                    break
                self._read(spec)
        while not self._syncs.empty():
            self._syncs.get().set()

    def _read(self, spec: str) -> None:
        """What ``spec`` holds, each message to its system's handler (by the system's id on that
        link); counted by the id it came with (``heard_on``, ``counts``)."""
        received = time.monotonic()
        heard, system_of, traffic, handler = self.heard_on[spec], self._system_of, self.traffic, self.handler
        for msg in self.links[spec].read():
            wire = msg.get_srcSystem()
            heard[wire] += 1
            sysid = system_of.get((spec, wire))
            if sysid is None:
                (self.counts.misrouted if wire in self._wire_ids else self.counts.unexpected)[wire] += 1
            else:
                packet = msg.get_msgbuf()
                self._log(packet)
                traffic[sysid]["down", msg.get_type()] += len(packet)
                if self.relay is not None:
                    self.relay(bytes(packet))
                handler(msg, received, sysid)

    def send(self, sysid: int, build: Callable[[Encoder], MavMessage]) -> bool:
        """Send ``build(encoder)`` to ``sysid`` on its own link; False if it has none."""
        spec = self.assign.get(sysid)
        if spec is None:
            return False
        link = self.links[spec]
        msg = build(link.encoder)
        self._deliver(msg.get_type(), [(sysid, lambda: link.pack(msg))])
        return True

    def send_payloads(self, layout: Layout, items: Iterable[tuple[int, bytes]]) -> None:
        """Payloads packed in wire order (:func:`.wire.payloads`), each to its system on its own
        link, in one hold of the send lock. The setpoints: 250 a tick at 250 vehicles, without a
        pymavlink object each. No link: not sent. Batching, even the framing waits for the I/O thread."""
        self._deliver(layout.name, ((sysid, functools.partial(self.links[self.assign[sysid]].frame, layout, body))
                                    for sysid, body in items if sysid in self.assign))

    def _deliver(self, kind: str, frames: Iterable[tuple[int, Callable[[], bytes]]]) -> None:
        """Pack and send (or, batching, hold) frames, each to its system on its own link. Packed
        under the send lock, so frames leave in the order they were packed (sequence numbers,
        signing timestamps), after any held before them."""
        with self._send_lock:
            if self._batching == threading.get_ident():
                self._outbox.append((kind, frames))
                return
            self._drain_outbox()
            self._pack_and_send(kind, frames)

    def _pack_and_send(self, kind: str, frames: Iterable[tuple[int, Callable[[], bytes]]]) -> None:
        """Each frame packed, counted and sent (the send lock held): counted before it leaves, so
        whoever receives it finds it counted."""
        for sysid, pack in frames:
            spec, packet = self.assign[sysid], pack()
            self._log(packet)
            self.traffic[sysid][("up", kind)] += len(packet)
            self.links[spec].send_raw(packet, self.wire[sysid])

    def send_forwarded(self, frame: bytes, sysids: list[int], kind: str) -> bool:
        """Another ground station's frame, as it arrived, to each of ``sysids`` on its own link (once
        a link: to that system's peer, or to every peer for several); False if no link carries
        any of them. Its bytes count in the radio budget as ``KIND (forwarded)``."""
        by_spec: dict[str, list[int]] = {}
        for sysid in sysids:
            if sysid in self.assign:
                by_spec.setdefault(self.assign[sysid], []).append(sysid)
        for spec, shared in sorted(by_spec.items()):
            self.links[spec].send_raw(frame, self.wire[shared[0]] if len(shared) == 1 else None)
            self._log(frame)
            for sysid in shared:  # sent once: each system its share, as for the heartbeat
                self.traffic[sysid][("up", f"{kind} (forwarded)")] += len(frame) / len(shared)  # type: ignore[assignment]
        return bool(by_spec)

    def traffic_now(self) -> dict[int, Counter]:
        """A copy of :attr:`traffic`, to difference against a later one."""
        return {sysid: Counter(c) for sysid, c in self.traffic.items()}

    def _log(self, packet: bytes) -> None:
        if self.tlog is not None:
            self.tlog.write(packet)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        self._sel.close()
        os.close(self._wake_r)
        os.close(self._wake_w)
        for link in self.links.values():
            link.close()
        if self.tlog is not None:
            self.tlog.close()
