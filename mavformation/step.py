"""The control step shared by the offline simulator and the MAVLink controller.

``step(plan, snapshot)`` is a plain function: everything it knows arrives in the
snapshot (positions as last reported, their freshness, the target *estimate*),
so the simulator and the controller agree by construction.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .estimation import Estimate
from .laws.avoidance import avoidance_yaw_rate_rps, orbit_avoidance_yaw_rate_rps
from .laws.formation import (all_to_all_rps, cosine_coupling_rps, distance_coupling_rps,
                             phase_coupling_rps, sum_per_agent)
from .laws.safety import safety_filter_rps
from .laws.geometry import eta_rad, relative_bearing_rad, separation_angle_rad, target_speed_heading
from .laws.tracking import tracking_yaw_rate_rps
from .plan import FamilyKind, Plan

DENSE_PAIRS_MAX = 400  # above this many agents, close pairs come from a k-d tree


@dataclass(frozen=True)
class Snapshot:
    """What the controller knows at one tick; arrays are indexed like ``plan.ids``.

    ``fresh`` marks agents whose position may be used by others' formation terms
    (None: all); a stale neighbour drops out of its seekers' terms, tracking goes on.
    ``speed_mps`` is each agent's speed over the ground, the V of the unicycle (1)
    (None: the mission's airspeeds). An aircraft holding its airspeed flies faster over
    the ground as the air thins: ArduPlane at 20 m/s indicated made 21.4 m/s at 700 m,
    and a law told 20 held every orbit 5 m wide.
    """
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    target: Estimate  # one target's estimate, or each agent's own (several targets)
    fresh: np.ndarray | None = None
    speed_mps: np.ndarray | None = None


@dataclass(frozen=True)
class YawRates:
    """Eq. (19): u = u_t + u_c + u_a (+ the safety filter's change), each per agent, rad/s (compass sense)."""
    tracking_rps: np.ndarray
    formation_rps: np.ndarray
    avoidance_rps: np.ndarray
    total_rps: np.ndarray
    range_m: np.ndarray
    bearing_rad: np.ndarray
    safety_rps: np.ndarray | None = None  # the safety filter's change to the sum (None: no filter)


def close_pairs(x_m: np.ndarray, y_m: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Ordered pairs (i, j), i != j, closer than ``radius_m``."""
    n = len(x_m)
    if n <= DENSE_PAIRS_MAX:
        d2 = (x_m[:, None] - x_m[None, :]) ** 2 + (y_m[:, None] - y_m[None, :]) ** 2
        np.fill_diagonal(d2, np.inf)
        i, j = np.nonzero(d2 < radius_m * radius_m)
        return i, j
    from scipy.spatial import cKDTree  # C neighbour search: O(n log n) where dense is O(n^2)
    pairs = cKDTree(np.column_stack((x_m, y_m))).query_pairs(radius_m, output_type="ndarray")
    return np.concatenate((pairs[:, 0], pairs[:, 1])), np.concatenate((pairs[:, 1], pairs[:, 0]))


def step(plan: Plan, snap: Snapshot) -> YawRates:
    """Yaw-rate components for every agent from one snapshot."""
    x, y, psi, tgt = snap.x_m, snap.y_m, snap.heading_rad, snap.target
    n = plan.n
    dx, dy = x - tgt.x_m, y - tgt.y_m
    range_m = np.maximum(np.hypot(dx, dy), 1e-6)
    bearing = np.arctan2(dx, dy)  # compass bearing from the target
    vt, psi_t = target_speed_heading(tgt.vx_mps, tgt.vy_mps)
    speed = plan.airspeed_mps if snap.speed_mps is None else snap.speed_mps
    u_t = tracking_yaw_rate_rps(range_m, eta_rad(psi, bearing), psi, speed,
                                plan.orbit_m, vt, psi_t, plan.k1, plan.k2)

    u_c = np.zeros(n)
    for fam in plan.families:
        i, j = fam.seeker, fam.sought
        if fam.kind == FamilyKind.COSINE or fam.kind == FamilyKind.DISTANCE:
            xj, yj = x[j], y[j]
            if fam.virtual_scale is not None:  # eq. (11): j projected onto i's orbit (about i's target)
                txi, tyi = _at(tgt.x_m, i), _at(tgt.y_m, i)
                xj = txi + fam.virtual_scale * (xj - txi)
                yj = tyi + fam.virtual_scale * (yj - tyi)
            beta = relative_bearing_rad(x[i], y[i], psi[i], xj, yj)
            if fam.kind == FamilyKind.COSINE:
                terms = cosine_coupling_rps(beta, fam.setpoint, fam.gain)
            else:  # (16) regulates the actual distance, bearing to the virtual agent
                terms = distance_coupling_rps(beta, np.hypot(x[j] - x[i], y[j] - y[i]),
                                              fam.setpoint, fam.gain, fam.cv)
        else:
            terms = phase_coupling_rps(separation_angle_rad(bearing[i], bearing[j]), fam.setpoint, fam.gain)
        if snap.fresh is not None:
            terms = np.where(snap.fresh[j], terms, 0.0)
        u_c += sum_per_agent(i, terms, n)

    for grp in plan.all_to_all:
        m = grp.members
        u_c[m] += all_to_all_rps(x[m], y[m], psi[m], plan.orbit_m[m], _at(tgt.x_m, m[0]), _at(tgt.y_m, m[0]), grp.kappa,
                                 grp.virtual, None if snap.fresh is None else snap.fresh[m].astype(float))

    u_a = _avoidance_rps(plan, snap)
    nominal = u_t + u_c + u_a
    if plan.avoidance.filter == "none":
        return YawRates(u_t, u_c, u_a, nominal, range_m, bearing)
    total = _safety_filtered_rps(plan, snap, nominal, speed)
    return YawRates(u_t, u_c, u_a, total, range_m, bearing, total - nominal)


def _at(value: Any, index: Any) -> Any:
    """One target's coordinate for all, or the agents' own at ``index``."""
    return value[index] if isinstance(value, np.ndarray) else value


def _conflicting(plan: Plan, snap: Snapshot, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Of pairs (i, j), those that conflict: j's position fresh, both in one altitude band."""
    if snap.fresh is not None and len(i):
        keep = snap.fresh[j]
        i, j = i[keep], j[keep]
    if plan.avoidance.vertical_separation_m is not None and len(i):
        keep = plan.band[i] == plan.band[j]
        i, j = i[keep], j[keep]
    return i, j


def _avoidance_rps(plan: Plan, snap: Snapshot) -> np.ndarray:
    """Eq. (18) (or its along-track variant) over the conflicting pairs closer than detect_m."""
    av, x, y = plan.avoidance, snap.x_m, snap.y_m
    if not av.enabled:
        return np.zeros(plan.n)
    i, j = _conflicting(plan, snap, *close_pairs(x, y, av.detect_m))
    beta = relative_bearing_rad(x[i], y[i], snap.heading_rad[i], x[j], y[j])
    law = avoidance_yaw_rate_rps if av.variant == "paper" else orbit_avoidance_yaw_rate_rps
    return law(i, beta, np.hypot(x[j] - x[i], y[j] - y[i]), av.d_min_m, av.gain, av.max_rps, plan.n)


def _safety_filtered_rps(plan: Plan, snap: Snapshot, nominal_rps: np.ndarray, speed_mps: np.ndarray) -> np.ndarray:
    """The sum (19) through the safety filter (laws/safety.py), pairs within filter_radius_m.

    A pair is a row only if both positions are fresh: a stale one is a prediction.
    """
    av = plan.avoidance
    i, j = close_pairs(snap.x_m, snap.y_m, av.filter_radius_m)
    upper = i < j
    i, j = _conflicting(plan, snap, i[upper], j[upper])
    if snap.fresh is not None and len(i):
        keep = snap.fresh[i]
        i, j = i[keep], j[keep]
    return safety_filter_rps(nominal_rps, i, j, snap.x_m, snap.y_m, snap.heading_rad,
                             np.broadcast_to(np.asarray(speed_mps, dtype=float), (plan.n,)),
                             av.d_min_m, av.barrier_rate_ps, plan.max_yaw_rate_rps)
