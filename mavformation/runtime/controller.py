"""The ground-station controller: preflight, engage, the tick loop, disengage.

Every tick takes a snapshot of what MAVLink last said (positions converted to the
mission's local frame once, here, with their ages), runs the same ``step`` as the
offline simulator, turns each vehicle's summed yaw rate into an attitude setpoint
and sends it. Time is the vehicles' own (``time_boot_ms``), so the loop keeps in
step with a shim running faster than the wall clock. Whatever ends the run
(mission over, Ctrl+C, SIGTERM, an error), every vehicle is commanded to the
exit mode and each command's ACK is checked.
"""
from __future__ import annotations

import math
import signal
import threading
import time
from dataclasses import dataclass

import numpy as np

from ..estimation import TargetEstimator
from ..geo import LocalFrame
from ..mav import mav
from ..mav.links import Router, open_link
from ..mav.tlog import TLog
from ..mav.vehicle import TargetFeed, Vehicle
from ..mission import Mission
from ..model import advance
from ..plan import Engagement, make_plan
from ..report import Recorder
from ..step import Snapshot, step
from .setpoints import AttitudeLoops, attitude_setpoints, heading_setpoints
from .view import LiveView

HEADING_PERIOD_S = 0.25     # the heading profile re-sends its command at 4 Hz of vehicle time
DEFAULT_ROLL_TCONST_S = 0.5  # ArduPlane's default RLL2SRV_TCONST, if a vehicle does not say
OFFBOARD_LEAD_S = 1.2       # PX4 enters OFFBOARD only after setpoints have flowed for a second
HOLD_PERIOD_S = 0.05        # the hold stream's period (vehicle time): well above PX4's 2 Hz floor

NEIGHBOUR_TIMEOUT_S = 1.5   # a neighbour older than this drops out of formation terms
HEARTBEAT_TIMEOUT_S = 3.0   # vehicle seconds without a heartbeat: the vehicle is lost
HEARTBEAT_TIMEOUT_MIN_WALL_S = 1.0  # a faster shim clock never makes it shorter than this


class PreflightError(RuntimeError):
    """The vehicles or the target are not ready; nothing was commanded."""


class HoldStream:
    """Wings-level setpoints at trim thrust, sent from a thread while the vehicles are engaged.

    PX4 enters OFFBOARD only once setpoints have been flowing, and leaves it when they
    stop, so they must flow before the mode change and until the control loop's own
    take over; sent every ``HOLD_PERIOD_S`` of vehicle time.
    """

    def __init__(self, vehicles: list[Vehicle], trim_throttle: list[float], speedup: float, clock):
        self.vehicles, self.trim, self.speedup, self.clock = vehicles, trim_throttle, speedup, clock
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
            now = self.clock()
            boot_ms = int((now or 0.0) * 1000)
            for v, trim in zip(self.vehicles, self.trim):
                v.send_attitude(0.0, 0.0, trim, boot_ms)
            self._stop.wait(HOLD_PERIOD_S / self.speedup)


@dataclass
class RunOptions:
    speedup: float = 1.0          # how fast the vehicles' clock runs (the shim's --speedup)
    exit_mode: str = "LOITER"
    preflight_timeout_s: float = 20.0
    quiet: bool = False
    key: bytes | None = None
    tlog_path: str | None = None   # a .tlog of everything sent and received
    companion: int | None = None   # fly this vehicle only; the others are neighbours, heard not commanded
    view: str = "table"            # the live view: table, json (lines on stdout) or quiet


class Controller:
    def __init__(self, mission: Mission, vehicle_links: dict[int, str], target_link: str,
                 options: RunOptions | None = None, log=print):
        self.m, self.opt, self.log = mission, options or RunOptions(), log
        self.frame = LocalFrame(mission.home.lat_deg, mission.home.lon_deg, mission.home.alt_m)
        specs = sorted(set(vehicle_links.values()) | {target_link})
        self.links = {spec: open_link(spec, self.opt.key) for spec in specs}
        tlog = TLog(self.opt.tlog_path) if self.opt.tlog_path else None
        self.router = Router(list(self.links.values()), self._dispatch, tlog)
        self.vehicles = {vid: Vehicle(vid, self.router) for vid in mission.vehicle_ids}
        self.specs = {spec.id: spec for spec in mission.vehicles}
        if self.opt.companion is not None and self.opt.companion not in self.vehicles:
            raise ValueError(f"--companion {self.opt.companion} is not a vehicle of {mission.source}")
        # the vehicles this process commands: all of them from a ground station, one on a companion
        self.own = set(self.vehicles) if self.opt.companion is None else {self.opt.companion}
        self.target = TargetFeed(mission.target.sysid)
        self.stop_requested = threading.Event()
        self.view = LiveView(self.opt.view)
        self.recorder: Recorder | None = None  # created at the first tick, kept for plots
        self.partial_report: dict | None = None  # the report up to an error that ended the run
        self.missed_ticks = 0
        self.tick_wall_s: list[float] = []
        self.limits: dict[int, dict[str, float]] = {}  # read at preflight, by meaning (autopilots.LIMITS)
        self.keepalive: HoldStream | None = None
        self.lost_at_s: dict[int, float] = {}  # vehicle -> mission time its heartbeat was lost
        self._heard_again: set[int] = set()
        self.heartbeat_timeout_wall_s = max(HEARTBEAT_TIMEOUT_S / self.opt.speedup, HEARTBEAT_TIMEOUT_MIN_WALL_S)

    def _dispatch(self, link, msg) -> None:
        sysid = msg.get_srcSystem()
        if sysid == self.target.sysid:
            self.target.on_message(msg)
        elif sysid in self.vehicles:
            self.vehicles[sysid].on_message(msg)

    # ----- time ---------------------------------------------------------------
    def now_s(self) -> float | None:
        """The vehicles' clock: the newest position's boot time, run forward at ``speedup``."""
        latest = [v.position for v in self.vehicles.values() if v.position is not None]
        if not latest:
            return None
        p = max(latest, key=lambda q: q.boot_s)
        return p.boot_s + (time.monotonic() - p.wall_s) * self.opt.speedup

    # ----- phases -------------------------------------------------------------
    def preflight(self) -> None:
        """Every vehicle and the target heard, positions valid, airspeeds within limits."""
        deadline = time.monotonic() + self.opt.preflight_timeout_s
        rate_hz = min(1.0 / self.m.step_s, 100.0)
        for vid, v in self.vehicles.items():
            if not v.wait(lambda s: s.heartbeat_wall_s is not None and s.position is not None,
                          max(0.1, deadline - time.monotonic())):
                raise PreflightError(f"vehicle {vid}: no heartbeat and position within "
                                     f"{self.opt.preflight_timeout_s:g} s")
            if vid not in self.own:
                continue  # a neighbour: heard is enough; its own controller sets it up
            for msg_id in (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_ATTITUDE,
                           mav.MAVLINK_MSG_ID_VFR_HUD):
                if v.set_message_rate(msg_id, rate_hz) != mav.MAV_RESULT_ACCEPTED:
                    raise PreflightError(f"vehicle {vid}: refused a telemetry rate of {rate_hz:g} Hz")
            flavour = v.flavour
            spec = self.specs[vid]
            if flavour is None:
                raise PreflightError(f"vehicle {vid}: autopilot type {v.autopilot} in its heartbeat is "
                                     "neither ArduPilot nor PX4")
            if spec.profile == "heading" and flavour.name != "ardupilot":
                raise PreflightError(f"vehicle {vid}: profile heading needs ArduPlane's GUIDED; "
                                     f"fly {flavour.name} with profile attitude")
            limits, missing = v.read_limits()
            if missing:
                raise PreflightError(f"vehicle {vid}: parameter(s) {', '.join(missing)} not readable")
            if "roll_time_constant_s" not in limits:  # tuning only: a default will do
                self.log(f"vehicle {vid}: {flavour.params['roll_time_constant_s'][0]} not readable; "
                         f"taking {DEFAULT_ROLL_TCONST_S:g} s")
            self.limits[vid] = limits
            lo, hi = limits["airspeed_min_mps"], limits["airspeed_max_mps"]
            if not lo <= spec.airspeed_mps <= hi:
                names = "..".join(flavour.params[k][0] for k in ("airspeed_min_mps", "airspeed_max_mps"))
                raise PreflightError(f"vehicle {vid}: mission airspeed {spec.airspeed_mps:g} m/s is outside "
                                     f"its {names} {lo:g}..{hi:g}")
        while self.target.reports == 0:
            if time.monotonic() > deadline:
                raise PreflightError(f"target sysid {self.target.sysid}: no GLOBAL_POSITION_INT within "
                                     f"{self.opt.preflight_timeout_s:g} s")
            time.sleep(0.05)
        self.log(f"preflight: {len(self.vehicles)} vehicles and the target heard; airspeeds within limits")

    def engage(self) -> None:
        """Airspeed, then the control mode: GUIDED on ArduPlane; on PX4 OFFBOARD, entered only
        after a second of setpoints (PX4 refuses it otherwise) that keep flowing until ``fly``."""
        streamed = [vid for vid in sorted(self.own) if self.vehicles[vid].flavour.streams_before_control]
        if streamed:
            self.keepalive = HoldStream([self.vehicles[vid] for vid in streamed],
                                        [self.limits[vid]["trim_throttle"] for vid in streamed],
                                        self.opt.speedup, self.now_s)
            self.keepalive.start()
            time.sleep(OFFBOARD_LEAD_S / self.opt.speedup)
        for vid, v in self.vehicles.items():
            if vid not in self.own:
                continue
            spec = self.specs[vid]
            if v.command(mav.MAV_CMD_DO_CHANGE_SPEED, 0, spec.airspeed_mps, -1) != mav.MAV_RESULT_ACCEPTED:
                raise RuntimeError(f"vehicle {vid}: airspeed {spec.airspeed_mps:g} m/s refused")
            if v.set_mode("CONTROL") != mav.MAV_RESULT_ACCEPTED:
                raise RuntimeError(f"vehicle {vid}: {v.flavour.control_mode} refused")
            if spec.profile == "heading":  # the autopilot holds the altitude on this path
                v.router.send(vid, lambda enc, vid=vid, alt=spec.altitude_m: enc.command_int_encode(
                    vid, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE,
                    0, 0, 0, 0, 0, 0, 0, 0, alt))
        modes = sorted({self.vehicles[vid].flavour.control_mode for vid in self.own})
        self.log(f"engaged: vehicle(s) {sorted(self.own)} in {'/'.join(modes)} at the mission airspeed")

    def disengage(self) -> dict[int, str]:
        """Every vehicle to the exit mode; returns each one's outcome (retried, ACK checked)."""
        outcome = {}
        for vid, v in self.vehicles.items():
            if vid not in self.own:
                continue
            if vid in self.lost_at_s:
                # a lost vehicle is left to its own failsafe unless it is back and still waits in GUIDED
                if not v.heard_within(self.heartbeat_timeout_wall_s):
                    outcome[vid] = "lost, not heard"
                    continue
                if not v.in_control_mode():
                    outcome[vid] = f"lost, left in {v.mode_name}"
                    continue
            result = v.set_mode(self.opt.exit_mode, retries=5)
            outcome[vid] = "ok" if result == mav.MAV_RESULT_ACCEPTED else (
                "no answer" if result is None else f"refused ({result})")
        self.log("disengaged to " + self.opt.exit_mode + ": " +
                 ", ".join(f"vehicle {vid} {o}" for vid, o in outcome.items()))
        return outcome

    # ----- the loop -------------------------------------------------------------
    def fly(self) -> dict:
        m, ids = self.m, self.m.vehicle_ids
        n = len(ids)
        estimator = TargetEstimator(m.target.accel_noise_mps2, m.target.measurement.noise_m)
        vs = [self.vehicles[i] for i in ids]
        # what preflight read of each vehicle; a neighbour's are not read on a companion: defaults
        lim = [self.limits.get(v.sysid, {}) for v in vs]
        # how fast each vehicle's turn follows a bank command: its roll time constant, plus a tick
        roll_tau = np.array([d.get("roll_time_constant_s", DEFAULT_ROLL_TCONST_S) for d in lim])
        loops = AttitudeLoops.zeros(n, roll_tau + m.step_s)
        roll_limit = np.radians([min(d.get("roll_limit_deg", spec.roll_limit_deg), spec.roll_limit_deg)
                                 for d, spec in zip(lim, m.vehicles)])
        pitch_limits = (np.radians([d.get("pitch_min_deg", -25.0) for d in lim]),
                        np.radians([d.get("pitch_max_deg", 20.0) for d in lim]))
        trim = np.array([d.get("trim_throttle", 0.45) for d in lim])
        owned = [k for k, v in enumerate(vs) if v.sysid in self.own]
        own_mask = np.array([v.sysid in self.own for v in vs])
        heading = np.array([s.profile == "heading" for s in m.vehicles])
        heading_loops = AttitudeLoops.zeros(n, roll_tau + HEADING_PERIOD_S)
        next_heading_t = -1e9
        airspeed_target = np.array([s.airspeed_mps for s in m.vehicles])
        alt_target = np.array([s.altitude_m for s in m.vehicles])
        plan = recorder = active = None
        engagement = Engagement(m)
        stale_before = None
        t0 = self.now_s()
        next_t = t0
        end_t = t0 + m.duration_s
        while not self.stop_requested.is_set():
            now = self.now_s()
            if now < next_t:
                time.sleep(min((next_t - now) / self.opt.speedup, 0.05))
                continue
            if now >= end_t:
                break
            wall0 = time.perf_counter()
            if now - next_t > m.step_s:  # fell behind: count the ticks skipped
                self.missed_ticks += int((now - next_t) / m.step_s)
                next_t = now
            next_t += m.step_s
            for p in self.target.drain():
                x, y = self.frame.to_local(p.lat_deg, p.lon_deg)
                estimator.report(p.boot_s, x, y)
            x, y, psi, age, alt, airspeed, yaw_rate = self._snapshot(vs, now)
            est = estimator.estimate(now)
            if plan is None:
                plan = make_plan(m, x, y, est.x_m, est.y_m)
                recorder = self.recorder = Recorder(m, plan, record_every=max(1, int(round(0.05 / m.step_s))))
                active = engagement.before(plan)
                if engagement.engaged:
                    recorder.set_plan(plan, 0.0)
            if self._check_links(vs, now - t0):  # a vehicle was lost: the others re-form without it
                plan = make_plan(m, x, y, est.x_m, est.y_m, without=frozenset(self.lost_at_s))
                active = plan if engagement.engaged else engagement.before(plan)
                recorder.set_plan(plan, engagement.engaged_at_s)
            engaged = engagement.try_engage(m, x, y, est, plan, now - t0)
            if engaged is not None:
                active = plan = engaged
                recorder.set_plan(plan, now - t0)
                self.log(f"formation engaged at {now - t0:.1f} s")
            fresh = age <= NEIGHBOUR_TIMEOUT_S
            if stale_before is not None and (fresh != stale_before).any():
                for k in np.nonzero(fresh != stale_before)[0]:
                    if ids[k] in self.lost_at_s:
                        continue  # lost: out of the plan; _check_links says when it is heard again
                    self.log(f"vehicle {ids[k]}: position {'fresh again: rejoins' if fresh[k] else f'{age[k]:.1f} s old: drops out of'} "
                             "its neighbours' formation terms")
            stale_before = fresh
            rates = step(active, Snapshot(x, y, psi, est, fresh))
            bank, pitch, thrust, saturated = attitude_setpoints(
                rates.total_rps, yaw_rate, airspeed, airspeed_target, alt, alt_target, roll_limit,
                pitch_limits, trim, loops, m.step_s)
            boot_ms = int(now * 1000)
            send_heading = heading.any() and now >= next_heading_t
            if send_heading:
                next_heading_t = now + HEADING_PERIOD_S
                hdg, accel = heading_setpoints(rates.total_rps, yaw_rate, airspeed, psi, heading_loops,
                                               HEADING_PERIOD_S)
                saturated = np.where(heading, False, saturated)
            if self.keepalive is not None:  # the hold stream hands over to the real setpoints
                self.keepalive.stop()
                self.keepalive = None
            for k in owned:
                if not plan.active[k]:
                    continue  # lost: its own failsafe has it; a returning one is not taken back
                if not heading[k]:
                    vs[k].send_attitude(float(bank[k]), float(pitch[k]), float(thrust[k]), boot_ms)
                elif send_heading:
                    vs[k].send_heading(float(hdg[k]), float(accel[k]))
            recorder.observe(now - t0, x, y, psi, est.x_m, est.y_m, rates, saturated & own_mask & plan.active)
            if self.view.due():
                self._show(now - t0, vs, plan, rates, est, np.degrees(bank), age, engagement)
            self.tick_wall_s.append(time.perf_counter() - wall0)
        if recorder is None:
            raise RuntimeError("the run ended before its first tick")
        return self._report()

    def _report(self) -> dict:
        ticks = np.array(self.tick_wall_s) if self.tick_wall_s else np.zeros(1)
        return self.recorder.report("sitl" if self.opt.companion is None else "companion", {
            "controls": sorted(self.own),
            "missed_ticks": self.missed_ticks,
            "tick_latency_ms": {"p50": round(float(np.percentile(ticks, 50)) * 1e3, 3),
                                "p99": round(float(np.percentile(ticks, 99)) * 1e3, 3)},
            "target_reports": self.target.reports,
            "lost": {str(vid): round(t, 2) for vid, t in self.lost_at_s.items()},
        })

    def _check_links(self, vs: list[Vehicle], t_s: float) -> bool:
        """Count vehicles lost after a heartbeat timeout; True if one was lost just now.

        The mission flies on with the rest. Only when every vehicle this process
        commands is lost does the run end.
        """
        newly = [v.sysid for v in vs if v.sysid not in self.lost_at_s and not v.heard_within(self.heartbeat_timeout_wall_s)]
        for vid in newly:
            self.lost_at_s[vid] = t_s
            self.log(f"WARNING vehicle {vid}: no heartbeat for {self.heartbeat_timeout_wall_s:g} s: lost at {t_s:.1f} s; "
                     "the formation re-forms without it, its own failsafe has it")
        for vid in list(self.lost_at_s):
            v = self.vehicles[vid]
            if v.heard_within(self.heartbeat_timeout_wall_s) and vid not in self._heard_again:
                self._heard_again.add(vid)
                then = (f" (it is handed back to {self.opt.exit_mode} at the end if still in {v.mode_name})"
                        if v.in_control_mode() else "")
                self.log(f"vehicle {vid}: heard again in {v.mode_name}; not taken back into the formation{then}")
        if self.own <= set(self.lost_at_s):
            raise RuntimeError(f"vehicle(s) {sorted(self.own)}: all lost "
                               f"(no heartbeat for {self.heartbeat_timeout_wall_s:g} s)")
        return bool(newly)

    def _show(self, t_s, vs, plan, rates, est, bank_deg, age, engagement) -> None:
        """One refresh of the live view: what each vehicle is doing and how far off it is."""
        err = {}
        for link in plan.links:
            if link.check == "none":
                continue
            i, j = plan.ids.index(link.seeker_id), plan.ids.index(link.sought_id)
            if link.check == "angle":
                a = np.degrees(rates.bearing_rad[j] - rates.bearing_rad[i]) % 360.0
                err[link.seeker_id] = ((a - link.intended_angle_deg + 180) % 360 - 180, "deg")
        rows = []
        for k, v in enumerate(vs):
            e, unit = err.get(v.sysid, (None, ""))
            mode = v.mode_name
            rows.append({"id": v.sysid, "mode": f"LOST ({mode})" if v.sysid in self.lost_at_s else mode,
                         "range_error_m": round(float(rates.range_m[k] - plan.orbit_m[k]), 2),
                         "setpoint_error": None if e is None else round(float(e), 1), "setpoint_unit": unit,
                         "bank_cmd_deg": round(float(bank_deg[k]), 1) if plan.active[k] else None,
                         "age_s": round(float(age[k]), 2)})
        state = "engaged" if engagement.engaged else "tracking (formation not engaged yet)"
        settle = self.recorder.settle_time_s()
        if settle is not None:
            state += f", settled since {settle:.1f} s"
        self.view.show(t_s, rows, state)

    def _snapshot(self, vs: list[Vehicle], now: float):
        """Positions in the local frame and courses, carried along their arcs over their age."""
        n = len(vs)
        x, y, psi, age = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
        alt, airspeed, yaw_rate, speed = np.zeros(n), np.zeros(n), np.full(n, np.nan), np.zeros(n)
        for k, v in enumerate(vs):
            p, a = v.position, v.attitude
            age[k] = max(0.0, now - p.boot_s)
            x[k], y[k] = self.frame.to_local(p.lat_deg, p.lon_deg)
            speed[k] = math.hypot(p.ve_mps, p.vn_mps)
            psi[k] = math.atan2(p.ve_mps, p.vn_mps) if speed[k] > 1.0 else math.radians(p.heading_deg or 0.0)
            alt[k] = p.rel_alt_m
            airspeed[k] = v.airspeed_mps if v.airspeed_mps is not None else speed[k]
            if a is not None:
                yaw_rate[k] = a.yawspeed_rps
        # a report 20 ms old on a 2 rad/s orbit is 2.3 deg of heading behind: move it on
        # along the arc the vehicle is flying (the model's exact step), not a straight line
        turn = np.where(np.isfinite(yaw_rate), yaw_rate, 0.0)
        x, y, psi = advance(x, y, psi, speed, turn, age)
        return x, y, psi, age, alt, airspeed, yaw_rate

    def run(self) -> dict:
        """The whole mission; vehicles are handed back in the exit mode whatever happens."""
        old = {}

        def request_stop(*_):
            self.stop_requested.set()
        if threading.current_thread() is threading.main_thread():
            old = {s: signal.signal(s, request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
        self.router.start()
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
                for s, h in old.items():
                    signal.signal(s, h)
                self.router.close()


