"""The ground-station controller: one run's parts composed, and the loop that drives them.

Each part does one job (docs/design.md): :class:`Station` the links, router, clock and
vehicles they share; :class:`Preflight` identifies and configures; :class:`HandOver`
engages and hands back; :class:`Tick` flies the paper's sum (19) once a step;
:class:`Health` judges the target, the links and who was taken; :class:`Outputs` gives
the report, the live view, the map and the forwarded traffic. What differs by autopilot
is in its driver (``drivers.py``). Whatever ends the run (mission over, Ctrl+C, SIGTERM,
the target lost, an error), every vehicle is commanded to the exit mode and each
command's ACK is checked.
"""
from __future__ import annotations

import gc
import signal
import threading
import time
from typing import Any, Callable

from ..mav.vehicle import Vehicle
from ..mission import Mission
from ..report import Recorder
from . import realtime
from .air import AirSense
from .errors import PreflightError, TargetLost
from .flight import Flight, Sensed, Seen
from .handover import HANDBACK_RETRIES, HandOver
from .health import Health
from .mapfeed import MapSink
from .outputs import Outputs
from .preflight import PREFLIGHT_RETRIES, FlightLimits, Preflight, telemetry_rates
from .station import RunOptions, Station
from .tick import Tick

# the names this module has always given: the CLI's, the tests' and the benchmarks' way in
__all__ = ["Controller", "Flight", "FlightLimits", "HANDBACK_RETRIES", "PREFLIGHT_RETRIES", "PreflightError",
           "RunOptions", "Seen", "Sensed", "TargetLost", "telemetry_rates"]


class Controller:
    """A run: preflight, engage, the tick loop, disengage; its parts each own their state."""

    def __init__(self, mission: Mission, vehicle_links: dict[int, str], target_link: str | dict[int, str],
                 options: RunOptions | None = None, log: Callable[[str], None] = print):
        self.st = Station(mission, vehicle_links, target_link, options or RunOptions(), log)
        self.m, self.opt, self.log = mission, self.st.opt, log
        self.clock, self.router, self.links = self.st.clock, self.st.router, self.st.links
        self.vehicles, self.specs, self.own = self.st.vehicles, self.st.specs, self.st.own
        self.health = Health(self.st)
        self.outputs = Outputs(self.st, self.health)
        self.preflight = Preflight(self.st)
        self.handover = HandOver(self.st, self.preflight, self.health)
        self.tick = Tick(self.st, self.preflight, self.health, self.handover, self.outputs)
        self.stop_requested = threading.Event()
        self.partial_report: dict | None = None  # the report up to an error that ended the run
        self.disengage_outcome: dict[int, str] = {}

    # ----- what the CLI, the tests and the benchmarks read -----------------------
    @property
    def map(self) -> MapSink | None:
        return self.outputs.map

    @map.setter
    def map(self, sink: MapSink | None) -> None:
        self.outputs.map = sink

    @property
    def recorder(self) -> Recorder | None:
        return self.tick.recorder

    @property
    def warnings(self) -> list[str]:
        return self.st.warnings

    @property
    def lost_at_s(self) -> dict[int, float]:
        return self.health.lost_at_s

    @property
    def taken(self) -> dict[int, tuple[float, str]]:
        return self.health.taken

    @property
    def target_lost_at_s(self) -> float | None:
        return self.health.target_lost_at_s

    @property
    def tick_wall_s(self) -> list[float]:
        return self.outputs.tick_wall_s

    def now_s(self) -> float:
        return self.st.now_s()

    def engage(self) -> None:
        self.handover.engage()

    def disengage(self) -> dict[int, str]:
        return self.handover.disengage()

    # the parts' steps the decision tests drive one at a time
    def _pass_until(self, t_s: float) -> None:
        self.st.pass_until(t_s)

    def _check_links(self, vs: list[Vehicle], now: float, t_s: float) -> bool:
        return self.health.check_links(vs, now, t_s)

    def _check_target(self, now: float, t0: float) -> None:
        self.health.check_target(now, t0)

    def _tick(self, f: Flight, now: float) -> None:
        self.tick(f, now)

    def _report(self) -> dict:
        assert self.recorder is not None  # callers check that a tick was flown
        return self.outputs.report(self.recorder)

    # ----- the run ------------------------------------------------------------------
    def fly(self) -> dict:
        """The tick loop: read the links, snapshot, step, setpoints, send, record, show."""
        # what setup made stays: the collector no longer walks it on each of its passes, some of
        # them in a tick (at 250 vehicles tick p99 0.2-0.6 ms lower, three alternating pairs)
        gc.collect()
        gc.freeze()
        try:
            return self._fly()
        finally:
            gc.unfreeze()

    def _fly(self) -> dict:
        f = Flight(self.m, [self.vehicles[i] for i in self.m.vehicle_ids], self.own, self.preflight.limits,
                   self.now_s(), self.preflight.timesync_ids())
        if self.m.tracking.law == "standoff":
            f.air = self.outputs.air = AirSense(self.m, self.st.warn)
        self.outputs.flight_began(f.t0)
        next_t, end_t = f.t0, f.t0 + self.m.duration_s
        while not self.stop_requested.is_set():
            now = self.now_s()
            if now < next_t - 1e-9:
                self.st.pass_until(next_t)
                continue
            if now >= end_t:
                break
            wall0 = time.perf_counter()
            if now - next_t > self.m.step_s:  # fell behind: count the ticks skipped
                self.outputs.missed_ticks += int((now - next_t) / self.m.step_s)
                next_t = now
            next_t += self.m.step_s
            # every send of the tick held, then packed and sent by the I/O thread once the tick is
            # done (lock-step: here, before the world may step). Woken any sooner, that thread
            # takes the GIL for its 250 sends while the tick waits: 2.5 ms a tick at 250 vehicles
            self.router.raise_pack_failures()   # the last tick's: the run ends as a failed pack always ended it
            with self.router.aside(), self.router.batch(defer=not self.clock.lockstep):
                self.tick(f, now)
            self.outputs.tick_wall_s.append(time.perf_counter() - wall0)
            if not self.clock.lockstep:   # lock-step: the I/O thread serves the step's sync instead
                self.router.ahead_of(time.monotonic() + self.clock.wall_wait_s(next_t - self.now_s()))
            if self.recorder is not None:
                self.outputs.checkpoint(self.recorder)
        if self.recorder is None:
            raise RuntimeError("the run ended before its first tick")
        return self._report()

    def run(self) -> dict:
        """The whole mission; vehicles are handed back in the exit mode whatever happens."""
        old: dict[signal.Signals, Any] = {}

        def request_stop(*_: object) -> None:
            self.stop_requested.set()
        if threading.current_thread() is threading.main_thread():
            old = {s: signal.signal(s, request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            with realtime.scheduled(self.opt.realtime_priority):  # this thread ticks; those it starts stay ordinary
                return self._run()
        finally:
            for s, h in old.items():
                signal.signal(s, h)

    def _run(self) -> dict:
        """Preflight, engage, fly, and the hand-back, the run's threads started here."""
        self.router.start()
        self.outputs.start()
        engaged = False
        try:
            self.preflight.run()
            engaged = True  # from here on, vehicles may have been commanded: always disengage
            self.engage()
            try:
                report = self.fly()
            except Exception as exc:
                # what was flown up to the failure is kept: the CLI writes it as the report
                if self.recorder is not None and self.recorder.ticks:
                    self.partial_report = dict(self._report(), aborted=str(exc))
                raise
            report["interrupted"] = self.stop_requested.is_set()
            return report
        finally:
            self.handover.stop_keepalive()
            try:
                if engaged:
                    self.disengage_outcome = self.disengage()
            finally:
                self.outputs.close()
                self.st.close()
