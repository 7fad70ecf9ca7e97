"""Flight model of every simulated aeroplane, vectorised, on mavformation.model.

Lateral: the bank follows its command as a first-order lag (RLL2SRV_TCONST, default
0.2 s) with a roll-rate limit (SHIM_ROLL_RATE, default 120 deg/s); the yaw rate is the
coordinated turn's g tan(phi) / V; the horizontal step is the core's exact arc, plus the
step's wind (the world's, sitl_shim/air.py: ground speed then differs from airspeed). Each step keeps the Euler-angle
rates it flew (bank, pitch, heading), from which :func:`body_rates` gives the gyro rates
ATTITUDE reports.

Longitudinal, per vehicle and per channel, as ArduPlane's GUIDED mixes them
(ModeGuided::update(): pitch and throttle each forced by SET_ATTITUDE_TARGET or left
to TECS):
- neither forced (LOITER, RTL, heading-path GUIDED, ...): as TECS does, airspeed and
  altitude go to their targets, first-order (SPEED_TAU, ALT_TAU) with a climb-rate limit.
- both forced: a point-mass energy model. Thrust per unit mass throttle * THRUST_MAX,
  drag DRAG_K V^2, flight-path angle = commanded pitch: V' = T - D - g sin(pitch),
  h' = V sin(pitch). DRAG_K is set so that trim throttle holds cruise airspeed in level
  flight; with pitch 0 and no thrust the aeroplane slows, as ArduPlane does. Measured on
  ArduPlane SITL's `plane` (docs/shim.md): its trim throttle holds AIRSPEED_CRUISE, full
  throttle sqrt(2) of it, the same at 30 deg of bank as level (no drag for the turn's
  lift), and THRUST_MAX fitted to its accelerations.
- pitch forced only: the climb follows the pitch, the airspeed is held (TECS throttle).
- throttle forced only: the altitude is held (TECS pitch), the airspeed follows the
  energy model at that flight-path angle.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field, fields

import numpy as np

from mavformation.model import G_MPS2, advance

ROLL_TAU_S = 0.2
ROLL_RATE_MAX_RPS = np.radians(120.0)
SPEED_TAU_S = 2.0
ALT_TAU_S = 3.0
CLIMB_MAX_MPS = 5.0
THRUST_MAX_MPS2 = 8.3        # full throttle, per unit mass (ArduPlane SITL's plane, fitted: docs/shim.md)
STALL_FRACTION = 0.5         # below this share of AIRSPEED_MIN the model holds the speed up


@dataclass
class Fleet:
    """State of n aeroplanes (local frame, metres, radians) and their commands."""
    x_m: np.ndarray
    y_m: np.ndarray
    alt_m: np.ndarray
    heading_rad: np.ndarray
    airspeed_mps: np.ndarray
    bank_rad: np.ndarray
    pitch_rad: np.ndarray
    # commands, written by the autopilots every tick; these and the rates below start from
    # __post_init__ (one value per plane), never from the constructor
    bank_cmd_rad: np.ndarray = field(init=False)
    pitch_direct: np.ndarray = field(init=False)    # bool: pitch commanded, else TECS holds altitude
    throttle_direct: np.ndarray = field(init=False)  # bool: throttle commanded, else TECS holds airspeed
    pitch_cmd_rad: np.ndarray = field(init=False)
    throttle: np.ndarray = field(init=False)
    airspeed_target_mps: np.ndarray = field(init=False)
    alt_target_m: np.ndarray = field(init=False)
    cruise_mps: np.ndarray = field(init=False)
    trim_throttle: np.ndarray = field(init=False)
    airspeed_min_mps: np.ndarray = field(init=False)
    roll_tau_s: np.ndarray = field(init=False)       # each plane's bank lag (RLL2SRV_TCONST)
    roll_rate_max_rps: np.ndarray = field(init=False)
    turn_eff: np.ndarray = field(init=False)         # share of g tan(phi) / V achieved (SHIM_TURN_EFF)
    eas2tas: np.ndarray = field(init=False)          # true over indicated airspeed (SHIM_EAS2TAS)
    climb_max_mps: np.ndarray = field(init=False)    # held climb-rate limit (a GUIDED_CHANGE_ALTITUDE rate)
    # the Euler-angle rates of the last step, for telemetry
    yaw_rate_rps: np.ndarray = field(init=False)
    bank_rate_rps: np.ndarray = field(init=False)
    pitch_rate_rps: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        n = len(self.x_m)
        self.bank_cmd_rad, self.pitch_cmd_rad = np.full(n, 0.0), np.full(n, 0.0)
        self.throttle, self.trim_throttle = np.full(n, 0.45), np.full(n, 0.45)
        self.airspeed_min_mps = np.full(n, 10.0)
        self.yaw_rate_rps, self.bank_rate_rps, self.pitch_rate_rps = np.full(n, 0.0), np.full(n, 0.0), np.full(n, 0.0)
        self.climb_max_mps = np.full(n, CLIMB_MAX_MPS)
        self.roll_tau_s, self.roll_rate_max_rps = np.full(n, ROLL_TAU_S), np.full(n, ROLL_RATE_MAX_RPS)
        self.turn_eff, self.eas2tas = np.full(n, 1.0), np.full(n, 1.0)
        self.pitch_direct, self.throttle_direct = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
        self.airspeed_target_mps = self.airspeed_mps.copy()
        self.cruise_mps = self.airspeed_mps.copy()
        self.alt_target_m = self.alt_m.copy()

    def take(self, index: np.ndarray) -> "Fleet":
        """The planes at ``index``, every field copied (commands and rates too)."""
        part = copy.copy(self)
        for f in fields(self):
            setattr(part, f.name, getattr(self, f.name)[index].copy())
        return part

    @classmethod
    def at(cls, x_m, y_m, alt_m, heading_rad, airspeed_mps) -> "Fleet":
        f = lambda v: np.array(v, dtype=float)
        n = len(x_m)
        return cls(f(x_m), f(y_m), f(alt_m), f(heading_rad), f(airspeed_mps), np.zeros(n), np.zeros(n))

    def step(self, dt_s: float, wind_east_mps: float = 0.0, wind_north_mps: float = 0.0) -> None:
        """Advance every aeroplane by ``dt_s`` under its current commands."""
        bank0, pitch0 = self.bank_rad, self.pitch_rad
        # bank: exact first-order response over the step (a lag shorter than the step does not
        # overshoot), then the roll-rate limit
        wanted = (self.bank_cmd_rad - self.bank_rad) * (1.0 - np.exp(-dt_s / np.maximum(self.roll_tau_s, 1e-3)))
        self.bank_rad = self.bank_rad + np.clip(wanted, -self.roll_rate_max_rps * dt_s, self.roll_rate_max_rps * dt_s)
        v = self.airspeed_mps          # indicated (EAS): what the autopilot holds and VFR_HUD says
        tas = v * self.eas2tas         # true: what moves the plane through the air
        # ArduPilot's SITL plane turns at ~0.69 of the coordinated rate (it slips): SHIM_TURN_EFF
        yaw_rate = self.turn_eff * G_MPS2 * np.tan(self.bank_rad) / np.maximum(tas, 1.0)
        self.yaw_rate_rps = yaw_rate

        # longitudinal: each channel commanded or held (see the module's docstring)
        climb_held = np.clip((self.alt_target_m - self.alt_m) / ALT_TAU_S, -self.climb_max_mps, self.climb_max_mps)
        climb = np.where(self.pitch_direct, tas * np.sin(self.pitch_cmd_rad), climb_held)
        pitch = np.where(self.pitch_direct, self.pitch_cmd_rad,
                         np.arcsin(np.clip(climb / np.maximum(tas, 1.0), -1, 1)))
        drag_k = self.trim_throttle * THRUST_MAX_MPS2 / np.maximum(self.cruise_mps, 1.0) ** 2
        thrust = np.clip(self.throttle, 0.0, 1.0) * THRUST_MAX_MPS2
        dv_energy = thrust - drag_k * v * v - G_MPS2 * np.sin(pitch)
        dv = np.where(self.throttle_direct, dv_energy, (self.airspeed_target_mps - v) / SPEED_TAU_S)
        self.pitch_rad = pitch

        # horizontal: the core's exact arc at the start-of-step true airspeed, plus wind
        self.x_m, self.y_m, self.heading_rad = advance(self.x_m, self.y_m, self.heading_rad,
                                                       tas * np.cos(self.pitch_rad), yaw_rate, dt_s,
                                                       wind_east_mps, wind_north_mps)
        self.alt_m = self.alt_m + climb * dt_s
        self.airspeed_mps = np.maximum(v + dv * dt_s, STALL_FRACTION * self.airspeed_min_mps)
        self.bank_rate_rps = (self.bank_rad - bank0) / dt_s
        self.pitch_rate_rps = (self.pitch_rad - pitch0) / dt_s

    def ground_velocity(self, wind_east_mps: float = 0.0, wind_north_mps: float = 0.0):
        """(east, north, up) ground velocity in m/s."""
        tas = self.airspeed_mps * self.eas2tas
        horizontal = tas * np.cos(self.pitch_rad)
        return (horizontal * np.sin(self.heading_rad) + wind_east_mps,
                horizontal * np.cos(self.heading_rad) + wind_north_mps,
                tas * np.sin(self.pitch_rad))


def body_rates(roll_rad, pitch_rad, roll_rate_rps, pitch_rate_rps, yaw_rate_rps):
    """Gyro rates (p, q, r) in the body frame from ZYX Euler angles and their rates.

    ATTITUDE.rollspeed/pitchspeed/yawspeed are the body-frame gyro rates: ArduPilot sends
    AP_AHRS::get_gyro() (GCS_Common.cpp, GCS_MAVLINK::send_attitude()), PX4
    vehicle_angular_velocity (streams/ATTITUDE.hpp). In a steady banked turn r is
    psi_dot cos(phi), less than the heading rate (measured on ArduPlane SITL: 0.18 rad/s
    at 31 deg of bank turning at 0.2 rad/s).
        p = phi_dot - psi_dot sin(theta)
        q = theta_dot cos(phi) + psi_dot sin(phi) cos(theta)
        r = -theta_dot sin(phi) + psi_dot cos(phi) cos(theta)
    """
    sphi, cphi = np.sin(roll_rad), np.cos(roll_rad)
    sth, cth = np.sin(pitch_rad), np.cos(pitch_rad)
    p = roll_rate_rps - yaw_rate_rps * sth
    q = pitch_rate_rps * cphi + yaw_rate_rps * sphi * cth
    r = -pitch_rate_rps * sphi + yaw_rate_rps * cphi * cth
    return p, q, r
