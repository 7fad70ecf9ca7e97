"""The shim's world: every plane and the target, their telemetry, the run loop."""
from __future__ import annotations

import contextlib
import math
import selectors
import signal
import socket
import struct
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any, NamedTuple

import numpy as np

from mavformation.geo import LocalFrame
from mavformation.laws.geometry import eta_rad, wrap_pi
from mavformation.laws.tracking import tracking_yaw_rate_rps
from mavformation.mission import Airframe, Measurement, Mission, Target, Wind
from mavformation.model import G_MPS2
from mavformation.spawn import initial_poses
from mavformation.target import per_agent, report_every_ticks, report_noise, target_seed, target_truth

from .air import Air, as_wind
from .autopilot import (BACKGROUND, STATS, WIND, WIND_COV, Plane, Steering, as_int, background_message,
                        timesync_tc1_ns)
from .px4 import Px4Plane
from .flight import CLIMB_MAX_MPS, Fleet, body_rates
from .mavlink import mav
from .lockstep import StepBarrier, serve_asks
from .network import Clock, Endpoint, make_selector
from . import telemetry
from .telemetry import FleetState
from .wire import Constant, Packer, payload_of

MOTION_T_NAME = b"MOTION_T"  # NAMED_VALUE_FLOAT: the target's seconds into its motion (shim only)
PHYSICS_DT_S = 0.02   # 50 Hz simulation step: ArduPlane's default main loop (SCHED_LOOP_RATE)
GCS_COMPID = 1        # autopilots are component 1 (MAV_COMP_ID_AUTOPILOT1)
LOITER_K1, LOITER_K2 = 0.5, 2.0  # the orbit guidance: the tracking law on a still point
# Every system has its own boot: time_boot_ms, TIMESYNC and ArduPilot's GPS_RAW_INT.time_usec
# count from it. By default vehicle k (mission order, from 0) booted 30 + 7.3 k s before the
# shim started and the target 5 s before: younger than the aircraft, as in the field.
VEHICLE_BOOT_AGE_S, VEHICLE_BOOT_STEP_S, TARGET_BOOT_AGE_S = 30.0, 7.3, 5.0
MAX_BOOT_AGE_S = 4_000_000.0  # time_boot_ms is a uint32: about 49.7 days


def default_boot_age_s(index: int) -> float:
    """How long before the shim started vehicle ``index`` (mission order, from 0) booted."""
    return VEHICLE_BOOT_AGE_S + VEHICLE_BOOT_STEP_S * index


def loiter_radius_m(airspeed_mps: float, roll_limit_deg: float, orbit_m: float) -> float:
    """A loiter the plane can fly inside its roll limit, at least 60 m (ArduPlane's default)."""
    flyable = 1.3 * airspeed_mps ** 2 / (G_MPS2 * math.tan(math.radians(roll_limit_deg)))
    return round(max(60.0, flyable, orbit_m), 1)


class Rover:
    """The target: a ground rover reporting its position, with noise and dropouts.

    Velocity fields are sent as 0 and the heading as unknown: nothing tells the
    controller the target's true velocity.
    """

    def __init__(self, target: Target, endpoint: Endpoint, seed: int | list[int] = 0, step_s: float | None = None,
                 duration_s: float = 0.0):
        self.target, self.ep = target, endpoint
        self.rng = np.random.default_rng(seed)
        self.period_s = 1.0 / target.measurement.rate_hz
        # within the mission's duration, the noise and dropouts simulate draws for the same seed
        self.step_s = step_s
        self.schedule: tuple[np.ndarray, np.ndarray] | None = None  # simulate's (noise, sent) per tick
        if step_s is not None and duration_s > 0:
            self.period_s = report_every_ticks(target.measurement, step_s) * step_s  # on simulate's ticks
            self.schedule = report_noise(target.measurement, seed, int(round(duration_s / step_s)), step_s)
        self.next_s = 0.0
        self.reports = 0   # reports due
        self.sent = 0      # reports sent (the rest dropped)
        self.last_sent_xy: tuple[float, float] | None = None
        self.last_report = None   # the last GLOBAL_POSITION_INT sent (a frozen lock-step world repeats it)
        self.boot_age_s = TARGET_BOOT_AGE_S
        self.stats_interval_s: float | None = None  # the shim's counters: off until asked for
        self.stats_last_s = -1e9

    def boot_s(self, t_s: float) -> float:
        return t_s + self.boot_age_s

    def position(self, t_s: float) -> tuple[float, float]:
        x, y, _, _ = target_truth(self.target, np.array([t_s]))
        return float(x[0]), float(y[0])


class _Orphaned(Exception):
    """The process that steps this part of a split shim is gone."""


class World:
    def __init__(self, planes: list[Plane], fleet: Fleet, frame: LocalFrame, endpoints: list[Endpoint],
                 rovers: list[Rover], wind: Wind | tuple[float, float] = (0.0, 0.0),
                 utc_start_s: float | None = None):
        self.planes, self.fleet, self.frame = planes, fleet, frame
        self.endpoints, self.rovers = endpoints, rovers  # every target a MAVLink system of its own
        self.t_s = 0.0
        # one simulated UTC for every system (SYSTEM_TIME, PX4's GPS time): the wall clock when the
        # shim started, then simulated time, as ArduPilot's SITL starts its GPS time
        self.utc_start_s = time.time() if utc_start_s is None else utc_start_s
        # one step for the world: the fastest main loop any of its planes declares
        rates = [p.params["SCHED_LOOP_RATE"] for p in planes]
        self.dt_s = 1.0 / max(rates) if rates else PHYSICS_DT_S
        # the wind, sampled on the physics step's grid of simulated time (air.py)
        self.air = Air(as_wind(wind), self.dt_s)
        self.ticks = 0
        self.late_ticks = 0
        self._clock: Clock | None = None   # real time: what "now" is between steps (None: lock-step)
        # when each message last went out: a rate raised by SET_MESSAGE_INTERVAL applies at once,
        # not after the old, longer interval has run out
        self._last_sent = [dict.fromkeys(p.intervals_s, -1e9) for p in planes]
        self._next_due = [-math.inf] * len(planes)   # nothing of plane k's is due before (see _emit_due)
        self._intervals_seen: list[dict] = [{} for _ in planes]  # its intervals when that was worked out
        self._constant_payloads: dict[int, Constant] = {}
        self._next_heartbeat = 0.0
        self._reported: dict[tuple[int, str], int] = {}
        self.link_losses: list[tuple[int, float, float]] = []  # (sysid, from s, until s) of simulated time
        self._velocity: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # the fleet's, until it moves

    @property
    def wind(self) -> tuple[float, float]:
        """The wind now, (east, north) m/s: the truth the planes fly in."""
        return self.air.truth

    # ----- simulation -----------------------------------------------------
    def step(self, dt_s: float | None = None) -> None:
        """One physics step of ``dt_s`` (default: the main loop's period)."""
        dt_s = self.dt_s if dt_s is None else dt_s
        f, t = self.fleet, self.t_s
        self._velocity = None
        wind = self.air.at(t)   # over the step: the sample t falls in
        n = len(self.planes)
        orbit = np.zeros(n, dtype=bool)
        cx, cy, radius = np.zeros(n), np.zeros(n), np.ones(n)
        for k, plane in enumerate(self.planes):
            plane.alt_m = float(f.alt_m[k])
            s = plane.steering(t, f.x_m[k], f.y_m[k])
            self._commands(k, plane, s, t)
            if s.kind == "orbit":
                orbit[k] = True
                cx[k], cy[k], radius[k] = s.centre_x_m, s.centre_y_m, s.radius_m
        if orbit.any():  # all orbiting planes at once: the tracking law around the point
            self._orbit_banks(np.nonzero(orbit)[0], cx, cy, radius)
        f.step(dt_s, *wind)
        self._velocity = None
        self.t_s += dt_s
        self.air.at(self.t_s)   # the wind the planes are in now, for telemetry
        self.ticks += 1

    def _commands(self, k: int, plane: Plane, s: Steering, t: float) -> None:
        """Plane ``k``'s limits and what its guidance asks, into the fleet (an orbit's bank
        comes from :meth:`_orbit_banks`, for all orbiting planes at once)."""
        f, lim = self.fleet, plane.params
        f.airspeed_target_mps[k] = plane.airspeed_target(t)
        f.alt_target_m[k] = plane.altitude_target_m
        f.climb_max_mps[k] = min(CLIMB_MAX_MPS, plane.climb_rate_mps or CLIMB_MAX_MPS)
        f.trim_throttle[k] = lim["TRIM_THROTTLE"] / 100.0
        f.airspeed_min_mps[k] = lim["AIRSPEED_MIN"]
        f.roll_tau_s[k] = lim["RLL2SRV_TCONST"]
        f.roll_rate_max_rps[k] = math.radians(lim["SHIM_ROLL_RATE"])
        f.turn_eff[k] = lim["SHIM_TURN_EFF"]
        f.eas2tas[k] = lim["SHIM_EAS2TAS"]
        f.pitch_direct[k] = s.pitch_rad is not None
        f.throttle_direct[k] = s.throttle is not None
        if s.pitch_rad is not None:  # ModeGuided::update(): within PTCH_LIM_MIN/MAX_DEG
            f.pitch_cmd_rad[k] = min(max(s.pitch_rad, math.radians(lim["PTCH_LIM_MIN_DEG"])),
                                     math.radians(lim["PTCH_LIM_MAX_DEG"]))
        if s.throttle is not None:
            f.throttle[k] = s.throttle
        roll_limit = math.radians(lim["ROLL_LIMIT_DEG"])
        if s.kind == "bank":
            f.bank_cmd_rad[k] = min(max(s.bank_rad, -roll_limit), roll_limit)
        elif s.kind == "heading":
            f.bank_cmd_rad[k] = self._heading_bank_rad(k, s, roll_limit)
        elif s.kind != "orbit":
            f.bank_cmd_rad[k] = 0.0

    def _orbit_banks(self, idx: np.ndarray, cx: np.ndarray, cy: np.ndarray, radius: np.ndarray) -> None:
        """The banks of planes ``idx`` orbiting their points: the tracking law (5) about each."""
        f = self.fleet
        dx, dy = f.x_m[idx] - cx[idx], f.y_m[idx] - cy[idx]
        rng = np.maximum(np.hypot(dx, dy), 1.0)
        eta = eta_rad(f.heading_rad[idx], np.arctan2(dx, dy))
        # in the air mass the fixed point drifts at minus the wind (the autopilot's wind
        # estimate): the paper's moving-target case
        we, wn = self.air.estimate
        drift_speed = math.hypot(we, wn)
        drift_heading = math.atan2(-we, -wn)
        r = tracking_yaw_rate_rps(rng, eta, f.heading_rad[idx], f.airspeed_mps[idx], radius[idx],
                                  drift_speed, drift_heading, LOITER_K1, LOITER_K2)
        bank = np.arctan(f.airspeed_mps[idx] * r / G_MPS2)
        limits = np.radians([self.planes[k].params["ROLL_LIMIT_DEG"] for k in idx])
        f.bank_cmd_rad[idx] = np.clip(bank, -limits, limits)

    def _heading_bank_rad(self, k: int, s: Steering, roll_limit_rad: float) -> float:
        """ModeGuided::update(), heading path: bank = GUIDED_P (centidegrees per radian) times the
        heading error (of the yaw, or of the ground course), within atan(accel / g) and the roll
        limit (measured: 22.1 deg at 4 m/s^2). That the turn is then slower than asked (7.3 deg/s
        where 11.4 was due) is the airframe's, SHIM_TURN_EFF, not the heading path's."""
        f, plane = self.fleet, self.planes[k]
        if s.course:
            ve, vn, _ = self.ground_velocity_of(k)
            now = math.atan2(ve, vn)
        else:
            now = float(f.heading_rad[k])
        err = float(wrap_pi(s.heading_rad - now))
        bank = math.radians(plane.params["GUIDED_P"] / 100.0 * err)
        limit = min(math.atan(s.lat_accel_mps2 / G_MPS2), roll_limit_rad)
        return min(max(bank, -limit), limit)

    # ----- MAVLink ----------------------------------------------------------
    def ground_velocity_of(self, k: int) -> tuple[float, float, float]:
        """Plane ``k``'s (east, north, up) ground velocity, m/s. The whole fleet's is computed
        once per state, not once per message: per message it made a telemetry round O(n^2),
        28 % of the shim's time at 250 vehicles."""
        ve, vn, vu = self._fleet_velocity()
        return float(ve[k]), float(vn[k]), float(vu[k])

    def _fleet_velocity(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._velocity is None:
            ve, vn, vu = self.fleet.ground_velocity(*self.wind)
            self._velocity = (np.asarray(ve), np.asarray(vn), np.asarray(vu))
        return self._velocity

    def handle(self, endpoint: Endpoint, msgs: list) -> None:
        self._velocity = None   # a command may move a plane's state before the next step
        if endpoint.muted:
            return  # the radio is out: what was sent never arrived
        self._handle_now(endpoint, endpoint.admit(msgs, None if self._clock is None else self._clock.now_s()))

    @property
    def rover(self) -> Rover | None:
        """The first target (the one target of most missions)."""
        return self.rovers[0] if self.rovers else None

    def _rover_of(self, endpoint: Endpoint) -> Rover | None:
        return next((rv for rv in self.rovers if endpoint is rv.ep), None)

    def _handle_now(self, endpoint: Endpoint, msgs: list) -> None:
        rv = self._rover_of(endpoint)
        if rv is not None:
            for msg in msgs:
                self._handle_rover(rv, msg)
            return
        k = self._index[endpoint.sysid]
        plane = self.planes[k]
        for msg in msgs:
            for reply in plane.handle(msg, self.t_s, self.fleet.x_m[k], self.fleet.y_m[k], endpoint.link):
                if not isinstance(reply, int):
                    endpoint.send(reply)
                elif reply == mav.MAVLINK_MSG_ID_HOME_POSITION:
                    endpoint.send(self._home(plane, endpoint.link))
                elif reply == STATS:
                    self._stats(endpoint, plane.boot_s(self.t_s))
                else:  # REQUEST_MESSAGE for a telemetry message
                    endpoint.send(self._telemetry(k, reply, endpoint.link))

    def _handle_rover(self, rv: Rover, msg: Any) -> None:
        ep = rv.ep
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST" or kind == "PARAM_REQUEST_READ":
            # clients such as MAVProxy keep asking until a system has a parameter
            ep.send(ep.link.param_value_encode(b"SYSID_THISMAV", float(ep.sysid), mav.MAV_PARAM_TYPE_REAL32, 1, 0))
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            result, stats_now = mav.MAV_RESULT_UNSUPPORTED, False
            if msg.command == mav.MAV_CMD_GET_HOME_POSITION:
                result = mav.MAV_RESULT_ACCEPTED
            elif msg.command == mav.MAV_CMD_REQUEST_MESSAGE:
                result, stats_now = mav.MAV_RESULT_ACCEPTED, as_int(msg.param1) == STATS
            elif msg.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL and as_int(msg.param1) == STATS:
                rv.stats_interval_s = msg.param2 / 1e6 if msg.param2 > 0 else None
                result = mav.MAV_RESULT_ACCEPTED
            ep.send(ep.link.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
            if stats_now:
                self._stats(ep, rv.boot_s(self.t_s))
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            ep.send(ep.link.timesync_encode(timesync_tc1_ns(rv.boot_s(self.t_s)), msg.ts1))

    def emit(self) -> None:
        """Send what is due at the current simulated time."""
        t = self.t_s
        for ep in self._all_eps:  # the impairment's held messages, both ways
            held = ep.due(t)
            if held:
                self._handle_now(ep, held)
        for sysid, start, end in self.link_losses:
            ep = self._endpoint_of(sysid)
            ep.muted = start <= t < end
        beat = t >= self._next_heartbeat
        if beat:
            self._next_heartbeat = t + 1.0
            for rover in self.rovers:
                ep = rover.ep
                ep.send(ep.link.heartbeat_encode(mav.MAV_TYPE_GROUND_ROVER, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                 mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, mav.MAV_STATE_ACTIVE))
                # the shim's own word (no real target says it): how far into the mission's motion
                # the target is, so a flight can be simulated again from the same moment
                ep.send(ep.link.named_value_float_encode(int(rover.boot_s(t) * 1000) & 0xFFFFFFFF,
                                                         MOTION_T_NAME, float(t)))
        state: list[FleetState] = []  # the fleet read once, at the first telemetry message due
        for k, plane in enumerate(self.planes):
            ep = self.endpoints[k]
            if beat or plane.heartbeat_now:  # a mode change is announced at once
                plane.heartbeat_now = False
                ep.send(plane.heartbeat(ep.link))
            # most ticks nothing of a plane's is due: skip its 30-odd intervals unless one may be,
            # or a client changed them (a raised rate applies at once)
            if t >= self._next_due[k] or plane.intervals_s != self._intervals_seen[k]:
                self._emit_due(k, plane, ep, t, state)
            while plane.notes:
                severity, text = plane.notes.pop(0)
                ep.send(ep.link.statustext_encode(severity, text.encode()[:50]))
        for rv in self.rovers:
            while t >= rv.next_s - 1e-9:  # every report due, on its own time
                self._rover_report(rv)
            if rv.stats_interval_s is not None and t - rv.stats_last_s >= rv.stats_interval_s - 1e-9:
                rv.stats_last_s = t
                self._stats(rv.ep, rv.boot_s(t))

    def _emit_due(self, k: int, plane: Plane, ep: Endpoint, t: float, state: list[FleetState]) -> None:
        """Plane ``k``'s messages due at ``t``; then when the next may be."""
        last = self._last_sent[k]
        batch: list[tuple[Packer, bytes]] = []  # sent together (Endpoint.send_payloads)
        for msg_id, interval in plane.intervals_s.items():
            if interval is not None and t - last[msg_id] >= interval - 1e-9:
                # keep the cadence (no drift), unless far behind it
                last[msg_id] = last[msg_id] + interval if t - last[msg_id] < 2 * interval else t
                packed = None if msg_id == STATS else self._packed(k, plane, msg_id, ep, state)
                if packed is not None:
                    batch.append(packed)
                    continue
                ep.send_payloads(batch)  # what was due before it goes first
                batch = []
                if msg_id == STATS:
                    self._stats(ep, plane.boot_s(t))
                else:
                    ep.send(self._telemetry(k, msg_id, ep.link))
        ep.send_payloads(batch)
        # a bound 1 us early, well beyond the rounding of t - last: the exact test above decides
        due = [last[msg_id] + interval for msg_id, interval in plane.intervals_s.items() if interval is not None]
        self._next_due[k] = min(due) - 1e-6 if due else math.inf
        self._intervals_seen[k] = dict(plane.intervals_s)

    def _packed(self, k: int, plane: Plane, msg_id: int, ep: Endpoint,
                state: list[FleetState]) -> tuple[Packer, bytes] | None:
        """``self._telemetry(k, msg_id, ep.link)`` as its packer and payload, packed from the fleet's
        values (:mod:`sitl_shim.telemetry`) without a pymavlink message; None: not packed here."""
        constant = self._constant_payloads.get(msg_id)
        if constant is None and msg_id in CONSTANT_TELEMETRY:  # the same content from every plane, always
            msg = self._telemetry(k, msg_id, ep.link)
            constant = self._constant_payloads[msg_id] = Constant(Packer(type(msg)), payload_of(msg))
        if constant is not None:
            return constant
        if msg_id == WIND or msg_id == WIND_COV:
            return telemetry.PACKERS[msg_id], telemetry.PACKERS[msg_id].payload(*self._wind_fields(k, plane, msg_id))
        if msg_id not in telemetry.PACKERS:
            return None
        if not state:
            state.append(FleetState(self, self._fleet_velocity()))
        s, boot_s = state[0], plane.boot_s(self.t_s)
        boot_ms = int(boot_s * 1000)
        if msg_id == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            payload = telemetry.global_position_int(s, k, boot_ms)
        elif msg_id == mav.MAVLINK_MSG_ID_ATTITUDE:
            payload = telemetry.attitude(s, k, boot_ms)
        elif msg_id == mav.MAVLINK_MSG_ID_VFR_HUD:
            payload = telemetry.vfr_hud(s, k, plane.params["TRIM_THROTTLE"])
        elif msg_id == mav.MAVLINK_MSG_ID_GPS_RAW_INT:
            payload = telemetry.gps_raw_int(s, k, plane.gps_time_usec(boot_s, self.utc_s()))
        else:
            payload = telemetry.system_time(self.utc_s(), boot_ms)
        return telemetry.PACKERS[msg_id], payload

    def _endpoint_of(self, sysid: int) -> Endpoint:
        if sysid in self._index:
            return self.endpoints[self._index[sysid]]
        for rv in self.rovers:
            if sysid == rv.ep.sysid:
                return rv.ep
        raise ValueError(f"no system with sysid {sysid}")

    def _rover_report(self, rv: Rover) -> None:
        t = rv.next_s  # the measurement's own time: physics ticks need not fall on it
        rv.reports += 1
        rv.next_s = rv.reports * rv.period_s
        meas = rv.target.measurement
        sched = rv.schedule
        k = None if sched is None or rv.step_s is None else int(round(t / rv.step_s))
        if sched is not None and k is not None and k < len(sched[1]):
            keep, (nx, ny) = bool(sched[1][k]), sched[0][k]
        else:
            keep = rv.reports == 1 or rv.rng.random() >= meas.dropout
            nx, ny = (rv.rng.normal(0, meas.noise_m, 2) if meas.noise_m > 0 else (0.0, 0.0))
        if not keep:
            return
        x, y = rv.position(t)
        x, y = x + nx, y + ny
        lat, lon = self.frame.to_global(x, y)
        alt_mm = int(self.frame.alt_m * 1000)
        rv.last_report = rv.ep.link.global_position_int_encode(int(round(rv.boot_s(t) * 1000)), int(round(lat * 1e7)),
                                                               int(round(lon * 1e7)), alt_mm, 0, 0, 0, 0, 65535)
        rv.ep.send(rv.last_report)
        rv.sent += 1
        rv.last_sent_xy = (x, y)

    def _telemetry(self, k: int, msg_id: int, link):
        if msg_id in BACKGROUND:
            return background_message(msg_id)
        f, plane = self.fleet, self.planes[k]
        boot_s = plane.boot_s(self.t_s)
        boot_ms = int(boot_s * 1000)
        lat, lon = self.frame.to_global(f.x_m[k], f.y_m[k])
        lat_e7, lon_e7 = int(round(lat * 1e7)), int(round(lon * 1e7))
        alt_amsl_mm = int((self.frame.alt_m + f.alt_m[k]) * 1000)
        ve, vn, vu = self.ground_velocity_of(k)
        heading_deg = math.degrees(f.heading_rad[k]) % 360.0
        if msg_id == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return link.global_position_int_encode(boot_ms, lat_e7, lon_e7, alt_amsl_mm, int(f.alt_m[k] * 1000),
                                                   int(vn * 100), int(ve * 100), int(-vu * 100),
                                                   int(heading_deg * 100) % 36000)
        if msg_id == mav.MAVLINK_MSG_ID_ATTITUDE:
            roll, pitch = float(f.bank_rad[k]), float(f.pitch_rad[k])
            p, q, r = body_rates(roll, pitch, float(f.bank_rate_rps[k]), float(f.pitch_rate_rps[k]),
                                 float(f.yaw_rate_rps[k]))
            return link.attitude_encode(boot_ms, roll, pitch, float(wrap_pi(f.heading_rad[k])),
                                        float(p), float(q), float(r))
        if msg_id == mav.MAVLINK_MSG_ID_VFR_HUD:
            ground = math.hypot(ve, vn)
            throttle = int(100 * (f.throttle[k] if f.throttle_direct[k] else plane.params["TRIM_THROTTLE"] / 100))
            return link.vfr_hud_encode(float(f.airspeed_mps[k]), ground, int(heading_deg), throttle,
                                       float(self.frame.alt_m + f.alt_m[k]), vu)
        if msg_id == mav.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = SENSORS_ALL
            return link.sys_status_encode(sensors, sensors, sensors, 200, 12600, 500, 90, 0, 0, 0, 0, 0, 0)
        if msg_id == mav.MAVLINK_MSG_ID_GPS_RAW_INT:
            cog = int(math.degrees(math.atan2(ve, vn)) % 360 * 100)
            return link.gps_raw_int_encode(plane.gps_time_usec(boot_s, self.utc_s()), mav.GPS_FIX_TYPE_3D_FIX,
                                           lat_e7, lon_e7, alt_amsl_mm, 80, 120, int(math.hypot(ve, vn) * 100), cog, 14)
        if msg_id == mav.MAVLINK_MSG_ID_SYSTEM_TIME:
            # GCS_MAVLINK::send_system_time(): UTC from the RTC, and millis() since boot
            return link.system_time_encode(int(self.utc_s() * 1e6), boot_ms)
        if msg_id == WIND:
            return link.wind_encode(*self._wind_fields(k, plane, msg_id))
        if msg_id == WIND_COV:
            return link.wind_cov_encode(*self._wind_fields(k, plane, msg_id))
        raise ValueError(msg_id)

    def _wind_fields(self, k: int, plane: Plane, msg_id: int) -> tuple:
        """WIND's or WIND_COV's fields (encode order, which is also their wire order) from the
        autopilot's estimate of the air (air.py): the shim's air has no vertical motion."""
        east, north = self.air.estimate
        if msg_id == WIND:
            # GCS_MAVLINK_Plane::send_wind(): wind is AP_AHRS::wind_estimate(), NED; the direction
            # it comes from, degrees(atan2f(-wind.y, -wind.x)): -180..180, not wrapped to 0..360;
            # the speed is the vector's length; speed_z its down component
            return math.degrees(math.atan2(-east, -north)), math.sqrt(east * east + north * north + 0.0), 0.0
        # PX4 streams/WIND_COV.hpp: time_usec the estimate's timestamp (hrt, since boot); wind_x
        # north, wind_y east, wind_z 0; var_horiz variance_north + variance_east; var_vert 0;
        # wind_alt the vehicle's AMSL altitude; both accuracies 0
        var = self.air.estimate_variance_m2s2()
        return (int(plane.boot_s(self.t_s) * 1e6), north, east, 0.0, 2.0 * var, 0.0,
                float(self.frame.alt_m + self.fleet.alt_m[k]), 0.0, 0.0)

    def utc_s(self) -> float:
        """The simulated UTC every system shares, in seconds since 1970."""
        return self.utc_start_s + self.t_s

    def _home(self, plane: Plane, link):
        lat, lon = self.frame.to_global(*plane.home)
        # GCS_MAVLINK::send_home_position(): time_usec is micros64(), time since boot
        return link.home_position_encode(int(lat * 1e7), int(lon * 1e7), int(self.frame.alt_m * 1000),
                                         0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                         int(plane.boot_s(self.t_s) * 1e6))

    def _stats(self, ep: Endpoint, boot_s: float) -> None:
        """The shim's receive counters as NAMED_VALUE_INT, and a STATUSTEXT for each that grew.
        Sent only when a client asks (SET_MESSAGE_INTERVAL or REQUEST_MESSAGE of NAMED_VALUE_INT):
        a real radio budget has no room for them."""
        c = ep.counters
        for name, value in (("rx_bad", c.bad_data), ("rx_other", c.other_sysid),
                            ("rx_unsign", c.unsigned), ("rx_badsig", c.bad_signature),
                            ("rx_msgs", c.messages)):
            ep.send(ep.link.named_value_int_encode(int(boot_s * 1000), name.encode(), value))
            key = (ep.sysid, name)
            if name != "rx_msgs" and value > self._reported.get(key, 0):
                self._reported[key] = value
                ep.send(ep.link.statustext_encode(mav.MAV_SEVERITY_WARNING, f"shim: {name} {value}".encode()))

    # ----- loop ---------------------------------------------------------------
    def bind(self) -> None:
        self._index = {ep.sysid: k for k, ep in enumerate(self.endpoints)}
        self._all_eps = self.endpoints + [rv.ep for rv in self.rovers]

    @contextlib.contextmanager
    def _serving(self):
        """Until SIGINT/SIGTERM: yields (stop flag, a selector over every endpoint, the endpoints);
        on the way out the signal handlers are restored and every socket closed."""
        self.bind()
        stop = {"now": False}

        def request_stop(*_):
            stop["now"] = True
        old = {s: signal.signal(s, request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
        all_eps = self.endpoints + [rv.ep for rv in self.rovers]
        sel = make_selector(all_eps)
        try:
            yield stop, sel, all_eps
        finally:
            for s, handler in old.items():
                signal.signal(s, handler)
            sel.close()
            for ep in all_eps:
                ep.close()

    def run(self, speedup: float = 1.0, duration_s: float | None = None, wall0: float | None = None,
            orphaned: Callable[[], bool] = lambda: False) -> None:
        """Run until SIGINT/SIGTERM (or ``duration_s`` of simulated time, or ``orphaned()``:
        the process that started this part of a split shim is gone)."""
        clock = self._clock = Clock(speedup, wall0)
        with self._serving() as (stop, sel, _):
            while not stop["now"] and (duration_s is None or self.t_s < duration_s) and not orphaned():
                now = clock.now_s()
                if now - self.t_s > 1.0:  # far behind the wall: skip ahead rather than spiral
                    self.late_ticks += int((now - self.t_s) / self.dt_s)
                    self.t_s = now
                while self.t_s + self.dt_s <= now:
                    self.step()
                    self.emit()
                for key, _ in sel.select(clock.wall_until(self.t_s + self.dt_s)):
                    self._receive(key.data)

    # ----- lock-step ------------------------------------------------------------
    def run_lockstep(self, control: "socket.socket", duration_s: float | None = None, clients: int = 1) -> None:
        """Simulated time moves only when the controller says: ``STEP T`` (ASCII, seconds)
        on ``control`` steps the world to T and answers ``AT T``. Until the first STEP the
        world is frozen at 0 and greets each new peer with its system's heartbeat and
        telemetry, so a controller's preflight runs without time passing. ArduPilot's SITL
        lock-steps with its physics back end the same way; this makes a flight over real
        UDP deterministic and as fast as the two processes allow. With ``clients`` > 1 (a
        companion per vehicle) it moves only as far as all of them have asked."""
        self.barrier = StepBarrier(clients)
        self._lockstep(control, lambda all_eps: self._step_request(control, all_eps), duration_s)

    def serve_steps(self, pipe: "socket.socket", duration_s: float | None = None) -> None:
        """Lock-step for one part of a split shim (:mod:`sitl_shim.split`): the times to step to
        come over ``pipe`` from the process that holds the STEP port (one float64 each), and
        the time reached goes back the same way. An empty read: that process is gone."""
        def step_asked(all_eps: list[Endpoint]) -> bool:
            data = pipe.recv(8)
            if not data:
                raise _Orphaned
            self._advance_to(struct.unpack("<d", data)[0], all_eps)
            pipe.send(struct.pack("<d", self.t_s))
            return True
        with contextlib.suppress(_Orphaned):
            self._lockstep(pipe, step_asked, duration_s)

    def _lockstep(self, control: "socket.socket", step_asked: Callable[[list[Endpoint]], bool],
                  duration_s: float | None) -> None:
        """The lock-step loop over every endpoint and ``control``: ``step_asked(all_eps)`` when
        ``control`` is readable (True once it stepped the world)."""
        stepping = False
        next_greeting = 0.0
        with self._serving() as (stop, sel, all_eps):
            sel.register(control, selectors.EVENT_READ, None)
            while not stop["now"] and (duration_s is None or self.t_s < duration_s):
                for key, _ in sel.select(0.2):
                    if key.data is None:
                        stepping = step_asked(all_eps) or stepping
                    else:
                        self._receive(key.data)
                if not stepping and (any(ep.new_peer for ep in all_eps) or time.monotonic() >= next_greeting):
                    # frozen: greet new peers, and every peer again each wall second, so that a
                    # lossy link still delivers one heartbeat and position (stamped alike: the
                    # repeats are refused as not new)
                    next_greeting = time.monotonic() + 1.0
                    for ep in all_eps:
                        ep.new_peer = False
                        if ep.peers:
                            self._greet(ep)

    def _receive(self, ep: Endpoint) -> None:
        msgs = ep.receive()
        if msgs:
            self.handle(ep, msgs)

    def _step_request(self, control: "socket.socket", all_eps: list[Endpoint]) -> bool:
        """``STEP T`` asks: what the controllers sent before them is handled first, then the
        world steps as far as every client has asked (see StepBarrier) and answers those it
        reached. True if a step request was served."""
        def advance(until_s: float) -> float:
            self._advance_to(until_s, all_eps)
            return self.t_s
        _, served = serve_asks(control, self.barrier, self.t_s, advance)
        return served

    def _advance_to(self, until_s: float, all_eps: list[Endpoint]) -> None:
        for ep in all_eps:  # the setpoints of the ticks that asked for this step
            self._receive(ep)
        while self.t_s < until_s - 1e-9:  # land on the time asked: a last, shorter step if need be
            self.step(min(self.dt_s, until_s - self.t_s))
            self.emit()

    # ----- a world in parts (sitl_shim.split) ------------------------------------
    def part(self, index: np.ndarray, with_rovers: bool) -> "World":
        """The planes at ``index`` (and the targets, if ``with_rovers``) as a world of their own,
        before it has flown: its own planes fly as they would in the whole world, for nothing
        of one plane depends on another's (each has its socket, its state and its draws). The
        step, the UTC and the wind are the whole world's."""
        assert self.ticks == 0, "a world is cut into parts before it flies"
        planes = [self.planes[k] for k in index]
        endpoints = [self.endpoints[k] for k in index]
        part = World(planes, self.fleet.take(index), self.frame, endpoints, self.rovers if with_rovers else [],
                     self.air.spec, self.utc_start_s)
        part.dt_s = self.dt_s
        part.air = Air(self.air.spec, self.dt_s)   # the whole's series: the same seed on the same grid
        sysids = {ep.sysid for ep in endpoints + [rv.ep for rv in part.rovers]}
        part.link_losses = [loss for loss in self.link_losses if loss[0] in sysids]
        part.bind()
        return part

    def _greet(self, ep: Endpoint) -> None:
        """A frozen world's first words to a new peer: heartbeat, and one of everything it streams."""
        rv = self._rover_of(ep)
        if rv is not None:
            if rv.reports == 0:
                self._rover_report(rv)
            elif rv.last_report is not None:
                ep.send(rv.last_report)
            return
        k = self._index[ep.sysid]
        plane = self.planes[k]
        ep.send(plane.heartbeat(ep.link))
        for msg_id, interval in plane.intervals_s.items():
            if interval is not None and msg_id != STATS:
                ep.send(self._telemetry(k, msg_id, ep.link))


# what _telemetry sends the same, whatever the plane and its state: packed once
CONSTANT_TELEMETRY = frozenset(BACKGROUND) | {mav.MAVLINK_MSG_ID_SYS_STATUS}
SENSORS_ALL = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
               | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | mav.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
               | mav.MAV_SYS_STATUS_SENSOR_GPS | mav.MAV_SYS_STATUS_GEOFENCE)


class PlaneSpec(NamedTuple):
    """One plane to build: where it starts and what it is."""
    sysid: int
    x_m: float
    y_m: float
    heading_rad: float
    alt_m: float
    airspeed_mps: float
    roll_limit_deg: float
    orbit_m: float
    airframe: Airframe


def build_world(mission: Mission | None, vehicles: int = 0, home: Sequence[float] | None = None,
                base_port: int = 14560, key: bytes | None = None, target_only: bool = False,
                wind: Wind | tuple[float, float] | None = None, seed: int = 0,
                boot_ages_s: dict[int, float] | None = None, utc_start_s: float | None = None) -> World:
    """Planes at the mission's starts (or ``vehicles`` around ``home``) plus the target rover.

    ``wind``: None flies the mission's (steady and gusts; calm without a mission); (east, north)
    replaces its steady part, the gusts kept (``--wind``); a :class:`Wind` is flown as it is.

    ``boot_ages_s``: sysid -> seconds that system booted before the shim started (the rest
    take their defaults, :func:`default_boot_age_s` and TARGET_BOOT_AGE_S)."""
    frame, specs, targets = _mission_specs(mission) if mission is not None else _ring_specs(vehicles, home)
    if target_only:
        specs = []
    boot_ages_s = _checked_boot_ages(boot_ages_s, specs, targets)
    planes: list[Plane] = []
    endpoints: list[Endpoint] = []
    for k, spec in enumerate(specs):
        planes.append(_plane(spec, frame, default_boot_age_s(k)))
        endpoints.append(Endpoint(spec.sysid, 1, 0 if base_port == 0 else base_port + 1 + k, key))
    fleet = Fleet.at([s.x_m for s in specs], [s.y_m for s in specs], [s.alt_m for s in specs],
                     [s.heading_rad for s in specs], [s.airspeed_mps for s in specs])
    rovers = [_rover(t, j, base_port, len(specs), key, seed, mission) for j, t in enumerate(targets)]
    for plane in planes:
        plane.boot_age_s = boot_ages_s.get(plane.sysid, plane.boot_age_s)
    for rover in rovers:
        rover.boot_age_s = boot_ages_s.get(rover.ep.sysid, rover.boot_age_s)
    world = World(planes, fleet, frame, endpoints, rovers, mission_wind(mission, wind), utc_start_s)
    world.bind()
    return world


def mission_wind(mission: Mission | None, wind: Wind | tuple[float, float] | None = None) -> Wind:
    """The wind to fly: the mission's, its steady part replaced by ``wind`` = (east, north) if given."""
    base = mission.wind if mission is not None else Wind()
    if wind is None:
        return base
    if isinstance(wind, Wind):
        return wind
    east, north = wind
    return replace(base, east_mps=float(east), north_mps=float(north))


def _rover(target: Target, j: int, base_port: int, planes: int, key: bytes | None, seed: int,
           mission: Mission | None) -> Rover:
    """Target ``j``: the first on the base port, the others after the planes' ports. Its reports
    draw from simulate's seed for it (:func:`mavformation.target.target_seed`)."""
    port = 0 if base_port == 0 else (base_port if j == 0 else base_port + planes + j)
    return Rover(target, Endpoint(target.sysid, 1, port, key), target_seed(seed, j),
                 mission.step_s if mission else None, mission.duration_s if mission else 0.0)


def _mission_specs(mission: Mission) -> tuple[LocalFrame, list[PlaneSpec], tuple[Target, ...]]:
    """The mission's vehicles at its starts (drawn from its spawn section where it has one)."""
    frame = LocalFrame(mission.home.lat_deg, mission.home.lon_deg, mission.home.alt_m)
    targets = mission.all_targets
    x0, y0, psi0 = initial_poses(mission, *per_agent([t.start_x_m for t in targets], [t.start_y_m for t in targets],
                                                     np.array(mission.target_of())))
    specs = [PlaneSpec(v.id, x0[k], y0[k], psi0[k], v.altitude_m, v.airspeed_mps, v.roll_limit_deg, v.orbit_m,
                       v.airframe) for k, v in enumerate(mission.vehicles)]
    for v in mission.vehicles:
        if not 1 <= v.id <= 250:
            raise ValueError(f"{mission.source}: vehicle id {v.id}: MAVLink system ids run from 1 to 250")
    return frame, specs, mission.all_targets


def _ring_specs(vehicles: int, home: Sequence[float] | None
                ) -> tuple[LocalFrame, list[PlaneSpec], tuple[Target, ...]]:
    """Without a mission: ``vehicles`` planes on a 300 m ring around ``home``, a still target."""
    if not 0 <= vehicles <= 250:
        raise ValueError(f"--vehicles {vehicles}: MAVLink system ids run from 1 to 250")
    frame = LocalFrame(*(home or (-35.363262, 149.165237, 584.0)))
    specs = []
    for k in range(vehicles):
        a = 2 * math.pi * k / max(vehicles, 1)
        specs.append(PlaneSpec(k + 1, 300 * math.sin(a), 300 * math.cos(a), a + math.pi / 2, 100.0, 20.0, 35.0,
                               100.0, Airframe()))
    return frame, specs, (Target(200, 0.0, 0.0, (), Measurement(5.0, 0.0, 0.0), 0.5),)


def _checked_boot_ages(boot_ages_s: dict[int, float] | None, specs: list[PlaneSpec],
                       targets: tuple[Target, ...]) -> dict[int, float]:
    boot_ages = dict(boot_ages_s or {})
    known = {spec.sysid for spec in specs} | {t.sysid for t in targets}
    for sysid, age in boot_ages.items():
        if sysid not in known:
            raise ValueError(f"--boot-age {sysid}=...: no system with sysid {sysid} (systems: {sorted(known)})")
        if not 0.0 <= age <= MAX_BOOT_AGE_S:
            raise ValueError(f"--boot-age {sysid}={age:g}: expected 0 to {MAX_BOOT_AGE_S:g} seconds")
    return boot_ages


def _plane(spec: PlaneSpec, frame: LocalFrame, boot_age_s: float) -> Plane:
    """An ArduPlane (or a PX4 plane, as its airframe says) with the airframe's parameters."""
    kind = Px4Plane if spec.airframe.autopilot == "px4" else Plane
    v, roll, af = spec.airspeed_mps, spec.roll_limit_deg, spec.airframe
    plane = kind(spec.sysid, spec.x_m, spec.y_m, spec.alt_m, v, roll, loiter_radius_m(v, roll, spec.orbit_m))
    plane.params["RLL2SRV_TCONST"] = float(af.roll_tau_s)
    plane.params["SHIM_ROLL_RATE"] = float(af.roll_rate_max_dps)
    plane.params["SHIM_TURN_EFF"] = float(af.turn_efficiency)
    plane.params["SHIM_EAS2TAS"] = float(af.eas2tas)
    plane.params["SCHED_LOOP_RATE"] = float(af.loop_rate_hz)
    plane.params["TRIM_THROTTLE"] = float(af.trim_throttle_pct)
    plane.home_alt_amsl_m = frame.alt_m
    plane.boot_age_s = boot_age_s
    return plane


def print_connections(world: World, out=sys.stdout) -> None:
    for ep in world.endpoints:
        print(f"vehicle sysid {ep.sysid}: {ep.connection_string}", file=out)
    for rover in world.rovers:
        print(f"target sysid {rover.ep.sysid}: {rover.ep.connection_string}", file=out)
    out.flush()

