"""Standoff tracking in the target's frame, wind and target motion fed forward (not in the paper).

The paper's (5) assumes still air and V >> Vt. Over ground an aircraft moves at
V e(psi) + w; relative to a target moving at v_t it moves at V e(psi) + d, with the
drift d = w - v_t (../shared/WIND.md). Here the circle is a guidance field *in the
target's frame*: the wanted relative motion has the course

    lambda = alpha + pi/2 + chi,   tan chi = k1 (r - rho) / s_ref             (F1)

(alpha the compass bearing from the target, so alpha + pi/2 is the clockwise tangent;
chi turns it inwards outside the orbit and outwards inside, r' = -k1 (r - rho) near it),
flown at a relative speed s. The air velocity that gives it is a = s n(lambda) - d
(F2): its direction is the heading to hold, its length the airspeed. Where the airspeed
may move inside a band, s is chosen (F3): one rate around the target for the whole team
that every vehicle's band allows, plus the formation's correction; where it may not,
s is what the fixed airspeed leaves, and the spacing ripples at the orbit period.
The yaw rate is the field's own turn along the motion, fed forward, plus a heading loop:

    psi' = [s lambda' (s - d.n) - cw(a, d')] / |a|^2 + k2 wrap(psi_c - psi)    (F4)

All functions take arrays of every agent (a leading seed axis broadcasts); compass
angles, x east, y north, as the rest of the laws.
"""
from __future__ import annotations

import numpy as np

from .geometry import Values, wrap_pi


def field_course_rad(range_m: np.ndarray, bearing_rad: np.ndarray, orbit_m: Values, k1: float,
                     speed_ref_mps: Values) -> tuple[np.ndarray, np.ndarray]:
    """(F1): (lambda, chi), the compass course of the wanted motion relative to the target."""
    chi = np.arctan(k1 * (range_m - orbit_m) / speed_ref_mps)
    return bearing_rad + np.pi / 2 + chi, chi


def reach_m(range_m: np.ndarray, chi_rad: np.ndarray, orbit_m: Values) -> np.ndarray:
    """(F3a): metres of relative motion along the field per radian around the target, r / cos chi.

    Flying the field at s turns a vehicle around the target at s cos chi / r, so the same rate
    for every vehicle needs s = rate r / cos chi: a vehicle a few metres outside its orbit, or
    turning in towards it, then keeps its place in the ring instead of falling behind (at a
    10 m/s target, 4 m of range error were 5-8 deg of gap ripple with s = rate rho). Bounded
    to [0.8, 1.25] rho: far from the orbit, during the approach, a rate means nothing.
    """
    rho = np.asarray(orbit_m, dtype=float)
    reach: np.ndarray = np.clip(range_m / np.cos(chi_rad), 0.8 * rho, 1.25 * rho)
    return reach


def relative_speed_bounds_mps(course_rad: np.ndarray, drift_e_mps: Values, drift_n_mps: Values,
                              lowest_mps: Values, highest_mps: Values) -> tuple[np.ndarray, np.ndarray]:
    """(F2) solved for s: the relative speeds along ``course_rad`` that airspeeds in
    [lowest, highest] give, |s n - d| = V, s = d.n + sqrt(V^2 - |d x n|^2) (the forward root).

    Where even ``highest`` cannot cross the drift the bounds meet at d.n (the best there is).
    """
    along = drift_e_mps * np.sin(course_rad) + drift_n_mps * np.cos(course_rad)
    across2 = (drift_e_mps * np.cos(course_rad) - drift_n_mps * np.sin(course_rad)) ** 2
    lo = along + np.sqrt(np.maximum(np.square(lowest_mps) - across2, 0.0))
    hi = along + np.sqrt(np.maximum(np.square(highest_mps) - across2, 0.0))
    return lo, hi


def common_rate_margin_rps(drift_mps: float, offsets_rad: np.ndarray, orbit_m: np.ndarray,
                           lowest_mps: np.ndarray, highest_mps: np.ndarray, samples: int = 720) -> float:
    """(F3) up front: the least room, over every bearing of a ring, that the bands leave for one
    rate around the target, min over theta of [min_i s_hi,i / rho_i - max_i s_lo,i / rho_i].

    ``offsets_rad``: each vehicle's place in the ring. Negative: at some bearing no rate is
    inside every band, and the spacing must ripple there, whatever the law does.
    """
    theta = np.linspace(0.0, 2.0 * np.pi, samples, endpoint=False)[:, None] + np.asarray(offsets_rad)
    lo, hi = relative_speed_bounds_mps(theta + np.pi / 2, 0.0, drift_mps, lowest_mps, highest_mps)
    return float(np.min(np.min(hi / orbit_m, axis=1) - np.max(lo / orbit_m, axis=1)))


def bounds_rate_mps2(course_rate_rps: np.ndarray, course_rad: np.ndarray, drift_e_mps: Values,
                     drift_n_mps: Values, lowest_mps: Values, highest_mps: Values) -> tuple[np.ndarray, np.ndarray]:
    """How fast the bounds of :func:`relative_speed_bounds_mps` move as the course turns:
    d/dt [d.n + sqrt(V^2 - (d.n_perp)^2)] = lambda' (d.n_perp) (1 + d.n / sqrt(...)), steady drift."""
    along = drift_e_mps * np.sin(course_rad) + drift_n_mps * np.cos(course_rad)
    across = drift_e_mps * np.cos(course_rad) - drift_n_mps * np.sin(course_rad)
    root_lo = np.sqrt(np.maximum(np.square(lowest_mps) - across * across, 1e-6))
    root_hi = np.sqrt(np.maximum(np.square(highest_mps) - across * across, 1e-6))
    return course_rate_rps * across * (1.0 + along / root_lo), course_rate_rps * across * (1.0 + along / root_hi)


def turnable_speed_mps(turn_accel_mps2: Values, orbit_m: Values, margin: float) -> np.ndarray:
    """(F3b): the fastest relative speed s whose orbit the roll limit still turns, margin sqrt(a rho).

    Flying the field at s about the target, the bank asked is s^2 / (g rho) whatever the drift:
    where the air velocity is longest (into the drift) the yaw rate the circle asks is shortest,
    |a| psi' = s^2 (s - d.n) / (rho |a|) <= s^2 / rho. So the phase term may speed a vehicle up
    only to what its roll limit turns on the orbit: beyond it the vehicle leaves the orbit (three
    ArduPlane SITL, still air, band [13, 31]: vehicles on 29 m/s and 45 deg of bank for tens of
    seconds, range errors of 90 m, where 26 m/s was all a 45 deg turn gives on 100 m).
    """
    speed: np.ndarray = margin * np.sqrt(np.asarray(turn_accel_mps2) * np.asarray(orbit_m))
    return speed


def team_rate_rps(nominal_rps: Values, lo_mps: np.ndarray, hi_mps: np.ndarray, per_rad_m: Values,
                  active: np.ndarray, lo_rate: np.ndarray, hi_rate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F3): (rate, its rate of change): one rate around the target that every active vehicle's
    band allows, the nominal V/rho of (10) clipped into the intersection of [s_lo, s_hi] / (F3a)
    (``per_rad_m``, :func:`reach_m`);
    where that is empty (a fixed airspeed, or a drift too strong for the band), its middle.
    Per seed: (..., 1). The change is the binding bound's (``lo_rate``, ``hi_rate``: theirs)."""
    lo_all = np.where(active, lo_mps / per_rad_m, -np.inf)
    hi_all = np.where(active, hi_mps / per_rad_m, np.inf)
    k_lo = np.argmax(lo_all, axis=-1)[..., None]
    k_hi = np.argmin(hi_all, axis=-1)[..., None]
    lo = np.take_along_axis(lo_all, k_lo, axis=-1)
    hi = np.take_along_axis(hi_all, k_hi, axis=-1)
    per = np.broadcast_to(np.asarray(per_rad_m, dtype=float), np.shape(lo_mps))
    lo_dot = np.take_along_axis(np.broadcast_to(lo_rate, np.shape(lo_mps)) / per, k_lo, axis=-1)
    hi_dot = np.take_along_axis(np.broadcast_to(hi_rate, np.shape(lo_mps)) / per, k_hi, axis=-1)
    nominal = np.broadcast_to(np.asarray(nominal_rps, dtype=float), np.shape(lo_mps))
    nominal = np.where(active, nominal, np.nan)
    nominal = np.nanmean(nominal, axis=-1, keepdims=True) if np.any(active) else np.zeros_like(lo)
    feasible = lo <= hi
    rate: np.ndarray = np.where(feasible, np.clip(nominal, lo, hi), 0.5 * (lo + hi))
    rate_dot: np.ndarray = np.where(feasible, np.where(nominal < lo, lo_dot, np.where(nominal > hi, hi_dot, 0.0)),
                                    0.5 * (lo_dot + hi_dot))
    return rate, rate_dot


def standoff_rps(x_m: np.ndarray, y_m: np.ndarray, heading_rad: np.ndarray, airspeed_mps: Values,
                 target_x_m: Values, target_y_m: Values, target_vx_mps: Values, target_vy_mps: Values,
                 target_ax_mps2: Values, target_ay_mps2: Values, wind_e_mps: Values, wind_n_mps: Values,
                 orbit_m: Values, rate_rps: Values, lowest_mps: Values, highest_mps: Values,
                 formation_rps: np.ndarray, phase_gain: float, airspeed_lead_s: float,
                 k1: float, k2: float, active: np.ndarray, turnable_mps: Values = np.inf,
                 phase_trim_rps: Values = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(F1)-(F4): (yaw rate u_t, airspeed command, the airspeed wanted now and its rate, all true)
    for every agent; the command is the wanted airspeed led, clip(V + tau V', lowest, highest).

    ``airspeed_mps`` is each vehicle's true airspeed now; ``rate_rps`` its nominal V/rho (10);
    ``formation_rps`` the formation term u_c, which moves the vehicle's rate around the target
    by ``phase_gain`` u_c inside its band; ``airspeed_lead_s`` leads the airspeed command by the
    autopilot's response time (V + tau V'); ``turnable_mps`` caps the relative speed by what the
    roll limit turns on the orbit (:func:`turnable_speed_mps`; never under the band's slowest);
    ``phase_trim_rps`` the formation term's integral, added to u_c on the airspeed's side only.
    """
    dx, dy = x_m - target_x_m, y_m - target_y_m
    r = np.maximum(np.hypot(dx, dy), 1e-6)
    alpha = np.arctan2(dx, dy)
    de, dn = wind_e_mps - target_vx_mps, wind_n_mps - target_vy_mps  # the drift d = w - v_t
    s_ref = np.asarray(rate_rps) * orbit_m
    course, chi = field_course_rad(r, alpha, orbit_m, k1, s_ref)
    # (F4) the field's turn along the motion as flown now (relative velocity V e(psi) + d)
    ve, vn = airspeed_mps * np.sin(heading_rad) + de, airspeed_mps * np.cos(heading_rad) + dn
    r_dot = (ve * dx + vn * dy) / r
    alpha_dot = (ve * dy - vn * dx) / (r * r)
    course_dot = alpha_dot + k1 / s_ref * np.cos(chi) ** 2 * r_dot
    lo, hi = relative_speed_bounds_mps(course, de, dn, lowest_mps, highest_mps)
    lo_dot, hi_dot = bounds_rate_mps2(course_dot, course, de, dn, lowest_mps, highest_mps)
    turned = hi > turnable_mps  # (F3b): where the roll limit, not the band, bounds the speed
    hi = np.where(turned, np.maximum(turnable_mps, lo), hi)
    hi_dot = np.where(turned, 0.0, hi_dot)
    reach = reach_m(r, chi, orbit_m)
    team, team_dot = team_rate_rps(rate_rps, lo, hi, reach, active, lo_dot, hi_dot)
    wanted = (team + phase_gain * (formation_rps + phase_trim_rps)) * reach
    s = np.clip(wanted, lo, hi)
    s_dot = np.where(wanted < lo, lo_dot, np.where(wanted > hi, hi_dot, team_dot * reach))
    ne, nn = np.sin(course), np.cos(course)
    ae, an = s * ne - de, s * nn - dn  # (F2): the air velocity wanted
    speed2 = np.maximum(ae * ae + an * an, 1e-6)
    along = de * ne + dn * nn
    across = de * nn - dn * ne  # d . n_perp, n_perp = (cos lambda, -sin lambda)
    dde, ddn = -np.asarray(target_ax_mps2), -np.asarray(target_ay_mps2)  # d' (steady wind)
    turn = (s * course_dot * (s - along) + s_dot * across - (an * dde - ae * ddn)) / speed2
    heading_c = np.arctan2(ae, an)
    yaw_rate: np.ndarray = turn + k2 * wrap_pi(heading_c - heading_rad)
    # the airspeed's own rate, a . a' / |a| with a' = s' n + s lambda' n_perp - d'
    speed = np.sqrt(speed2)
    speed_dot = (s_dot * (s - along) - s * course_dot * across - (ae * dde + an * ddn)) / speed
    command: np.ndarray = np.clip(speed + airspeed_lead_s * speed_dot, lowest_mps, highest_mps)
    return yaw_rate, command, speed, speed_dot


def relative_course_rad(heading_rad: np.ndarray, airspeed_mps: Values, target_vx_mps: Values,
                        target_vy_mps: Values, wind_e_mps: Values, wind_n_mps: Values) -> np.ndarray:
    """The compass course of the motion relative to the target, V e(psi) + d: in still air around
    a still target the heading itself. The formation's cosine terms read bearings from it."""
    course: np.ndarray = np.arctan2(airspeed_mps * np.sin(heading_rad) + wind_e_mps - target_vx_mps,
                                    airspeed_mps * np.cos(heading_rad) + wind_n_mps - target_vy_mps)
    return course
