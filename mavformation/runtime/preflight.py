"""Preflight: every system identified on its own link, each commanded vehicle configured
(telemetry rates, limits, airspeed), the streams nobody reads stopped, the round trips
measured; and :class:`FlightLimits`, what the flight takes from what each autopilot said.

Nothing is commanded until every link is known to carry the system it was given for.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..mav import mav
from ..mav.vehicle import send_timesync
from ..mission import Mission, Telemetry
from .drivers import PREFLIGHT_RETRIES, driver_for
from .errors import PreflightError, result_name
from .station import Station, side_by_side

DEFAULT_ROLL_TCONST_S = 0.5  # ArduPlane's default RLL2SRV_TCONST, if a vehicle does not say
DEFAULT_PITCH_MIN_DEG, DEFAULT_PITCH_MAX_DEG = -25.0, 20.0  # ArduPlane's PTCH_LIM_MIN/MAX_DEG defaults
DEFAULT_TRIM_THROTTLE = 0.45  # ArduPlane's TRIM_THROTTLE default (45 %)
STOP_BURSTS, STOP_BURST_GAP_S = 2, 0.2  # streams stopped twice over, 0.2 s of vehicle time apart
QUIET_LISTEN_S = 2.5        # vehicle seconds heard before unread streams are stopped (ArduPlane's slowest: 1 Hz)
# what the controller reads or an autopilot sends only when asked or when something happens
NEVER_STOPPED = frozenset({"HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "COMMAND_ACK",
                           "PARAM_VALUE", "STATUSTEXT", "MESSAGE_INTERVAL", "AUTOPILOT_VERSION",
                           "TIMESYNC", "HOME_POSITION", "COMMAND_LONG", "COMMAND_INT"})


class Preflight:
    """Identify, configure and quiet the vehicles; what it read is kept for the flight
    (:attr:`limits`) and for the hand-back (:meth:`restore_streams`)."""

    def __init__(self, station: Station):
        self.st = station
        self.limits: dict[int, dict[str, float]] = {}  # read at preflight, by meaning (autopilots.LIMITS)
        self.stopped: dict[int, list[int]] = {}  # vehicle -> streams stopped at preflight
        self.asked: dict[int, list[int]] = {}    # vehicle -> streams asked after that (the wind's)

    def run(self) -> None:
        """Every link carries the system it was given for; then (and only then) each vehicle
        this process commands is asked for its telemetry and limits. Vehicles far enough apart."""
        st = self.st
        deadline = time.monotonic() + st.opt.preflight_timeout_s
        self._identify(deadline)
        self._check_separation()  # where they are when first heard: before any time passes (lock-step)
        self._configure_all()
        self._quiet_links()
        if st.m.tracking.law == "standoff":
            self._ask_wind()
        targets = "the target" if len(st.targets) == 1 else f"{len(st.targets)} targets"
        st.log(f"preflight: {len(st.vehicles)} vehicles and {targets} heard on their own links; "
               "airspeeds within limits")

    def _identify(self, deadline: float) -> None:
        """Wait for every vehicle's heartbeat and position, and a target report, each on its own link."""
        st = self.st
        for vid, v in st.vehicles.items():
            if not v.wait(lambda s: s.autopilot is not None and s.position is not None,
                          max(0.1, deadline - time.monotonic())):
                raise PreflightError(self._unheard(vid, "no heartbeat and position"))
            if st.opt.require_signing and st.links[st.assign[vid]].counts.unsigned_by_sysid[st.wire[vid]]:
                raise PreflightError(f"vehicle {vid}: sends unsigned frames; --require-signing refuses it")
        for feed in st.targets:
            while feed.reports == 0:
                if time.monotonic() > deadline:
                    raise PreflightError(self._unheard(feed.sysid, "no GLOBAL_POSITION_INT", "target sysid"))
                time.sleep(0.05)

    def _unheard(self, sysid: int, what: str, noun: str = "vehicle") -> str:
        """Why a system was not heard: silence, another system on its link, or unsigned frames."""
        st = self.st
        spec, wire = st.assign[sysid], st.wire[sysid]   # heard and counted by its id on the link
        heard = sorted(s for s in st.router.heard_on[spec] if s != wire)
        link = st.links[spec]
        named = f"{noun} {sysid}" + (f" (system id {wire})" if wire != sysid else "")
        why = f"{named}: {what} within {st.opt.preflight_timeout_s:g} s on {spec}"
        if link.counts.unsigned_by_sysid[wire]:
            return why + f" (its frames arrive unsigned: refused, the link has a key)"
        if st.router.counts.misrouted[wire]:
            return why + f" (it is heard on {', '.join(s for s, c in st.router.heard_on.items() if c[wire])})"
        if heard:
            return why + f" (that link carries system(s) {', '.join(map(str, heard))} instead)"
        return why

    def _check_separation(self) -> None:
        """Refuse to engage vehicles closer than the mission's safe distance, in 3D."""
        st = self.st
        ids = sorted(st.vehicles)
        pos = {}
        for vid in ids:
            p = st.vehicles[vid].position
            assert p is not None  # _identify waited for every vehicle's position
            pos[vid] = (*st.frame.to_local(p.lat_deg, p.lon_deg), p.rel_alt_m)
        close = [(a, b, math.dist(pos[a], pos[b])) for i, a in enumerate(ids) for b in ids[i + 1:]
                 if math.dist(pos[a], pos[b]) < st.m.engage_min_separation_m]
        if close:
            pairs = ", ".join(f"{a} and {b} {d:.1f} m" for a, b, d in close)
            raise PreflightError(f"vehicles too close to engage safely (3D, formation.engage_min_separation_m "
                                 f"{st.m.engage_min_separation_m:g} m): {pairs}; separate them first "
                                 "(altitude or position) and start again")

    def _configure_all(self) -> None:
        """Commanded vehicles configured side by side, not one after another: on a lossy radio every
        unanswered request waits out its timeout, and three vehicles in a row waited three
        times as long. At most ``CONFIGURE_AT_ONCE`` at a time: 250 threads waiting on their
        answers at once starved the I/O thread of the GIL, and with the other core busy some
        parameter reads timed out (docs/speed.md). The first failure in vehicle order is the
        one reported."""
        for failure in side_by_side(self._configured, sorted(self.st.own)):
            if failure is not None:
                raise failure

    def _configured(self, vid: int) -> PreflightError | None:
        try:
            self._configure(vid)
        except PreflightError as exc:
            return exc
        return None

    def _configure(self, vid: int) -> None:
        """Driver, profile, telemetry rates, limits and airspeed of one commanded vehicle."""
        v, spec = self.st.vehicles[vid], self.st.specs[vid]
        driver = driver_for(v)
        if driver is None:
            raise PreflightError(f"vehicle {vid}: autopilot type {v.autopilot} in its heartbeat is "
                                 "neither ArduPilot nor PX4")
        if spec.profile not in driver.profiles:
            raise PreflightError(f"vehicle {vid}: profile {spec.profile} needs ArduPlane's GUIDED; "
                                 f"fly {driver.name} with profile attitude")
        self._set_rates(vid)
        limits, missing = v.read_limits(retries=PREFLIGHT_RETRIES)
        if missing:
            raise PreflightError(f"vehicle {vid}: no answer for parameter(s) {', '.join(missing)}")
        if "roll_time_constant_s" not in limits:  # tuning only: a default will do
            self.st.log(f"vehicle {vid}: {driver.param_name('roll_time_constant_s')} not readable; "
                        f"taking {DEFAULT_ROLL_TCONST_S:g} s")
        self._check_trim_airspeed(vid, limits)
        self.limits[vid] = limits
        self._check_airspeeds(vid, limits)

    def _check_trim_airspeed(self, vid: int, limits: dict[str, float]) -> None:
        """The thrust's feed-forward scales from the trim airspeed: one outside the vehicle's own
        airspeed limits (or unreadable) is dropped, and the mission's airspeed taken instead."""
        trim = limits.get("trim_airspeed_mps")
        name = self.st.driver(vid).param_name("trim_airspeed_mps")
        if trim is None:
            self.st.log(f"vehicle {vid}: {name} not readable; the thrust scales from the mission's airspeed")
        elif not (math.isfinite(trim) and limits["airspeed_min_mps"] <= trim <= limits["airspeed_max_mps"]):
            del limits["trim_airspeed_mps"]
            self.st.warn(f"vehicle {vid}: {name} {trim:g} is outside its airspeed limits; "
                         f"the thrust scales from the mission's airspeed")

    def _set_rates(self, vid: int) -> None:
        """The messages the controller reads, at the mission's rates, each accepted."""
        v, spec = self.st.vehicles[vid], self.st.specs[vid]
        for msg_id, hz in telemetry_rates(spec.telemetry).items():
            result = v.set_message_rate(msg_id, hz, retries=PREFLIGHT_RETRIES)
            name = mav.mavlink_map[msg_id].msgname
            if result is None:
                raise PreflightError(f"vehicle {vid}: no answer to SET_MESSAGE_INTERVAL ({name} at {hz:g} Hz) "
                                     f"after {PREFLIGHT_RETRIES + 1} tries")
            if result != mav.MAV_RESULT_ACCEPTED:
                raise PreflightError(f"vehicle {vid}: refused {name} at {hz:g} Hz ({result_name(result)})")

    def _check_airspeeds(self, vid: int, limits: dict[str, float]) -> None:
        """The mission's airspeed (and the standoff law's band, true) inside the autopilot's own limits."""
        spec, driver = self.st.specs[vid], self.st.driver(vid)  # _configure checked there is one
        lo, hi = limits["airspeed_min_mps"], limits["airspeed_max_mps"]
        names = "..".join(driver.param_name(k) for k in ("airspeed_min_mps", "airspeed_max_mps"))
        band = spec.airspeed_band_mps
        if band is not None and self.st.m.tracking.law == "standoff" and not lo <= band[0] / spec.airframe.eas2tas <= band[1] / spec.airframe.eas2tas <= hi:
            raise PreflightError(f"vehicle {vid}: mission airspeed band {band[0]:g}..{band[1]:g} m/s (true) is outside "
                                 f"its {names} {lo:g}..{hi:g}")
        if not lo <= spec.airspeed_mps <= hi:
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
        st = self.st
        if st.clock.lockstep:  # a frozen world greets with one of everything it streams: no time passes
            st.router.sync()
        else:
            first = min(st.vehicles[vid].first_heard_s or st.now_s() for vid in st.own)
            for k in range(3):  # meanwhile the first round trips, for the link delay
                self.timesync()
                st.pass_until(first + QUIET_LISTEN_S * (k + 1) / 3)
        for vid in sorted(st.own):
            ids = self._unread(vid)
            if ids:
                self.stopped[vid] = ids
        # in bursts, not one ACK at a time: thirty commands waiting out a lossy radio's timeouts
        # one by one took minutes; what still streams afterwards shows in link_bytes_per_s
        for _ in range(STOP_BURSTS):
            for vid, ids in sorted(self.stopped.items()):
                st.vehicles[vid].send_intervals({i: -1 for i in ids})
            if st.clock.lockstep:
                st.router.sync()   # frozen: the shim answers without time passing
            else:
                st.pass_until(st.now_s() + STOP_BURST_GAP_S)
        if self.stopped:
            st.log("telemetry: stopped what the controller does not read: " + "; ".join(
                f"vehicle {vid} {', '.join(mav.mavlink_map[i].msgname for i in ids)}"
                for vid, ids in sorted(self.stopped.items())))

    def _unread(self, vid: int) -> list[int]:
        """The ids of what ``vid`` was heard sending that the controller does not read, not yet stopped."""
        v = self.st.vehicles[vid]
        names = sorted(set(v.kinds_heard) - NEVER_STOPPED)
        ids = [i for i in (getattr(mav, f"MAVLINK_MSG_ID_{n}", None) for n in names) if i is not None]
        if v.asks_timesync:  # its own round trips, unread: answers to ours still come
            ids.append(mav.MAVLINK_MSG_ID_TIMESYNC)
        done = (*self.stopped.get(vid, ()), *self.asked.get(vid, ()))  # asked: the wind estimate
        return [i for i in ids if i not in done]

    def quiet_late(self, sysids: list[int]) -> None:
        """Streams a vehicle began after preflight listened, stopped once each when first seen (PX4
        SIH began BATTERY_STATUS and VIBRATION a second after its link was up: 42 B/s through a whole
        flight). Called as each vehicle's round trip comes due, every few seconds."""
        for vid in sysids:
            ids = self._unread(vid) if vid in self.st.own else []
            if ids:
                self.stopped.setdefault(vid, []).extend(ids)
                self.st.vehicles[vid].send_intervals({i: -1 for i in ids})
                self.st.log(f"telemetry: vehicle {vid} began sending "
                            f"{', '.join(mav.mavlink_map[i].msgname for i in ids)}; stopped")

    def _ask_wind(self) -> None:
        """The autopilot's own wind estimate, for the standoff law (its driver's ``wind_message``), at
        ``telemetry.wind_hz``. A refusal is no failure: the controller then estimates the wind itself
        (runtime/air.py)."""
        st = self.st
        for vid in sorted(st.own):
            v, spec = st.vehicles[vid], st.specs[vid]
            msg_id = st.driver(vid).wind_message
            if msg_id is None:
                continue
            result = v.set_message_rate(msg_id, spec.telemetry.wind_hz, retries=PREFLIGHT_RETRIES)
            if result != mav.MAV_RESULT_ACCEPTED:
                st.log(f"vehicle {vid}: {mav.mavlink_map[msg_id].msgname} not streamed "
                       f"({'no answer' if result is None else result_name(result)}); the controller estimates the wind")
            self.asked[vid] = [msg_id]

    def timesync_ids(self) -> list[int]:
        """Whose round trips are measured: each commanded vehicle and each target."""
        return [*sorted(self.st.own), *(feed.sysid for feed in self.st.targets)]

    def timesync(self, sysids: list[int] | None = None) -> None:
        """A TIMESYNC request to each of ``sysids``, by default every commanded vehicle and
        target (see LinkDelay). Not in lock-step: nothing passes in flight there, and an answer
        read a step late would look slow."""
        st = self.st
        if st.clock.lockstep:
            return
        now = st.now_s()
        # in a tick, held with the tick's sends (fly); in preflight, each sent as it is made
        for sysid in self.timesync_ids() if sysids is None else sysids:
            send_timesync(st.router, sysid, now)

    def restore_streams(self, vid: int) -> None:
        """The streams stopped at preflight, and the ones asked, back to the autopilot's defaults
        (interval 0), in bursts as they were stopped."""
        ids = self.stopped.get(vid, []) + list(telemetry_rates(self.st.specs[vid].telemetry)) + self.asked.get(vid, [])
        for _ in range(STOP_BURSTS):
            self.st.vehicles[vid].send_intervals(dict.fromkeys(ids, 0))


@dataclass(frozen=True)
class FlightLimits:
    """What preflight read of each vehicle, in SI units, or the defaults where it read nothing
    (a neighbour flown by its own companion is not read)."""
    roll_tau_s: np.ndarray        # how fast its turn follows a bank command (RLL2SRV_TCONST, FW_R_TC)
    roll_limit_rad: np.ndarray    # the smaller of its own limit and the mission's
    pitch_min_rad: np.ndarray
    pitch_max_rad: np.ndarray
    trim_throttle: np.ndarray     # 0..1
    trim_airspeed_mps: np.ndarray  # what the trim throttle holds level (AIRSPEED_CRUISE, FW_AIRSPD_TRIM)

    @classmethod
    def read(cls, mission: Mission, limits: dict[int, dict[str, float]]) -> "FlightLimits":
        rows = [limits.get(v.id, {}) for v in mission.vehicles]
        return cls(np.array([d.get("roll_time_constant_s", DEFAULT_ROLL_TCONST_S) for d in rows]),
                   np.radians([min(d.get("roll_limit_deg", v.roll_limit_deg), v.roll_limit_deg)
                               for d, v in zip(rows, mission.vehicles)]),
                   np.radians([d.get("pitch_min_deg", DEFAULT_PITCH_MIN_DEG) for d in rows]),
                   np.radians([d.get("pitch_max_deg", DEFAULT_PITCH_MAX_DEG) for d in rows]),
                   np.array([d.get("trim_throttle", DEFAULT_TRIM_THROTTLE) for d in rows]),
                   # not read (an older ArduPlane, a neighbour): the mission's airspeed, as before
                   np.array([d.get("trim_airspeed_mps", v.airspeed_mps) for d, v in zip(rows, mission.vehicles)]))


def telemetry_rates(rates: Telemetry) -> dict[int, float]:
    """The messages the controller reads, by MAVLink id, at the rates the mission asks (Hz)."""
    return {mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: rates.position_hz,
            mav.MAVLINK_MSG_ID_ATTITUDE: rates.attitude_hz,
            mav.MAVLINK_MSG_ID_VFR_HUD: rates.airspeed_hz}
