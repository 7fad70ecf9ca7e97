"""The ground-station controller: preflight, engage, the tick loop, disengage.

Every tick takes a snapshot of what MAVLink last said (positions converted to the
mission's local frame once, here, with their ages), runs the same ``step`` as the
offline simulator, turns each vehicle's summed yaw rate into an attitude setpoint
and sends it. Time is the controller's own (:class:`ControllerClock`); every
system's stamps are mapped onto it by that system's own clock (``mav.clock``), so
aircraft booted minutes apart, and a target booted later, are never mixed.
Nothing is commanded until every link is known to carry the system it was given
for. Whatever ends the run (mission over, Ctrl+C, SIGTERM, the target lost, an
error), every vehicle is commanded to the exit mode and each command's ACK is checked.
"""
from __future__ import annotations

import gc
import math
import signal
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
import threading
import time
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Callable, TypeVar

import numpy as np

from ..estimation import Estimate, TargetEstimate, agents_estimate, target_estimator
from ..geo import LocalFrame
from ..mav import mav
from ..mav.autopilots import Flavour
from ..mav.clock import ControllerClock, LockstepClock
from ..mav.forward import Forwarder
from ..mav.links import Link, LinkError, MavMessage, PeerPolicy, Router, Signing, open_link
from ..mav.tlog import TLog
from ..mav.vehicle import ANSWER_TIMEOUT_S, TargetFeed, Vehicle, send_attitudes, send_timesync
from ..mission import Mission, Telemetry
from ..model import advance
from ..lifecycle import FormationLife
from ..plan import Plan
from ..prediction import ARC_HORIZON_S, seen
from ..report import Recorder, initial_state, warm_up
from ..step import Snapshot, YawRates, step
from .schedule import Staggered, take_due
from .setpoints import SPEED_KP, SPEED_KP_MOVING, AttitudeLoops, attitude_setpoints, heading_setpoints
from . import realtime
from .air import AirSense
from .mapfeed import MapSink, live_frame
from .view import LiveView, ViewStyle

HEADING_PERIOD_S = 0.25     # the heading profile re-sends its command at 4 Hz of vehicle time
DEFAULT_ROLL_TCONST_S = 0.5  # ArduPlane's default RLL2SRV_TCONST, if a vehicle does not say
DEFAULT_PITCH_MIN_DEG, DEFAULT_PITCH_MAX_DEG = -25.0, 20.0  # ArduPlane's PTCH_LIM_MIN/MAX_DEG defaults
DEFAULT_TRIM_THROTTLE = 0.45  # ArduPlane's TRIM_THROTTLE default (45 %)
OFFBOARD_LEAD_S = 1.2       # PX4 enters OFFBOARD only after setpoints have flowed for a second
HOLD_PERIOD_S = 0.05        # the hold stream's period (vehicle time): well above PX4's 2 Hz floor

HEARTBEAT_TIMEOUT_S = 3.0   # vehicle seconds without a heartbeat: the vehicle is lost
HEARTBEAT_TIMEOUT_MIN_WALL_S = 1.0  # a faster shim clock never makes it shorter than this
POSITION_TIMEOUT_S = 3.0    # vehicle seconds without a believed position: the vehicle is lost too
TARGET_STALE_WARN_S = 2.0   # no target report for this long: say the estimate is being held
CONFIGURE_AT_ONCE = 25   # vehicles configured side by side at preflight
PREFLIGHT_RETRIES = 9       # a command or parameter read is tried this often before "no answer"
# the hand-back is the last word, and tried longer: at 30 % loss each way a try goes unanswered
# half the time, and ten tries left about one vehicle in 800 unconfirmed (seen once in CI); thirty
# leave one in 600 million
HANDBACK_RETRIES = 29
TIMESYNC_PERIOD_S = 5.0     # vehicle seconds between round-trip measurements (30 B each way)
# ticks the recorder buffers before judging them: its metrics over 128 ticks of 250 vehicles were
# 3-5 ms inside one tick; in blocks of 16 a tick carries an eighth of that (the report is the same)
LIVE_RECORD_BLOCK = 16
STOP_BURSTS, STOP_BURST_GAP_S = 2, 0.2  # streams stopped twice over, 0.2 s of vehicle time apart
VIEW_RATE_MIN_S = 0.5       # the live view's B/s over less vehicle time than this: not shown
QUIET_LISTEN_S = 2.5        # vehicle seconds heard before unread streams are stopped (ArduPlane's slowest: 1 Hz)
# what the controller reads or an autopilot sends only when asked or when something happens
# the autopilot's own wind estimate, by flavour: ArduPilot's WIND (ardupilotmega), PX4's WIND_COV
WIND_MESSAGE = {"ardupilot": mav.MAVLINK_MSG_ID_WIND, "px4": mav.MAVLINK_MSG_ID_WIND_COV}
NEVER_STOPPED = frozenset({"HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "COMMAND_ACK",
                           "PARAM_VALUE", "STATUSTEXT", "MESSAGE_INTERVAL", "AUTOPILOT_VERSION",
                           "TIMESYNC", "HOME_POSITION", "COMMAND_LONG", "COMMAND_INT"})


T = TypeVar("T")


class Seen(IntEnum):
    """What is known of a vehicle's position this tick; said to the log when it changes."""
    REPORTED = 0    # a report younger than ARC_HORIZON_S
    PREDICTED = 1   # older, its neighbours fly on a prediction of it
    DROPPED = 2     # too old even for that: out of its neighbours' formation terms


class PreflightError(RuntimeError):
    """The vehicles or the target are not ready; nothing was commanded."""


class TargetLost(RuntimeError):
    """No target report for the mission's ``target.lost_after_s``: the safe action ends the run."""


class HoldStream:
    """Wings-level setpoints at trim thrust, sent from a thread while the vehicles are engaged.

    PX4 enters OFFBOARD only once setpoints have been flowing, and leaves it when they
    stop, so they must flow before the mode change and until the control loop's own
    take over; sent every ``HOLD_PERIOD_S`` of vehicle time.
    """

    def __init__(self, vehicles: list[Vehicle], trim_throttle: list[float], clock: ControllerClock | LockstepClock):
        self.vehicles, self.clock = vehicles, clock
        self._level, self._trim = np.zeros(len(vehicles)), np.array(trim_throttle)  # wings level at trim
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="hold-stream", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            send_attitudes(self.vehicles[0].router, self.vehicles, self._level, self._level, self._trim,
                           int(self.clock.now_s() * 1000))
            self._stop.wait(self.clock.wall_wait_s(HOLD_PERIOD_S))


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
    outputs: tuple[str, ...] = ()  # --out: other ground stations, every vehicle's traffic relayed to each
    realtime_priority: int | None = None  # --realtime: the tick's thread SCHED_FIFO at this priority


class Controller:
    def __init__(self, mission: Mission, vehicle_links: dict[int, str], target_link: str | dict[int, str],
                 options: RunOptions | None = None, log: Callable[[str], None] = print):
        self.m, self.opt, self.log = mission, options or RunOptions(), log
        self.frame = LocalFrame(mission.home.lat_deg, mission.home.lon_deg, mission.home.alt_m)
        if self.opt.companion is not None and self.opt.companion not in mission.vehicle_ids:
            raise ValueError(f"--companion {self.opt.companion} is not a vehicle of {mission.source}")
        if self.opt.require_signing and not self.opt.key:
            raise ValueError("--require-signing needs --key FILE: there is no key to check signatures with")
        self.clock: ControllerClock | LockstepClock = (
            LockstepClock(self.opt.lockstep) if self.opt.lockstep else ControllerClock(self.opt.speedup))
        # every system the controller knows, and the one link it is flown on
        self.assign = {**{vid: vehicle_links[vid] for vid in mission.vehicle_ids}, **_target_links(mission, target_link)}
        self.signing = Signing(self.opt.key)
        self.links = self._open_links()
        tlog = TLog(self.opt.tlog_path) if self.opt.tlog_path else None
        self.router = Router(self.links, self.assign, self._dispatch, tlog)
        self.forwarder = self._open_outputs()
        self.vehicles = {vid: Vehicle(vid, self.router, self.opt.answer_timeout_s) for vid in mission.vehicle_ids}
        self.specs = {spec.id: spec for spec in mission.vehicles}
        # the vehicles this process commands: all of them from a ground station, one on a companion
        self.own = set(self.vehicles) if self.opt.companion is None else {self.opt.companion}
        self.targets = [TargetFeed(t.sysid) for t in mission.all_targets]  # the mission's order
        self.target = self.targets[0]
        warm_up(len(mission.vehicles))
        self._feeds = {feed.sysid: feed for feed in self.targets}
        self.stop_requested = threading.Event()
        self.view = LiveView(self.opt.view)
        self.map: MapSink | None = None  # the live map page (run --map), given by the CLI
        self.recorder: Recorder | None = None  # created at the first tick, kept for plots
        self.partial_report: dict | None = None  # the report up to an error that ended the run
        self.disengage_outcome: dict[int, str] = {}
        self.missed_ticks = 0
        self.stopped: dict[int, list[int]] = {}  # vehicle -> streams stopped at preflight
        self.asked: dict[int, list[int]] = {}    # vehicle -> streams asked after that (the wind's)
        self.air: AirSense | None = None
        self.tick_wall_s: list[float] = []
        self._traffic_from: tuple[float, dict] = (0.0, {})  # (controller time, Router.traffic) at the first tick
        self._view_traffic: tuple[float, dict] = (0.0, {})  # the same at the last live-view refresh
        self.limits: dict[int, dict[str, float]] = {}  # read at preflight, by meaning (autopilots.LIMITS)
        self.keepalive: HoldStream | None = None
        self.lost_at_s: dict[int, float] = {}  # vehicle -> mission time its heartbeat was lost
        self.target_lost_at_s: float | None = None
        self.targets_lost: dict[str, float] = {}  # several targets: name -> mission time it was lost
        self._targets_newly_lost: list[int] = []  # lost this tick, their groups' rule not applied yet
        self.warnings: list[str] = []
        self._heard_again: set[int] = set()
        self._target_stale_warned: set[int] = set()  # targets said to be silent (indices)
        self.taken: dict[int, tuple[float, str]] = {}  # vehicle -> (mission time, mode) it left our mode for
        self._in_control_seen: set[int] = set()  # seen in the control mode since the flight began

    def _open_links(self) -> dict[str, Link]:
        """One link per connection string, expecting the systems assigned to it; on a bad one
        (LinkError) those already open are closed again."""
        expected: dict[str, set[int]] = {}
        for sysid, spec in self.assign.items():
            expected.setdefault(spec, set()).add(sysid)
        links: dict[str, Link] = {}
        try:
            for spec in sorted(expected):
                links[spec] = open_link(spec, self.signing, expected[spec], self.opt.peer_policy)
        except LinkError:
            for link in links.values():
                link.close()
            raise
        return links

    def _open_outputs(self) -> Forwarder | None:
        """The --out ground stations, relayed every vehicle's and the target's frames; on a bad
        one (OutputError, a ValueError) the links are closed again."""
        if not self.opt.outputs:
            return None
        try:
            forwarder = Forwarder(self.opt.outputs, self._forward_up, self._flown)
        except ValueError:
            for link in self.links.values():
                link.close()
            raise
        self.router.relay = forwarder.relay
        return forwarder

    def _forward_up(self, frame: bytes, target_sysid: int, kind: str) -> bool:
        """A ground station's frame to the system it addresses; 0: to every vehicle."""
        sysids = [target_sysid] if target_sysid else list(self.m.vehicle_ids)
        return self.router.send_forwarded(frame, sysids, kind)

    def _flown(self, sysid: int) -> bool:
        """Whether this process still flies the vehicle (0: any vehicle), neither lost nor taken."""
        flying = self.own - set(self.lost_at_s)
        return bool(flying) if sysid == 0 else sysid in flying

    def _dispatch(self, msg: MavMessage, wall_s: float) -> None:
        sysid = msg.get_srcSystem()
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

    # ----- time ---------------------------------------------------------------
    def now_s(self) -> float:
        """The controller's clock (run at ``speedup``); every report is mapped onto it."""
        return self.clock.now_s()

    # ----- phases -------------------------------------------------------------
    def preflight(self) -> None:
        """Every link carries the system it was given for; then (and only then) each vehicle
        this process commands is asked for its telemetry and limits. Vehicles far enough apart."""
        deadline = time.monotonic() + self.opt.preflight_timeout_s
        self._identify(deadline)
        self._check_separation()  # where they are when first heard: before any time passes (lock-step)
        self._configure_all()
        self._quiet_links()
        if self.m.tracking.law == "standoff":
            self._ask_wind()
        targets = "the target" if len(self.targets) == 1 else f"{len(self.targets)} targets"
        self.log(f"preflight: {len(self.vehicles)} vehicles and {targets} heard on their own links; "
                 "airspeeds within limits")

    def _identify(self, deadline: float) -> None:
        """Wait for every vehicle's heartbeat and position, and a target report, each on its own link."""
        for vid, v in self.vehicles.items():
            if not v.wait(lambda s: s.autopilot is not None and s.position is not None,
                          max(0.1, deadline - time.monotonic())):
                raise PreflightError(self._unheard(vid, "no heartbeat and position"))
            if self.opt.require_signing and self.links[self.assign[vid]].counts.unsigned_by_sysid[vid]:
                raise PreflightError(f"vehicle {vid}: sends unsigned frames; --require-signing refuses it")
        for feed in self.targets:
            while feed.reports == 0:
                if time.monotonic() > deadline:
                    raise PreflightError(self._unheard(feed.sysid, "no GLOBAL_POSITION_INT", "target sysid"))
                time.sleep(0.05)

    def _unheard(self, sysid: int, what: str, noun: str = "vehicle") -> str:
        """Why a system was not heard: silence, another system on its link, or unsigned frames."""
        spec = self.assign[sysid]
        heard = sorted(s for s in self.router.heard_on[spec] if s != sysid)
        link = self.links[spec]
        why = f"{noun} {sysid}: {what} within {self.opt.preflight_timeout_s:g} s on {spec}"
        if link.counts.unsigned_by_sysid[sysid]:
            return why + f" (its frames arrive unsigned: refused, the link has a key)"
        if self.router.counts.misrouted[sysid]:
            return why + f" (it is heard on {', '.join(s for s, c in self.router.heard_on.items() if c[sysid])})"
        if heard:
            return why + f" (that link carries system(s) {', '.join(map(str, heard))} instead)"
        return why

    def _configure_all(self) -> None:
        """Commanded vehicles configured side by side, not one after another: on a lossy radio every
        unanswered request waits out its timeout, and three vehicles in a row waited three
        times as long. At most ``CONFIGURE_AT_ONCE`` at a time: 250 threads waiting on their
        answers at once starved the I/O thread of the GIL, and with the other core busy some
        parameter reads timed out (docs/speed.md). The first failure in vehicle order is the
        one reported."""
        for failure in self._side_by_side(self._configured, sorted(self.own)):
            if failure is not None:
                raise failure

    @staticmethod
    def _side_by_side(job: Callable[[int], T], vids: list[int]) -> list[T]:
        """``job`` of each vehicle, ``CONFIGURE_AT_ONCE`` of them at a time; the results in order."""
        with ThreadPoolExecutor(max_workers=max(1, min(len(vids), CONFIGURE_AT_ONCE))) as pool:
            return list(pool.map(job, vids))

    def _configured(self, vid: int) -> PreflightError | None:
        try:
            self._configure(vid)
        except PreflightError as exc:
            return exc
        return None

    def _configure(self, vid: int) -> None:
        """Telemetry rates, autopilot, profile, limits and airspeed of one commanded vehicle."""
        v, spec = self.vehicles[vid], self.specs[vid]
        flavour = v.flavour
        if flavour is None:
            raise PreflightError(f"vehicle {vid}: autopilot type {v.autopilot} in its heartbeat is "
                                 "neither ArduPilot nor PX4")
        if spec.profile == "heading" and flavour.name != "ardupilot":
            raise PreflightError(f"vehicle {vid}: profile heading needs ArduPlane's GUIDED; "
                                 f"fly {flavour.name} with profile attitude")
        for msg_id, hz in telemetry_rates(spec.telemetry).items():
            result = v.set_message_rate(msg_id, hz, retries=PREFLIGHT_RETRIES)
            name = mav.mavlink_map[msg_id].msgname
            if result is None:
                raise PreflightError(f"vehicle {vid}: no answer to SET_MESSAGE_INTERVAL ({name} at {hz:g} Hz) "
                                     f"after {PREFLIGHT_RETRIES + 1} tries")
            if result != mav.MAV_RESULT_ACCEPTED:
                raise PreflightError(f"vehicle {vid}: refused {name} at {hz:g} Hz ({_result_name(result)})")
        limits, missing = v.read_limits(retries=PREFLIGHT_RETRIES)
        if missing:
            raise PreflightError(f"vehicle {vid}: no answer for parameter(s) {', '.join(missing)}")
        if "roll_time_constant_s" not in limits:  # tuning only: a default will do
            self.log(f"vehicle {vid}: {flavour.params['roll_time_constant_s'][0]} not readable; "
                     f"taking {DEFAULT_ROLL_TCONST_S:g} s")
        self.limits[vid] = limits
        lo, hi = limits["airspeed_min_mps"], limits["airspeed_max_mps"]
        band = spec.airspeed_band_mps
        if band is not None and self.m.tracking.law == "standoff" and not lo <= band[0] / spec.airframe.eas2tas <= band[1] / spec.airframe.eas2tas <= hi:
            names = "..".join(flavour.params[k][0] for k in ("airspeed_min_mps", "airspeed_max_mps"))
            raise PreflightError(f"vehicle {vid}: mission airspeed band {band[0]:g}..{band[1]:g} m/s (true) is outside "
                                 f"its {names} {lo:g}..{hi:g}")
        if not lo <= spec.airspeed_mps <= hi:
            names = "..".join(flavour.params[k][0] for k in ("airspeed_min_mps", "airspeed_max_mps"))
            raise PreflightError(f"vehicle {vid}: mission airspeed {spec.airspeed_mps:g} m/s is outside "
                                 f"its {names} {lo:g}..{hi:g}")

    def _quiet_links(self) -> None:
        """Stop every stream a commanded vehicle sends that the controller does not read.

        Each message is stopped by SET_MESSAGE_INTERVAL -1, on this link only and until
        the autopilot reboots; ArduPlane's REQUEST_DATA_STREAM would do it in one message
        but saves the SRn_* rates to its EEPROM (persist_streamrates()). Disengage puts
        them back to their defaults. What arrives is what was heard since the link came
        up, and at least ``QUIET_LISTEN_S`` of vehicle time: the slowest default stream.
        """
        if self.clock.lockstep:  # a frozen world greets with one of everything it streams: no time passes
            self.router.sync()
        else:
            first = min(self.vehicles[vid].first_heard_s or self.now_s() for vid in self.own)
            for k in range(3):  # meanwhile the first round trips, for the link delay
                self._timesync()
                self._pass_until(first + QUIET_LISTEN_S * (k + 1) / 3)
        for vid in sorted(self.own):
            names = sorted(set(self.vehicles[vid].kinds_heard) - NEVER_STOPPED)
            ids = [i for i in (getattr(mav, f"MAVLINK_MSG_ID_{n}", None) for n in names) if i is not None]
            if ids:
                self.stopped[vid] = ids
        # in bursts, not one ACK at a time: thirty commands waiting out a lossy radio's timeouts
        # one by one took minutes; what still streams afterwards shows in link_bytes_per_s
        for _ in range(STOP_BURSTS):
            for vid, ids in sorted(self.stopped.items()):
                self.vehicles[vid].send_intervals({i: -1 for i in ids})
            if self.clock.lockstep:
                self.router.sync()   # frozen: the shim answers without time passing
            else:
                self._pass_until(self.now_s() + STOP_BURST_GAP_S)
        if self.stopped:
            self.log("telemetry: stopped what the controller does not read: " + "; ".join(
                f"vehicle {vid} {', '.join(mav.mavlink_map[i].msgname for i in ids)}"
                for vid, ids in sorted(self.stopped.items())))

    def _ask_wind(self) -> None:
        """The autopilot's own wind estimate, for the standoff law: ArduPilot's WIND, PX4's WIND_COV
        (which it does not stream unasked), at ``telemetry.wind_hz``. A refusal is no failure: the
        controller then estimates the wind itself (runtime/air.py)."""
        for vid in sorted(self.own):
            v, spec = self.vehicles[vid], self.specs[vid]
            msg_id = WIND_MESSAGE.get(v.flavour.name if v.flavour else "", None)
            if msg_id is None:
                continue
            result = v.set_message_rate(msg_id, spec.telemetry.wind_hz, retries=PREFLIGHT_RETRIES)
            if result != mav.MAV_RESULT_ACCEPTED:
                self.log(f"vehicle {vid}: {mav.mavlink_map[msg_id].msgname} not streamed "
                         f"({'no answer' if result is None else _result_name(result)}); the controller estimates the wind")
            self.asked[vid] = [msg_id]

    def _timesync_ids(self) -> list[int]:
        """Whose round trips are measured: each commanded vehicle and each target."""
        return [*sorted(self.own), *(feed.sysid for feed in self.targets)]

    def _timesync(self, sysids: list[int] | None = None) -> None:
        """A TIMESYNC request to each of ``sysids``, by default every commanded vehicle and
        target (see LinkDelay). Not in lock-step: nothing passes in flight there, and an answer
        read a step late would look slow."""
        if self.clock.lockstep:
            return
        now = self.now_s()
        # in a tick, held with the tick's sends (fly); in preflight, each sent as it is made
        for sysid in self._timesync_ids() if sysids is None else sysids:
            send_timesync(self.router, sysid, now)

    def _restore_streams(self, vid: int) -> None:
        """The streams stopped at preflight, and the ones asked, back to the autopilot's defaults
        (interval 0), in bursts as they were stopped."""
        ids = self.stopped.get(vid, []) + list(telemetry_rates(self.specs[vid].telemetry)) + self.asked.get(vid, [])
        for _ in range(STOP_BURSTS):
            self.vehicles[vid].send_intervals(dict.fromkeys(ids, 0))

    def _check_separation(self) -> None:
        """Refuse to engage vehicles closer than the mission's safe distance, in 3D."""
        ids = sorted(self.vehicles)
        pos = {}
        for vid in ids:
            p = self.vehicles[vid].position
            assert p is not None  # _identify waited for every vehicle's position
            pos[vid] = (*self.frame.to_local(p.lat_deg, p.lon_deg), p.rel_alt_m)
        close = [(a, b, math.dist(pos[a], pos[b])) for i, a in enumerate(ids) for b in ids[i + 1:]
                 if math.dist(pos[a], pos[b]) < self.m.engage_min_separation_m]
        if close:
            pairs = ", ".join(f"{a} and {b} {d:.1f} m" for a, b, d in close)
            raise PreflightError(f"vehicles too close to engage safely (3D, formation.engage_min_separation_m "
                                 f"{self.m.engage_min_separation_m:g} m): {pairs}; separate them first "
                                 "(altitude or position) and start again")

    def engage(self) -> None:
        """The control mode first (ArduPlane refuses DO_CHANGE_SPEED outside GUIDED and AUTO),
        then the airspeed. On PX4 OFFBOARD is entered only after a second of setpoints (PX4
        refuses it otherwise) that keep flowing until ``fly`` takes over."""
        streamed = [vid for vid in sorted(self.own) if self._flavour(vid).streams_before_control]
        if streamed and self.clock.lockstep:
            self._lead_in([self.vehicles[vid] for vid in streamed])
        elif streamed:
            self.keepalive = HoldStream([self.vehicles[vid] for vid in streamed],
                                        [self.limits[vid]["trim_throttle"] for vid in streamed], self.clock)
            self.keepalive.start()
            time.sleep(self.clock.wall_wait_s(OFFBOARD_LEAD_S))
        for vid in sorted(self.own):
            v, spec = self.vehicles[vid], self.specs[vid]
            result = v.set_mode("CONTROL", retries=PREFLIGHT_RETRIES)
            if result != mav.MAV_RESULT_ACCEPTED:
                raise RuntimeError(f"vehicle {vid}: {self._flavour(vid).control_mode} {_not_accepted(result)}")
            if self._flavour(vid).name == "ardupilot":  # PX4 flies our thrust; ArduPlane holds this when it loiters
                result = v.command(mav.MAV_CMD_DO_CHANGE_SPEED, 0, spec.airspeed_mps, -1, retries=PREFLIGHT_RETRIES)
                if result != mav.MAV_RESULT_ACCEPTED:
                    raise RuntimeError(f"vehicle {vid}: airspeed {spec.airspeed_mps:g} m/s in GUIDED "
                                       + _not_accepted(result))
            if spec.profile == "heading":  # the autopilot holds the altitude on this path
                v.send_altitude(spec.altitude_m)
        modes = sorted({self._flavour(vid).control_mode for vid in self.own})
        self.log(f"engaged: vehicle(s) {sorted(self.own)} in {'/'.join(modes)} at the mission airspeed")

    def _flavour(self, vid: int) -> Flavour:
        """A commanded vehicle's flavour: preflight (_configure) refused one without."""
        flavour = self.vehicles[vid].flavour
        assert flavour is not None
        return flavour

    def _lead_in(self, vehicles: list[Vehicle]) -> None:
        """Lock-step: the hold stream's setpoints sent tick by tick as the world steps."""
        t = self.clock.now_s()
        level, trim = np.zeros(len(vehicles)), np.array([self.limits[v.sysid]["trim_throttle"] for v in vehicles])
        for k in range(int(round(OFFBOARD_LEAD_S / HOLD_PERIOD_S))):
            send_attitudes(self.router, vehicles, level, level, trim, int(self.clock.now_s() * 1000))
            self._pass_until(t + (k + 1) * HOLD_PERIOD_S)

    def _pass_until(self, t_s: float) -> None:
        """Let the vehicles' time reach ``t_s``: wait for it, or (lock-step) step the world to it."""
        if isinstance(self.clock, LockstepClock):
            self.clock.advance_to(t_s)
            self.router.sync()
        else:
            time.sleep(min(self.clock.wall_wait_s(t_s - self.now_s()), 0.05))

    def _heard(self, v: Vehicle, timeout_s: float = HEARTBEAT_TIMEOUT_S) -> bool:
        """Heard lately: within ``timeout_s`` of vehicle time (and never less than 1 s of wall
        time, unless lock-step)."""
        return bool(self._heard_all([v], np.array([timeout_s]))[0])

    def _heard_all(self, vs: list[Vehicle], timeout_s: np.ndarray) -> np.ndarray:
        """:meth:`_heard` for each vehicle, with its own timeout: one array op for a fleet."""
        if self.clock.lockstep:
            heard_s = np.array([math.nan if v.heard_s is None else v.heard_s for v in vs])
            return self.now_s() - heard_s <= timeout_s
        heard_wall_s = np.array([math.nan if v.heard_wall_s is None else v.heard_wall_s for v in vs])
        return time.monotonic() - heard_wall_s <= np.maximum(timeout_s / self.opt.speedup,
                                                             HEARTBEAT_TIMEOUT_MIN_WALL_S)

    def disengage(self) -> dict[int, str]:
        """Every vehicle to the exit mode, side by side (at most ``CONFIGURE_AT_ONCE`` at a time:
        one after another, a lossy radio's unanswered tries added up vehicle by vehicle); returns
        each one's outcome (retried, ACK checked), in vehicle order."""
        vids = [vid for vid in self.vehicles if vid in self.own]
        outcome = dict(zip(vids, self._side_by_side(self._hand_back, vids)))
        self.log("disengaged to " + self.opt.exit_mode + ": " +
                 ", ".join(f"vehicle {vid} {o}" for vid, o in outcome.items()))
        return outcome

    def _hand_back(self, vid: int) -> str:
        """One vehicle to the exit mode, unless a pilot has it or it is lost and not in our mode."""
        v = self.vehicles[vid]
        if vid in self.taken:  # the pilot's now: no mode command, nothing at all
            return f"taken, left in {v.mode_name}"
        if vid in self.lost_at_s:
            # a lost vehicle is left to its own failsafe unless it is back and still waits in GUIDED
            if not self._heard(v):
                return "lost, not heard"
            if not v.in_control_mode():
                return f"lost, left in {v.mode_name}"
        result = v.set_mode(self.opt.exit_mode, retries=HANDBACK_RETRIES)
        self._restore_streams(vid)
        return "ok" if result == mav.MAV_RESULT_ACCEPTED else (
            "no answer" if result is None else f"refused ({_result_name(result)})")

    # ----- the loop -------------------------------------------------------------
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
        f = Flight(self.m, [self.vehicles[i] for i in self.m.vehicle_ids], self.own, self.limits, self.now_s(),
                   self._timesync_ids())
        if self.m.tracking.law == "standoff":
            f.air = self.air = AirSense(self.m, self.warn)
        self._traffic_from = self._view_traffic = (f.t0, self.router.traffic_now())
        next_t, end_t = f.t0, f.t0 + self.m.duration_s
        while not self.stop_requested.is_set():
            now = self.now_s()
            if now < next_t - 1e-9:
                self._pass_until(next_t)
                continue
            if now >= end_t:
                break
            wall0 = time.perf_counter()
            if now - next_t > self.m.step_s:  # fell behind: count the ticks skipped
                self.missed_ticks += int((now - next_t) / self.m.step_s)
                next_t = now
            next_t += self.m.step_s
            # every send of the tick held, then packed and sent by the I/O thread once the tick is
            # done (lock-step: here, before the world may step). Woken any sooner, that thread
            # takes the GIL for its 250 sends while the tick waits: 2.5 ms a tick at 250 vehicles
            self.router.raise_pack_failures()   # the last tick's: the run ends as a failed pack always ended it
            with self.router.aside(), self.router.batch(defer=not self.clock.lockstep):
                self._tick(f, now)
            self.tick_wall_s.append(time.perf_counter() - wall0)
        if self.recorder is None:
            raise RuntimeError("the run ended before its first tick")
        return self._report()

    def _tick(self, f: "Flight", now: float) -> None:
        due = f.timesync.take(now)
        if due:
            self._timesync(due)
        reports = self._target_reports(f)
        self._check_target(now, f.t0)
        snap = self._sense(f, now)
        life = self._live(f, snap, now)
        for r in reports:  # the target's own word, kept beside the estimate: the report judges both
            life.recorder.observe_target_report(*r)
        rates = self._steer(f, snap, now)
        bank, saturated = self._command(f, snap, rates, now)
        life.recorder.observe(now - f.t0, snap.x, snap.y, snap.psi, snap.est.x_m, snap.est.y_m, rates,
                              saturated & f.own_mask & life.plan.active)
        if self.view.due():
            self._show(now - f.t0, f.vs, life, rates, snap.est, np.degrees(bank), snap.age)
        if self.map is not None and self.map.due():  # a frame for the map page, 5 Hz of wall time at most
            self.map.publish(live_frame(self, f, snap, life, now - f.t0))

    def _target_reports(self, f: "Flight") -> list[tuple[float, float, float, int]]:
        """New target reports into their estimators; (mission time, x, y, target) of each, for the recorder."""
        out = []
        for j, feed in enumerate(self.targets):
            for p in feed.drain():
                tx, ty = self.frame.to_local(p.lat_deg, p.lon_deg)
                f.estimators[j].report(p.t_s, tx, ty)
                out.append((p.t_s - f.t0, tx, ty, j))
        return out

    def _sense(self, f: "Flight", now: float) -> "Sensed":
        """Every vehicle's last report brought to now (predicted if stale), and the target estimate."""
        x0, y0, psi0, age, alt, airspeed, yaw_rate, ground_speed = self._reports(f.vs, now)
        targets = [e.estimate(now) for e in f.estimators]
        turn = np.where(np.isfinite(yaw_rate), yaw_rate, 0.0)
        if f.life is None:  # the first tick: the plan comes from these positions
            x, y, psi = advance(x0, y0, psi0, ground_speed, turn, age)
            first = agents_estimate(targets, np.array(self.m.target_of()))
            f.life = FormationLife(self.m, x, y, first.x_m, first.y_m,
                                   record_every=max(1, int(round(0.05 / self.m.step_s))), record_block=LIVE_RECORD_BLOCK)
            self.recorder = f.life.recorder
            f.life.recorder.set_initial(initial_state(self.m.vehicle_ids, x, y, psi, airspeed, alt, targets[0].x_m,
                                                      targets[0].y_m, self.target.motion_t_at(now)))
        est = agents_estimate(f.life.effective(targets), f.life.plan.target_of)
        x, y, psi, fresh = seen(f.life.plan, x0, y0, psi0, ground_speed, turn, age, est, self.m.predict_neighbours_s)
        return Sensed(x, y, psi, fresh, age, alt, airspeed, yaw_rate, turn, ground_speed, est, targets)

    def _live(self, f: "Flight", snap: "Sensed", now: float) -> FormationLife:
        """The formation's life this tick: re-planned without a lost vehicle, engaged once on orbit,
        and every change in what is known of a vehicle said."""
        life = f.life
        assert life is not None  # made by the first _sense
        t_s = now - f.t0
        lost = self._check_links(f.vs, now, t_s)
        if self._check_taken(f.vs, t_s) or lost:  # lost or taken: the others re-form without it
            life.without(frozenset(self.lost_at_s), snap.x, snap.y, snap.est)
        for j in self._targets_newly_lost:  # several targets: the lost one's group follows its rule
            alive = [t.name not in self.targets_lost for t in self.m.all_targets]
            what = life.target_lost(j, alive, snap.targets, snap.x, snap.y, t_s)
            self.warn(f"target {self.m.all_targets[j].name} lost at {t_s:.1f} s: {what}")
        self._targets_newly_lost = []
        why = life.next_phase(snap.x, snap.y, snap.est, t_s)
        if why is not None:
            self.log(f"{life.phase_label} from {t_s:.1f} s ({why}), blended over "
                     f"{self.m.phases[life.phase].transition_s:g} s")
        if life.try_engage(snap.x, snap.y, snap.est, t_s):
            self.log(f"formation engaged at {t_s:.1f} s" + (f" ({life.phase_label})" if life.phase else ""))
        seen_as = np.where(snap.age <= ARC_HORIZON_S, Seen.REPORTED,
                           np.where(snap.fresh, Seen.PREDICTED, Seen.DROPPED))
        for k in np.nonzero(seen_as != f.seen_before)[0]:
            vid = f.vs[k].sysid
            if vid not in self.lost_at_s:  # lost: out of the plan; _check_links says when it is back
                self._say_seen(vid, Seen(int(seen_as[k])), float(snap.age[k]), t_s)
        f.seen_before = seen_as
        return life

    def _steer(self, f: "Flight", snap: "Sensed", now: float) -> YawRates:
        """step() on the state each setpoint will meet when it lands, one link delay from now."""
        lead = np.array([v.delay.one_way_s if v.sysid in self.own else 0.0 for v in f.vs])
        xl, yl, psil = advance(snap.x, snap.y, snap.psi, snap.ground_speed, snap.turn, lead)
        ahead_s = float(lead[f.owned].mean()) if len(f.owned) else 0.0
        assert f.life is not None  # made by the first _sense
        est = (agents_estimate(f.life.effective([e.estimate(now + ahead_s) for e in f.estimators]), f.life.plan.target_of)
               if ahead_s > 0 else snap.est)  # no delay measured: the same
        # the kinematic V is the speed over the ground; a wild GPS speed falls back to the airspeed
        kin_speed = np.where(np.abs(snap.ground_speed - f.airspeed_target) < 0.5 * f.airspeed_target,
                             snap.ground_speed, f.airspeed_target)
        if f.air is None:
            return f.life.rates(now - f.t0, lambda plan: step(plan, Snapshot(xl, yl, psil, est, snap.fresh, kin_speed)))
        # the standoff law: the heading and true airspeed of the air velocity, ground less wind
        we, wn, heading, true_mps = f.air.sense(f.vs, now, snap.ground_speed * np.sin(snap.psi),
                                                snap.ground_speed * np.cos(snap.psi), snap.airspeed)
        air_snap = Snapshot(xl, yl, heading + (psil - snap.psi), est, snap.fresh, kin_speed, true_mps, we, wn)
        return f.life.rates(now - f.t0, lambda plan: step(plan, air_snap))

    def _command(self, f: "Flight", snap: "Sensed", rates: YawRates, now: float) -> tuple[np.ndarray, np.ndarray]:
        """Setpoints from the yaw rates, sent to each commanded vehicle at its own rate;
        (bank commanded, on the roll limit) per vehicle."""
        lim = f.limits
        airspeed_target = f.airspeed_target
        if rates.airspeed_cmd_mps is not None and f.air is not None:  # the standoff law's, true: as indicated
            airspeed_target = rates.airspeed_cmd_mps / f.air.eas2tas
        bank, pitch, thrust, saturated = attitude_setpoints(
            rates.total_rps, snap.yaw_rate, snap.airspeed, airspeed_target, snap.alt, f.alt_target,
            lim.roll_limit_rad, (lim.pitch_min_rad, lim.pitch_max_rad), lim.trim_throttle, f.loops,
            self.m.step_s, f.turn_eff, None if f.air is None else airspeed_target / f.airspeed_target,
            SPEED_KP if f.air is None else SPEED_KP_MOVING)
        send_heading = bool(f.heading.any()) and now >= f.next_heading_t
        if send_heading:
            f.next_heading_t = now + HEADING_PERIOD_S
            hdg, accel = heading_setpoints(rates.total_rps, snap.yaw_rate, snap.airspeed, snap.psi, f.heading_loops,
                                           HEADING_PERIOD_S, turn_efficiency=f.turn_eff)
        if self.keepalive is not None:  # the hold stream hands over to the real setpoints
            self.keepalive.stop()
            self.keepalive = None
        assert f.life is not None
        # held, as every send of the tick is (fly); lost: its own failsafe has it; a returning one
        # is not taken back
        flown = f.owned[f.life.plan.active[f.owned]]
        due = f.setpoints_due(flown[~f.heading[flown]], now)
        if len(due):
            send_attitudes(self.router, [f.vs[k] for k in due], bank[due], pitch[due], thrust[due], int(now * 1000))
        if send_heading:
            for k in flown[f.heading[flown]]:
                f.vs[k].send_heading(float(hdg[k]), float(accel[k]))
        # the heading profile sends no bank: its vehicles are never on our roll limit
        return bank, np.where(f.heading, False, saturated)

    def _report(self) -> dict:
        ticks = np.array(self.tick_wall_s) if self.tick_wall_s else np.zeros(1)
        assert self.recorder is not None  # callers check that a tick was flown
        return self.recorder.report("sitl" if self.opt.companion is None else "companion", {
            "controls": sorted(self.own),
            "missed_ticks": self.missed_ticks,
            "tick_latency_ms": {"p50": round(float(np.percentile(ticks, 50)) * 1e3, 3),
                                "p99": round(float(np.percentile(ticks, 99)) * 1e3, 3)},
            "target_reports": self.target.reports,
            "target_lost_at_s": self.target_lost_at_s,
            **({"targets": {t.name: {"sysid": t.sysid, "reports": feed.reports, "lost_at_s": self.targets_lost.get(t.name),
                                     "on_lost": t.on_lost} for t, feed in zip(self.m.all_targets, self.targets)}}
               if len(self.targets) > 1 else {}),
            "lost": {str(vid): round(t, 2) for vid, t in self.lost_at_s.items()},
            "taken": {str(vid): {"at_s": round(t, 2), "mode": mode} for vid, (t, mode) in self.taken.items()},
            "forwarding": self.forwarder.counts() if self.forwarder is not None else {},
            "warnings": self.warnings,
            "refused": self._refused_counts(),
            "link_bytes_per_s": self._link_rates(*self._traffic_from, by_message=True),
            **(self.air.summary() if self.air is not None else {}),
        })

    def _link_rates(self, t_from: float, before: dict, by_message: bool = False) -> dict:
        """Bytes per second of vehicle time that crossed each vehicle's link since ``t_from``,
        down (from it) and up (to it); by message type too if asked."""
        elapsed = max(self.now_s() - t_from, 1e-9)
        out: dict[str, dict] = {}
        for vid, counts in self.router.traffic_now().items():
            if vid not in self.vehicles:
                continue
            spent = counts - before.get(vid, Counter())
            row: dict = {way: round(sum(b for (d, _), b in spent.items() if d == way) / elapsed, 1)
                         for way in ("down", "up")}
            if by_message:
                for way in ("down", "up"):
                    row[f"{way}_by_message"] = {name: round(b / elapsed, 1) for (d, name), b
                                                in sorted(spent.items()) if d == way}
            out[str(vid)] = row
        return out

    def _refused_counts(self) -> dict:
        """What the link layer refused, per system and per link: forged, stale, foreign."""
        clocks = {str(vid): vars(v.clock.counts) for vid, v in self.vehicles.items()}
        for feed in self.targets:
            clocks[f"target {feed.sysid}"] = vars(feed.clock.counts)
        links = {spec: {k: v for k, v in vars(link.counts).items() if k != "unsigned_by_sysid"}
                 for spec, link in self.links.items()}
        route = {"misrouted": dict(self.router.counts.misrouted), "unexpected": dict(self.router.counts.unexpected)}
        return {"clock": clocks, "links": links, "routing": route}

    def _check_target(self, now: float, t0: float) -> None:
        """Warn when a target's reports stop. Past its ``lost_after_s``: with one target (or the
        last one) end the run (the safe action); with several, its group follows its rule."""
        for j, (target, feed) in enumerate(zip(self.m.all_targets, self.targets)):
            if target.name in self.targets_lost:
                continue
            last = feed.last_report_s
            silent = now - last if last is not None else float("inf")
            if silent < TARGET_STALE_WARN_S:
                if j in self._target_stale_warned:
                    self.log(f"target sysid {feed.sysid}: reporting again at {now - t0:.1f} s")
                self._target_stale_warned.discard(j)
                continue
            if j not in self._target_stale_warned:
                self._target_stale_warned.add(j)
                then = (f"every vehicle goes to {self.opt.exit_mode}" if len(self.targets) == 1 else
                        f"its group {'joins the nearest other target' if target.on_lost == 'join' else 'circles its last estimate'}")
                self.warn(f"target sysid {feed.sysid}: no report for {silent:.1f} s at {now - t0:.1f} s: "
                          f"flying on its estimate (extrapolated); at {target.lost_after_s:g} s without one {then}")
            if silent >= target.lost_after_s:
                self._target_lost(j, silent, now - t0)

    def _target_lost(self, j: int, silent_s: float, t_s: float) -> None:
        target, feed = self.m.all_targets[j], self.targets[j]
        self.targets_lost[target.name] = round(t_s, 2)
        if len(self.targets_lost) < len(self.targets):
            self._targets_newly_lost.append(j)
            return
        self.target_lost_at_s = round(t_s, 2)
        every = "" if len(self.targets) == 1 else "the last target: "
        raise TargetLost(f"{every}target sysid {feed.sysid}: no report for {silent_s:.1f} s "
                         f"(target.lost_after_s {target.lost_after_s:g}); every vehicle to {self.opt.exit_mode}")

    def _lost_because(self, vs: list[Vehicle], now: float) -> dict[int, str]:
        """Why each vehicle (by index) that can no longer be flown cannot: no heartbeat, or no
        position believed.

        A vehicle this process commands is lost after 3 s: it cannot be steered on a guess. A
        neighbour flown by its own companion is predicted for ``predict_neighbours_s`` first.
        """
        timeout_s = np.array([HEARTBEAT_TIMEOUT_S if v.sysid in self.own else
                              max(HEARTBEAT_TIMEOUT_S, self.m.predict_neighbours_s) for v in vs])
        heard = self._heard_all(vs, timeout_s)
        # heard, but every position refused (forged, replayed) or none sent: flying it on an
        # old position would steer it by a guess
        position_age_s = now - np.array([math.nan if v.position is None else v.position.t_s for v in vs])
        stale = position_age_s > np.maximum(POSITION_TIMEOUT_S, timeout_s)
        return {int(k): f"nothing heard for {timeout_s[k]:g} s" if not heard[k]
                else f"no position believed for {position_age_s[k]:.1f} s" for k in np.nonzero(~heard | stale)[0]}

    def _check_links(self, vs: list[Vehicle], now: float, t_s: float) -> bool:
        """Count vehicles lost after a heartbeat timeout; True if one was lost just now.

        The mission flies on with the rest. Only when every vehicle this process
        commands is lost does the run end.
        """
        newly: list[int] = []
        for k, why in self._lost_because(vs, now).items():
            v = vs[k]
            if v.sysid not in self.lost_at_s:
                newly.append(v.sysid)
                self.lost_at_s[v.sysid] = t_s
                self.warn(f"vehicle {v.sysid}: {why}: lost at {t_s:.1f} s; the formation re-forms without it, "
                          "its own failsafe has it")
        for vid in list(self.lost_at_s):
            v = self.vehicles[vid]
            if self._heard(v) and vid not in self._heard_again and vid not in self.taken:
                self._heard_again.add(vid)
                then = (f" (it is handed back to {self.opt.exit_mode} at the end if still in {v.mode_name})"
                        if v.in_control_mode() else "")
                self.log(f"vehicle {vid}: heard again in {v.mode_name}; not taken back into the formation{then}")
        if self.own <= set(self.lost_at_s) and self.taken:
            raise RuntimeError(f"vehicle(s) {sorted(self.own)}: none left to command (taken by a pilot: "
                               f"{sorted(self.taken)}; lost: {sorted(set(self.lost_at_s) - set(self.taken))})")
        if self.own <= set(self.lost_at_s):
            raise RuntimeError(f"vehicle(s) {sorted(self.own)}: all lost "
                               f"(nothing heard, or no position believed, for {HEARTBEAT_TIMEOUT_S:g} s)")
        return bool(newly)

    def _check_taken(self, vs: list[Vehicle], t_s: float) -> bool:
        """A commanded vehicle whose heartbeat left the control mode (a pilot on another ground
        station switched it, or its own failsafe did) is no longer commanded; True if one left just now.

        ArduPlane's heartbeat shows a mode change at once (Plane::set_mode() sends one). Only a
        vehicle seen in the control mode since the flight began counts: a heartbeat sent before
        engage and read after it is not a pilot. It is counted lost from then on (the plan drops
        it, the verdict counts it), and at the end left as it is.
        """
        newly = False
        for v in vs:
            vid = v.sysid
            if vid not in self.own or vid in self.lost_at_s:
                continue
            if v.in_control_mode():
                self._in_control_seen.add(vid)
            elif vid in self._in_control_seen:
                newly = True
                flavour = self._flavour(vid)
                self.taken[vid] = (t_s, v.mode_name)
                self.lost_at_s[vid] = t_s
                self.warn(f"vehicle {vid}: left {flavour.control_mode} for {v.mode_name} at {t_s:.1f} s "
                          "(another ground station or its failsafe): no longer commanded; the formation "
                          "re-forms without it")
        return newly

    def _show(self, t_s: float, vs: list[Vehicle], life: FormationLife, rates: YawRates, est: Estimate,
              bank_deg: np.ndarray, age: np.ndarray) -> None:
        """One refresh of the live view: what each vehicle is doing and how far off it is."""
        plan, err = life.plan, {}
        for link in plan.links:
            if link.check == "none":
                continue
            i, j = plan.ids.index(link.seeker_id), plan.ids.index(link.sought_id)
            if link.check == "angle":
                a = np.degrees(rates.bearing_rad[j] - rates.bearing_rad[i]) % 360.0
                err[link.seeker_id] = ((a - link.intended_angle_deg + 180) % 360 - 180, "deg")
        rates_now = self._link_rates(*self._view_traffic)
        # bytes over a few milliseconds (the first refresh, at the first tick) are no rate
        fresh = self.now_s() - self._view_traffic[0] >= VIEW_RATE_MIN_S
        self._view_traffic = (self.now_s(), self.router.traffic_now())
        rows = []
        for k, v in enumerate(vs):
            e, unit = err.get(v.sysid, (None, ""))
            rows.append({"id": v.sysid, "mode": self.mode_label(v),
                         "range_error_m": round(float(rates.range_m[k] - plan.orbit_m[k]), 2),
                         "setpoint_error": None if e is None else round(float(e), 1), "setpoint_unit": unit,
                         "bank_cmd_deg": round(float(bank_deg[k]), 1) if plan.active[k] else None,
                         "age_s": round(float(age[k]), 2),
                         "down_Bps": rates_now[str(v.sysid)]["down"] if fresh else None,
                         "up_Bps": rates_now[str(v.sysid)]["up"] if fresh else None})
        state = life.with_phase("engaged" if life.engaged else "tracking (formation not engaged yet)")
        assert self.recorder is not None  # made at the first tick, before any view
        settle = self.recorder.settle_time_s()
        if settle is not None:
            state += f", settled since {settle:.1f} s"
        self.view.show(t_s, rows, state)

    def mode_label(self, v: Vehicle) -> str:
        """A vehicle's mode as the live view and the map show it: LOST (mode) or TAKEN (mode)
        once it is out of the formation."""
        if v.sysid not in self.lost_at_s:
            return v.mode_name
        return f"{'TAKEN' if v.sysid in self.taken else 'LOST'} ({v.mode_name})"

    def _say_seen(self, vid: int, state: Seen, age_s: float, t_s: float) -> None:
        """A vehicle's reports resumed, stopped and it is predicted, or it dropped out."""
        if state == Seen.REPORTED:
            self.log(f"vehicle {vid}: position reported again at {t_s:.1f} s")
        elif state == Seen.PREDICTED:
            self.warn(f"vehicle {vid}: no position for {age_s:.1f} s at {t_s:.1f} s: its neighbours fly on "
                      f"a prediction of it (flown on by (5)) for up to {self.m.predict_neighbours_s:g} s")
        else:
            self.warn(f"vehicle {vid}: position {age_s:.1f} s old at {t_s:.1f} s: drops out of its "
                      "neighbours' formation terms")

    def _reports(self, vs: list[Vehicle], now: float) -> tuple[np.ndarray, ...]:
        """Each vehicle's last report in the local frame, its course, and its age (not moved on);
        one row of plain numbers a vehicle, then whole arrays (a per-vehicle loop of numpy
        scalars cost 2 ms a tick at 250 vehicles)."""
        nan = math.nan
        rows = np.array([(p.t_s, p.lat_deg, p.lon_deg, p.ve_mps, p.vn_mps, p.heading_deg or 0.0, p.rel_alt_m,
                          nan if v.airspeed_mps is None else v.airspeed_mps,
                          nan if v.attitude is None else v.attitude.heading_rate_rps)
                         for v in vs for p in (_position(v),)], dtype=float).reshape(len(vs), 9)
        t, lat, lon, ve, vn, heading_deg, alt, airspeed, yaw_rate = rows.T
        age = np.maximum(0.0, now - t)
        x, y = self.frame.to_local(lat, lon)
        speed = np.hypot(ve, vn)
        psi = np.where(speed > 1.0, np.arctan2(ve, vn), np.radians(heading_deg))
        airspeed = np.where(np.isnan(airspeed), speed, airspeed)
        return x, y, psi, age, alt, airspeed, yaw_rate, speed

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
        if self.forwarder is not None:
            self.forwarder.start()
        engaged = False
        try:
            self.preflight()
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
            if self.keepalive is not None:
                self.keepalive.stop()
            try:
                if engaged:
                    self.disengage_outcome = self.disengage()
            finally:
                self.view.close()
                if self.forwarder is not None:
                    self.forwarder.close()
                self.router.close()
                if isinstance(self.clock, LockstepClock):
                    self.clock.close()


@dataclass(frozen=True)
class FlightLimits:
    """What preflight read of each vehicle, in SI units, or the defaults where it read nothing
    (a neighbour flown by its own companion is not read)."""
    roll_tau_s: np.ndarray        # how fast its turn follows a bank command (RLL2SRV_TCONST, FW_R_TC)
    roll_limit_rad: np.ndarray    # the smaller of its own limit and the mission's
    pitch_min_rad: np.ndarray
    pitch_max_rad: np.ndarray
    trim_throttle: np.ndarray     # 0..1

    @classmethod
    def read(cls, mission: Mission, limits: dict[int, dict[str, float]]) -> "FlightLimits":
        rows = [limits.get(v.id, {}) for v in mission.vehicles]
        return cls(np.array([d.get("roll_time_constant_s", DEFAULT_ROLL_TCONST_S) for d in rows]),
                   np.radians([min(d.get("roll_limit_deg", v.roll_limit_deg), v.roll_limit_deg)
                               for d, v in zip(rows, mission.vehicles)]),
                   np.radians([d.get("pitch_min_deg", DEFAULT_PITCH_MIN_DEG) for d in rows]),
                   np.radians([d.get("pitch_max_deg", DEFAULT_PITCH_MAX_DEG) for d in rows]),
                   np.array([d.get("trim_throttle", DEFAULT_TRIM_THROTTLE) for d in rows]))


class Flight:
    """One flight's state between ticks: who is commanded, the loops' memory, what is due when."""

    def __init__(self, mission: Mission, vehicles: list[Vehicle], own: set[int],
                 limits: dict[int, dict[str, float]], t0: float, timesync_ids: list[int] | None = None):
        n = len(vehicles)
        self.vs, self.t0 = vehicles, t0
        self.limits = FlightLimits.read(mission, limits)
        self.estimators = [target_estimator(t.model, t.accel_noise_mps2, t.measurement.noise_m)
                           for t in mission.all_targets]
        self.life: FormationLife | None = None   # from the first tick's positions
        self.air: AirSense | None = None         # the standoff law's wind and air velocities (runtime/air.py)
        self.own_mask = np.array([v.sysid in own for v in vehicles], dtype=bool)
        self.owned = np.flatnonzero(self.own_mask)   # their indices
        self.heading = np.array([s.profile == "heading" for s in mission.vehicles])
        self.turn_eff = np.array([s.airframe.turn_efficiency for s in mission.vehicles])
        self.airspeed_target = np.array([s.airspeed_mps for s in mission.vehicles])
        self.alt_target = np.array([s.altitude_m for s in mission.vehicles])
        self.loops = AttitudeLoops.zeros(n, self.limits.roll_tau_s + mission.step_s)  # plus a tick
        self.heading_loops = AttitudeLoops.zeros(n, self.limits.roll_tau_s + HEADING_PERIOD_S)
        self.setpoint_period = np.array([1.0 / s.telemetry.setpoint_hz for s in mission.vehicles])
        self.next_setpoint_t = np.full(n, -np.inf)
        self.next_heading_t = -np.inf
        self.timesync = Staggered(timesync_ids or [], t0, TIMESYNC_PERIOD_S)  # whose round trip is due when
        self.seen_before = np.full(n, Seen.REPORTED, dtype=int)  # only a vehicle stale at the first tick is said

    def setpoints_due(self, ks: np.ndarray, now: float) -> np.ndarray:
        """Those of vehicles ``ks`` (indices) whose setpoint is due: on each one's rate's own grid;
        a late tick sends at once and restarts it. Over arrays: 250 calls a tick cost 0.2 ms."""
        return take_due(self.next_setpoint_t, self.setpoint_period, ks, now)


@dataclass(frozen=True)
class Sensed:
    """One tick's snapshot: each vehicle as believed now (local frame), and the target estimate."""
    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    fresh: np.ndarray        # usable in its seekers' formation terms (reported, or predicted)
    age: np.ndarray          # of its last position report, s
    alt: np.ndarray
    airspeed: np.ndarray
    yaw_rate: np.ndarray     # NaN where no ATTITUDE has come
    turn: np.ndarray         # the same, 0 where unknown
    ground_speed: np.ndarray
    est: Estimate                 # what the step flies by: the target's, or each vehicle's own
    targets: list[TargetEstimate]  # every target's estimate, in the mission's order


def _position(v: Vehicle) -> Any:
    p = v.position
    assert p is not None  # preflight waited for every vehicle's position; it is never unset
    return p


def _target_links(mission: Mission, given: str | dict[int, str]) -> dict[int, str]:
    """Every target's connection by sysid: one string for the one target, or one each."""
    links = given if isinstance(given, dict) else {mission.target.sysid: given}
    missing = [t.name for t in mission.all_targets if t.sysid not in links]
    if missing:
        raise ValueError(f"no connection for target(s) {', '.join(missing)}")
    return {t.sysid: links[t.sysid] for t in mission.all_targets}


def _not_accepted(result: int | None) -> str:
    """How a command that was not ACCEPTED ended: never answered, or refused with its MAV_RESULT."""
    return "not answered" if result is None else f"refused ({_result_name(result)})"


def _result_name(result: int) -> str:
    entry = mav.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else str(result)


def telemetry_rates(rates: Telemetry) -> dict[int, float]:
    """The messages the controller reads, by MAVLink id, at the rates the mission asks (Hz)."""
    return {mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: rates.position_hz,
            mav.MAVLINK_MSG_ID_ATTITUDE: rates.attitude_hz,
            mav.MAVLINK_MSG_ID_VFR_HUD: rates.airspeed_hz}
