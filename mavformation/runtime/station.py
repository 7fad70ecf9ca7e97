"""What every part of a run shares: the mission, the options, the log, the clock, the links
and their router, the vehicles and the target feeds.

Time is the controller's own (:class:`ControllerClock`), or in lock-step the shim's
(:class:`LockstepClock`), and every system's stamps are mapped onto it by that system's
own clock (``mav.clock``). The parts (preflight, hand-over, the tick, health, outputs)
each hold this one station; none holds another's state.
"""
from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, TypeVar

import numpy as np

from ..geo import LocalFrame
from ..mav.clock import ControllerClock, LockstepClock
from ..mav.links import Link, LinkError, MavMessage, PeerPolicy, Router, Signing, open_link
from ..mav.tlog import TLog
from ..mav.vehicle import ANSWER_TIMEOUT_S, TargetFeed, Vehicle
from ..mission import Mission
from ..report import warm_up
from .drivers import AutopilotDriver, driver_for
from .view import ViewStyle

if TYPE_CHECKING:
    from ..plot import PlotSpec

HEARTBEAT_TIMEOUT_S = 3.0   # vehicle seconds without a heartbeat: the vehicle is lost
HEARTBEAT_TIMEOUT_MIN_WALL_S = 1.0  # a faster shim clock never makes it shorter than this
CONFIGURE_AT_ONCE = 25   # vehicles configured (or handed back) side by side

T = TypeVar("T")


@dataclass
class RunOptions:
    speedup: float = 1.0          # how fast the vehicles' clock runs (the shim's --speedup)
    exit_mode: str = "LOITER"
    preflight_timeout_s: float = 20.0
    answer_timeout_s: float = ANSWER_TIMEOUT_S  # a command's wait for its ACK before it is sent again
    quiet: bool = False
    key: bytes | None = None
    tlog_path: str | None = None   # a .tlog of everything sent and received
    companion: int | None = None   # fly this vehicle only; the others are neighbours, heard not commanded
    view: ViewStyle = "table"      # the live view: table, json (lines on stdout) or quiet
    peer_policy: PeerPolicy = "first"  # udpin: answer a system at the first address heard, or its latest
    require_signing: bool = False  # refuse to fly a vehicle whose frames are not signed with the key
    lockstep: tuple[str, int] | None = None  # the shim's STEP port: time moves only when we say
    lockstep_pace: float | None = None     # lock-step at most this many times real time (None: unpaced)
    outputs: tuple[str, ...] = ()  # --out: other ground stations, every vehicle's traffic relayed to each
    realtime_priority: int | None = None  # --realtime: the tick's thread SCHED_FIFO at this priority
    # run --report: the report so far (marked interrupted), its history arrays and plot spec, handed
    # over every few seconds while flying, so that a run killed outright leaves what it flew
    checkpoint: Callable[[dict, dict, PlotSpec], None] | None = None


class Station:
    """The links opened (each expecting its systems), the router over them, and a
    :class:`Vehicle` or :class:`TargetFeed` for every system the mission names."""

    def __init__(self, mission: Mission, vehicle_links: dict[int, str], target_link: str | dict[int, str],
                 options: RunOptions, log: Callable[[str], None]):
        self.m, self.opt, self.log = mission, options, log
        self.frame = LocalFrame(mission.home.lat_deg, mission.home.lon_deg, mission.home.alt_m)
        if self.opt.companion is not None and self.opt.companion not in mission.vehicle_ids:
            raise ValueError(f"--companion {self.opt.companion} is not a vehicle of {mission.source}")
        if self.opt.require_signing and not self.opt.key:
            raise ValueError("--require-signing needs --key FILE: there is no key to check signatures with")
        self.clock: ControllerClock | LockstepClock = (
            LockstepClock(self.opt.lockstep, pace=self.opt.lockstep_pace) if self.opt.lockstep
            else ControllerClock(self.opt.speedup))
        # every system the controller knows, and the one link it is flown on
        self.assign = {**{vid: vehicle_links[vid] for vid in mission.vehicle_ids}, **_target_links(mission, target_link)}
        # and the system id it has on that link (a vehicle's sysid, where it gives one)
        self.wire = {**{v.id: v.system_id for v in mission.vehicles}, **{t.sysid: t.sysid for t in mission.all_targets}}
        _check_system_ids(self.assign, self.wire)
        self.signing = Signing(self.opt.key)
        self.links = self._open_links()
        tlog = TLog(self.opt.tlog_path) if self.opt.tlog_path else None
        self.router = Router(self.links, self.assign, self._dispatch, tlog, self.wire)
        self.vehicles = {vid: Vehicle(vid, self.router, self.opt.answer_timeout_s) for vid in mission.vehicle_ids}
        self.specs = {spec.id: spec for spec in mission.vehicles}
        # the vehicles this process commands: all of them from a ground station, one on a companion
        self.own = set(self.vehicles) if self.opt.companion is None else {self.opt.companion}
        self.targets = [TargetFeed(t.sysid) for t in mission.all_targets]  # the mission's order
        self.target = self.targets[0]
        warm_up(len(mission.vehicles))
        self._feeds = {feed.sysid: feed for feed in self.targets}
        self.warnings: list[str] = []

    def _open_links(self) -> dict[str, Link]:
        """One link per connection string, expecting the systems assigned to it; on a bad one
        (LinkError) those already open are closed again."""
        expected: dict[str, set[int]] = {}
        for sysid, spec in self.assign.items():
            expected.setdefault(spec, set()).add(self.wire[sysid])
        links: dict[str, Link] = {}
        try:
            for spec in sorted(expected):
                links[spec] = open_link(spec, self.signing, expected[spec], self.opt.peer_policy)
        except LinkError:
            for link in links.values():
                link.close()
            raise
        return links

    def _dispatch(self, msg: MavMessage, wall_s: float, sysid: int) -> None:
        received_s = self.clock.at_wall_s(wall_s)
        feed = self._feeds.get(sysid)
        if feed is not None:
            feed.on_message(msg, received_s, wall_s)
        elif sysid in self.vehicles:
            self.vehicles[sysid].on_message(msg, received_s, wall_s)

    def warn(self, text: str) -> None:
        """A warning for the log and for the report."""
        self.warnings.append(text)
        self.log(f"WARNING {text}")

    def driver(self, vid: int) -> AutopilotDriver:
        """A commanded vehicle's driver, by its heartbeat: preflight refused a vehicle without one."""
        driver = driver_for(self.vehicles[vid])
        assert driver is not None
        return driver

    def now_s(self) -> float:
        """The controller's clock (run at ``speedup``); every report is mapped onto it."""
        return self.clock.now_s()

    def pass_until(self, t_s: float) -> None:
        """Let the vehicles' time reach ``t_s``: wait for it, or (lock-step) step the world to it."""
        if isinstance(self.clock, LockstepClock):
            self.clock.advance_to(t_s)
            self.router.sync()
        else:
            time.sleep(min(self.clock.wall_wait_s(t_s - self.now_s()), 0.05))

    def heard(self, v: Vehicle, timeout_s: float = HEARTBEAT_TIMEOUT_S) -> bool:
        """Heard lately: within ``timeout_s`` of vehicle time (and never less than 1 s of wall
        time, unless lock-step)."""
        return bool(self.heard_all([v], np.array([timeout_s]))[0])

    def heard_all(self, vs: list[Vehicle], timeout_s: np.ndarray) -> np.ndarray:
        """:meth:`heard` for each vehicle, with its own timeout: one array op for a fleet."""
        if self.clock.lockstep:
            heard_s = np.array([math.nan if v.heard_s is None else v.heard_s for v in vs])
            return self.now_s() - heard_s <= timeout_s
        heard_wall_s = np.array([math.nan if v.heard_wall_s is None else v.heard_wall_s for v in vs])
        return time.monotonic() - heard_wall_s <= np.maximum(timeout_s / self.opt.speedup,
                                                             HEARTBEAT_TIMEOUT_MIN_WALL_S)

    def close(self) -> None:
        """The router (and with it every link and the .tlog), then a lock-step clock's socket."""
        self.router.close()
        if isinstance(self.clock, LockstepClock):
            self.clock.close()


def side_by_side(job: Callable[[int], T], vids: list[int]) -> list[T]:
    """``job`` of each vehicle, ``CONFIGURE_AT_ONCE`` of them at a time; the results in order."""
    with ThreadPoolExecutor(max_workers=max(1, min(len(vids), CONFIGURE_AT_ONCE))) as pool:
        return list(pool.map(job, vids))


def _check_system_ids(assign: dict[int, str], wire: dict[int, int]) -> None:
    """Every system id a MAVLink byte can carry (1..254: 255 is the ground station), and one
    system of each id on a link; ValueError names the first that is not."""
    on_link: dict[tuple[str, int], int] = {}
    for sysid, spec in sorted(assign.items()):
        wire_id = wire[sysid]
        if not 1 <= wire_id <= 254:
            raise ValueError(f"vehicle {sysid}: system id {wire_id} is past MAVLink's 1..254; "
                             "give it a sysid in the mission (each link numbers its own systems)")
        other = on_link.setdefault((spec, wire_id), sysid)
        if other != sysid:
            raise ValueError(f"systems {other} and {sysid} both fly as system id {wire_id} on {spec}; "
                             "one link carries one system of an id")


def _target_links(mission: Mission, given: str | dict[int, str]) -> dict[int, str]:
    """Every target's connection by sysid: one string for the one target, or one each."""
    links = given if isinstance(given, dict) else {mission.target.sysid: given}
    missing = [t.name for t in mission.all_targets if t.sysid not in links]
    if missing:
        raise ValueError(f"no connection for target(s) {', '.join(missing)}")
    return {t.sysid: links[t.sysid] for t in mission.all_targets}

