"""Summed yaw rate -> an autopilot's attitude setpoint, for every vehicle at once.

The ``attitude`` profile (SET_ATTITUDE_TARGET on ArduPlane in GUIDED):
- bank phi = atan(V r / g), clipped to the roll limit read from the vehicle;
- an inner loop that integrates the gap between the yaw rate a vehicle should
  show by now (the command through the vehicle's roll time constant) and the
  measured one, since real autopilots do not turn at exactly the rate asked;
  comparing against the lagged command keeps the lag itself out of the integral,
  which would otherwise wind up on every quick reversal (avoidance manoeuvres);
- pitch and thrust that hold the mission altitude and airspeed, because ArduPlane
  always obeys the quaternion's pitch and needs thrust to keep its speed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import G_MPS2

INNER_KI = 0.5            # 1/s: how fast the yaw-rate gap is integrated
INNER_LIMIT_RPS = 0.5     # the most the inner loop may add (ArduPlane turns ~0.7 of what it is asked)
ALT_KP = 0.01             # rad of pitch per metre of altitude error
SPEED_KP, SPEED_KI = 0.08, 0.02   # throttle per m/s of airspeed error (and per m/s s)
# the standoff law moves the airspeed target by +-8 m/s an orbit: at 0.08 the thrust loop lagged it
# by 1.4 m/s rms over the shim (live gaps 12-15 deg off); at 0.3 by 0.44 m/s (gaps 4 deg), but on
# ArduPlane SITL 0.3 cycled between idle and full every 3 s in still air (airspeed +-3 m/s; a chain
# held 5 deg short); 0.2 does not (0.14 m/s rms) and holds an 8 m/s wind about as well
SPEED_KP_MOVING = 0.2


@dataclass
class AttitudeLoops:
    """State of the setpoint loops, one entry per vehicle.

    ``response_tau_s`` is how fast a vehicle's yaw rate follows a command (ArduPlane's
    RLL2SRV_TCONST plus telemetry latency on the attitude path; far longer on the
    heading path); ``reference_rps`` is the command run through that lag.
    """
    yaw_rate_i: np.ndarray
    speed_i: np.ndarray
    reference_rps: np.ndarray
    response_tau_s: np.ndarray

    @classmethod
    def zeros(cls, n: int, response_tau_s: float | np.ndarray = 0.5) -> "AttitudeLoops":
        return cls(np.zeros(n), np.zeros(n), np.zeros(n), np.broadcast_to(np.asarray(response_tau_s, float), (n,)).copy())


def inner_loop(yaw_rate_rps: np.ndarray, measured_yaw_rate_rps: np.ndarray, loops: AttitudeLoops,
               dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The yaw rate to ask for: the wanted one plus the integrated gap between what the
    vehicle should turn at by now and what it does. Updates ``loops``; returns (rate, gap)."""
    lag = 1.0 - np.exp(-dt_s / np.maximum(loops.response_tau_s, 1e-3))
    loops.reference_rps = loops.reference_rps + (yaw_rate_rps - loops.reference_rps) * lag
    gap = np.where(np.isfinite(measured_yaw_rate_rps), loops.reference_rps - measured_yaw_rate_rps, 0.0)
    loops.yaw_rate_i = np.clip(loops.yaw_rate_i + INNER_KI * gap * dt_s, -INNER_LIMIT_RPS, INNER_LIMIT_RPS)
    return yaw_rate_rps + loops.yaw_rate_i, gap


def heading_setpoints(yaw_rate_rps: np.ndarray, measured_yaw_rate_rps: np.ndarray, airspeed_mps: np.ndarray,
                      course_rad: np.ndarray, loops: "AttitudeLoops", dt_s: float, lead_rad: float = np.pi / 2,
                      turn_efficiency: float | np.ndarray = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The ``heading`` profile (MAV_CMD_GUIDED_CHANGE_HEADING): target and lateral-acceleration limit.

    The target heading is ``lead_rad`` ahead in the direction of the turn, so the
    autopilot turns at its limit, and the limit V r / efficiency sets the turn rate
    (the autopilot banks to atan(limit / g); the airframe turns at ``turn_efficiency``
    of the coordinated rate; it holds altitude and airspeed itself). Returns
    (heading_deg in [0, 360), lateral_accel_mps2).
    """
    r, _ = inner_loop(yaw_rate_rps, measured_yaw_rate_rps, loops, dt_s)
    target = np.degrees(course_rad + np.sign(r) * lead_rad) % 360.0
    accel = np.maximum(airspeed_mps * np.abs(r) / turn_efficiency, 0.05)  # the command needs a positive limit
    return target, accel


def attitude_setpoints(yaw_rate_rps: np.ndarray, measured_yaw_rate_rps: np.ndarray, airspeed_mps: np.ndarray,
                       airspeed_target_mps: np.ndarray, alt_m: np.ndarray, alt_target_m: np.ndarray,
                       roll_limit_rad: np.ndarray, pitch_limits_rad: tuple[np.ndarray, np.ndarray],
                       trim_throttle: np.ndarray, loops: AttitudeLoops, dt_s: float,
                       turn_efficiency: float | np.ndarray = 1.0, trim_airspeed_mps: np.ndarray | None = None,
                       speed_kp: float = SPEED_KP) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Bank, pitch, thrust and a saturation flag for every vehicle; updates ``loops``.

    Bank phi = atan(V r / (g e)): an airframe that turns at e of the coordinated rate
    (``turn_efficiency``) needs that much more bank for the same rate. The thrust's feed-forward
    is the trim throttle times (airspeed asked / ``trim_airspeed_mps``)^2, the airspeed the trim
    throttle holds level (AIRSPEED_CRUISE, FW_AIRSPD_TRIM; None: the airspeed asked): drag grows
    about as its square; ``speed_kp`` the thrust loop's gain."""
    r, gap = inner_loop(yaw_rate_rps, measured_yaw_rate_rps, loops, dt_s)
    bank = np.arctan(airspeed_mps * r / (G_MPS2 * turn_efficiency))
    saturated = np.abs(bank) > roll_limit_rad
    bank = np.clip(bank, -roll_limit_rad, roll_limit_rad)
    if saturated.any():  # no wind-up while the roll limit holds the turn
        loops.yaw_rate_i = np.where(saturated, loops.yaw_rate_i - INNER_KI * gap * dt_s, loops.yaw_rate_i)
    pitch = np.clip(ALT_KP * (alt_target_m - alt_m), pitch_limits_rad[0], pitch_limits_rad[1])
    speed_err = airspeed_target_mps - airspeed_mps
    # ArduPlane SITL's plane holds the same airspeed at a fixed throttle level and in 30 deg of
    # bank, and its trim throttle holds AIRSPEED_CRUISE (22 m/s), not the mission's airspeed
    # (docs/shim.md): a feed-forward that grew with the load factor and scaled from the mission's
    # airspeed asked 30 % too much thrust at the band's top and too much at its bottom. What a
    # turn does cost on another airframe is the integral's: it may take the whole throttle range
    # and stops only where the throttle itself is at a stop.
    feedforward = trim_throttle * np.ones_like(bank)
    if trim_airspeed_mps is not None:
        feedforward = feedforward * np.square(airspeed_target_mps / trim_airspeed_mps)
    fixed = feedforward + speed_kp * speed_err
    speed_i = np.clip(loops.speed_i + SPEED_KI * speed_err * dt_s, -1.0, 1.0)
    raw = fixed + speed_i
    winding = ((raw > 1.0) & (speed_err > 0)) | ((raw < 0.0) & (speed_err < 0))
    loops.speed_i = np.where(winding, loops.speed_i, speed_i)
    thrust = np.clip(fixed + loops.speed_i, 0.0, 1.0)
    return bank, pitch, thrust, saturated
