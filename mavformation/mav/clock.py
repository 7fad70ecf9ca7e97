"""Time per system: every MAVLink system's boot clock mapped onto the controller's.

Each autopilot, and the target, stamps its messages with its own ``time_boot_ms``,
counted from its own boot: systems booted minutes apart read minutes apart. The
controller never mixes them. It keeps one clock of its own (:class:`ControllerClock`,
wall time run at the vehicles' nominal speed-up) and, per system, the offset that
maps that system's clock onto it (:class:`SystemClock`).

The offset is learned from receipt times: ``received - stamped`` is the true offset
plus that message's latency, so its minimum over a short window is the offset plus
the smallest latency seen. A window (rather than the minimum for ever) follows a
remote clock that runs a little slow, as a loaded simulator's does.

What cannot be true is refused and counted, never believed:
- a stamp that maps into the future (``ahead``): a forged or corrupt frame;
- a stamp older than the newest of its kind from that system (``stale``): reordered
  or duplicated on the way; only the newest report of each kind is kept;
- a jump is believed only as a reboot: when every report of the system, at least
  ``RESYNC_REPORTS`` of them over at least ``RESYNC_SPAN_S``, was refused and all
  agree on one new offset. An attacker who cannot stop the real stream
  never gets there; a system that really rebooted does.
"""
from __future__ import annotations

import socket
import time
from collections import deque
from dataclasses import dataclass, field

OFFSET_WINDOW_S = 2.0    # how far back the minimum-latency offset looks
MAX_AHEAD_S = 0.5        # a stamp mapping further into the future than this is refused
RESYNC_REPORTS = 10      # consecutive refused reports that agree on one new offset ...
RESYNC_SPAN_S = 1.0      # ... spread over at least this long: the system rebooted
RESYNC_AGREE_S = 0.5     # how close their offsets must be to count as one
DELAY_WINDOW_S = 60.0    # how far back the smallest TIMESYNC round trip is looked for
MAX_ROUND_TRIP_S = 10.0  # a longer "round trip" is not one of ours: ignored


class ControllerClock:
    """The controller's own time in seconds: the monotonic wall clock times ``speedup``.

    ``speedup`` is how fast the vehicles' time runs against the wall (a SITL shim
    at ``--speedup 10``); 1 for real aircraft.
    """

    lockstep = False

    def __init__(self, speedup: float = 1.0):
        self.speedup = speedup
        self._wall0_s = time.monotonic()

    def now_s(self) -> float:
        return (time.monotonic() - self._wall0_s) * self.speedup

    def at_wall_s(self, wall_s: float) -> float:
        """A ``time.monotonic()`` reading on this clock."""
        return (wall_s - self._wall0_s) * self.speedup

    def wall_wait_s(self, seconds: float) -> float:
        """Wall seconds to wait for ``seconds`` of this clock to pass."""
        return max(0.0, seconds) / self.speedup


class LockstepClock:
    """The SITL shim's simulated time, moved only by this controller (``sitl_shim --lockstep``).

    :meth:`advance_to` asks the shim to step its world to a time and waits for its
    answer; nothing passes in between, however long a tick takes. Every message
    handled after that is received at that time: the same flight, bit for bit, on a
    quiet machine or a busy one.
    """

    lockstep = True
    speedup = float("inf")

    def __init__(self, address: tuple[str, int], timeout_s: float = 30.0, pace: float | None = None):
        """``pace``: at most that many simulated seconds a wall second (None: as fast as the CPU
        allows). Only when a step is asked changes, never what it answers: the same flight, at a
        speed the live map can be watched at."""
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.connect(address)
        self.sock.settimeout(timeout_s)
        self.t_s = 0.0
        self.pace = pace
        self._due_wall_s: float | None = None   # when the last step asked was due (monotonic s), paced

    def now_s(self) -> float:
        return self.t_s

    def at_wall_s(self, wall_s: float) -> float:
        return self.t_s

    def wall_wait_s(self, seconds: float) -> float:
        return 0.0

    def advance_to(self, t_s: float) -> None:
        """Step the shim's world to ``t_s`` (it answers ``AT t``)."""
        if self.pace is not None:
            self._wait_for_pace(t_s, self.pace)
        self.t_s = t_s   # from here on whatever arrives was sent by t_s at the latest
        self.sock.send(b"STEP %.9f" % t_s)
        try:
            while True:
                words = self.sock.recv(64).split()
                if len(words) == 2 and words[0] == b"AT" and float(words[1]) >= t_s - 1e-6:
                    return
        except (socket.timeout, OSError) as exc:
            raise RuntimeError(f"lock-step: the SITL shim did not step to {t_s:.3f} s ({exc})") from None

    def _wait_for_pace(self, t_s: float, pace: float) -> None:
        """Sleep until the step to ``t_s`` is due: the simulated time since the last step over
        ``pace`` after that one was due. A step already late is due now, so a stall (a slow tick,
        a wait for an answer) is not caught up afterwards faster than ``pace``."""
        now = time.monotonic()
        due = now if self._due_wall_s is None else max(now, self._due_wall_s + (t_s - self.t_s) / pace)
        if due > now:
            time.sleep(due - now)
        self._due_wall_s = due

    def close(self) -> None:
        self.sock.close()


class LinkDelay:
    """The one-way delay to and from one system: half its smallest TIMESYNC round trip lately.

    Receipt times alone cannot tell a steady latency from a clock offset (both move
    ``received - stamped`` alike), so a report 500 ms old would look fresh. A round
    trip measures it, assuming the two directions are alike; until one is measured,
    or in lock-step (no time passes in flight), it is 0.
    """

    def __init__(self, window_s: float = DELAY_WINDOW_S):
        self.window_s = window_s
        self._trips: deque[tuple[float, float]] = deque()  # (received_s, round trip s), rising: a min-queue

    @property
    def one_way_s(self) -> float:
        return self._trips[0][1] / 2 if self._trips else 0.0

    def on_reply(self, sent_s: float, received_s: float) -> None:
        """A TIMESYNC answer echoing ``sent_s`` (our clock), received at ``received_s``."""
        trip = received_s - sent_s
        if not 0.0 <= trip <= MAX_ROUND_TRIP_S:
            return
        while self._trips and self._trips[-1][1] >= trip:
            self._trips.pop()
        self._trips.append((received_s, trip))
        while self._trips[0][0] < received_s - self.window_s and len(self._trips) > 1:
            self._trips.popleft()


@dataclass
class ClockCounts:
    accepted: int = 0
    ahead: int = 0          # refused: mapped into the future
    stale: int = 0          # refused: not newer than the newest of its kind
    resyncs: int = 0        # the system's clock was re-learned (it rebooted)
    # the largest change of offset a re-learning made, s: a reboot's is its uptime, a stalled
    # simulator catching up a second or two; a forged jump believed would show as its size
    largest_resync_s: float = 0.0


@dataclass
class SystemClock:
    """One remote system's boot clock on the controller's clock."""

    window_s: float = OFFSET_WINDOW_S
    counts: ClockCounts = field(default_factory=ClockCounts)
    latency_s: float = 0.0   # the smallest one-way delay (:class:`LinkDelay`): the offset includes it
    _samples: deque = field(default_factory=deque)     # (received_s, offset_s), offsets rising: a min-queue
    _newest: dict = field(default_factory=dict)        # kind -> newest stamp accepted (remote seconds)
    _refused: dict = field(default_factory=dict)   # since the last accepted report: since_s, n, lo, hi

    @property
    def offset_s(self) -> float | None:
        """Controller time minus remote time (plus the smallest latency lately seen)."""
        return self._samples[0][1] if self._samples else None

    def accept(self, kind: str, stamped_s: float, received_s: float) -> float | None:
        """The controller time of a report stamped ``stamped_s`` (remote clock) and received
        at ``received_s`` (controller clock); None if it cannot be true or is not the newest."""
        sample = received_s - stamped_s
        offset = self.offset_s
        if offset is None:
            return self._take(kind, stamped_s, received_s, sample)
        if sample < offset - MAX_AHEAD_S:  # it would have arrived before it was sent
            return self._refuse("ahead", kind, stamped_s, received_s, sample)
        newest = self._newest.get(kind)
        if newest is not None and stamped_s <= newest:
            return self._refuse("stale", kind, stamped_s, received_s, sample)
        return self._take(kind, stamped_s, received_s, sample)

    def _take(self, kind: str, stamped_s: float, received_s: float, sample: float) -> float:
        self._refused.clear()
        self._push(received_s, sample)
        self._newest[kind] = stamped_s
        self.counts.accepted += 1
        return stamped_s + self.offset_s - self.latency_s  # type: ignore[operator]  # just pushed: not None

    def _push(self, received_s: float, sample: float) -> None:
        while self._samples and self._samples[-1][1] >= sample:
            self._samples.pop()
        self._samples.append((received_s, sample))
        while self._samples[0][0] < received_s - self.window_s and len(self._samples) > 1:
            self._samples.popleft()

    def _refuse(self, why: str, kind: str, stamped_s: float, received_s: float, sample: float) -> float | None:
        setattr(self.counts, why, getattr(self.counts, why) + 1)
        r = self._refused
        if not r:
            r.update(since_s=received_s, n=0, lo=sample, hi=sample)
        r["n"] += 1
        r["lo"], r["hi"] = min(r["lo"], sample), max(r["hi"], sample)
        if (r["n"] >= RESYNC_REPORTS and received_s - r["since_s"] >= RESYNC_SPAN_S
                and r["hi"] - r["lo"] <= RESYNC_AGREE_S):
            return self._resync(kind, stamped_s, received_s, r["lo"])
        return None

    def _resync(self, kind: str, stamped_s: float, received_s: float, offset_s: float) -> float:
        """Every report for a while refused, all agreeing on one new offset: the system rebooted."""
        before = self.offset_s
        if before is not None:
            self.counts.largest_resync_s = round(max(self.counts.largest_resync_s, abs(offset_s - before)), 3)
        self._samples.clear()
        self._newest.clear()
        self.counts.resyncs += 1
        self._push(received_s, offset_s)
        return self._take(kind, stamped_s, received_s, max(received_s - stamped_s, offset_s))
