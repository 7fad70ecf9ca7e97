"""The shim's world as physics: its state, and one physics step of every plane at once.

Each plane's autopilot says what it wants this tick (:meth:`Plane.steering`); the step puts
its limits and commands into the fleet (an orbit's bank from the tracking law about its
point, for all orbiting planes at once) and flies the fleet through the air
(:mod:`sitl_shim.flight`, :mod:`sitl_shim.air`). Imports the core's geometry, tracking law,
mission types and gravity, and the shim's autopilot, flight, air, network and rover types;
nothing of the wire.
"""
from __future__ import annotations

import math
import time

import numpy as np

from mavformation.geo import LocalFrame
from mavformation.laws.geometry import eta_rad, wrap_pi
from mavformation.laws.tracking import tracking_yaw_rate_rps
from mavformation.mission import Wind
from mavformation.model import G_MPS2

from .air import Air, as_wind
from .autopilot import Plane, Steering
from .flight import CLIMB_MAX_MPS, Fleet
from .network import Clock, Endpoint
from .rover import Rover
from .wire import Constant

PHYSICS_DT_S = 0.02   # 50 Hz simulation step: ArduPlane's default main loop (SCHED_LOOP_RATE)
LOITER_K1, LOITER_K2 = 0.5, 2.0  # the orbit guidance: the tracking law on a still point


class WorldPhysics:
    """The world's state (planes, fleet, targets, their endpoints, the air, the clock) and its
    physics step: each plane's guidance into the fleet, then the fleet flown through the air."""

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

    # ----- the fleet's ground velocity, once per state (read by the wire) ------------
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
