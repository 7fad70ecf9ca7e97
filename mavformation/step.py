"""The control step shared by the offline simulator and the MAVLink controller.

``step(plan, snapshot)`` is a plain function: everything it knows arrives in the
snapshot (positions as last reported, their freshness, the target *estimate*),
so the simulator and the controller agree by construction.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .estimation import AgentTargets, Estimate, SeedEstimates
from .laws.avoidance import avoidance_yaw_rate_rps, orbit_avoidance_yaw_rate_rps
from .laws.formation import (all_to_all_rps, cosine_coupling_rps, distance_coupling_rps,
                             phase_coupling_rps, sum_per_agent)
from .laws.safety import safety_filter_rps
from .laws.geometry import at, eta_rad, relative_bearing_rad, separation_angle_rad, target_speed_heading
from .laws.standoff import relative_course_rad, standoff_rps, turnable_speed_mps
from .laws.tracking import tracking_yaw_rate_rps
from .pairs import in_dense_order
from .plan import FamilyKind, LinkFamily, Plan

# above this many agents, close pairs come from a k-d tree: 350 us dense at 250 agents, 111 us so
# (2.6 ms and 150 us at 400); 63 and 71 us at 100. A flight this big has scipy imported before
# its first tick (report.warm_up, from SEPARATION_TREE_FROM vehicles)
DENSE_PAIRS_MAX = 120
# (F3b) the share of the roll limit's turnable speed the standoff law may fly on the orbit: 0.9 of
# the speed is 0.81 of the bank's lateral acceleration, the rest left to the heading loop
TURNABLE_MARGIN = 0.9


@dataclass(frozen=True)
class Snapshot:
    """What the controller knows at one tick; arrays are indexed like ``plan.ids``
    (with a leading seed axis, (S, n), in a batched run: see :func:`step`).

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
    target: Estimate | SeedEstimates  # one target's estimate, each agent's own (several), or one per seed
    fresh: np.ndarray | None = None
    speed_mps: np.ndarray | None = None
    # the standoff law's inputs (laws/standoff.py): each vehicle's true airspeed now (None: the
    # mission's) and the wind as estimated, east/north m/s (the air moving to)
    airspeed_mps: np.ndarray | None = None
    wind_e_mps: float | np.ndarray = 0.0
    wind_n_mps: float | np.ndarray = 0.0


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
    airspeed_cmd_mps: np.ndarray | None = None  # the standoff law's airspeed, true (None: the paper's, held)
    # the command's parts: the airspeed wanted now and its rate (true), before the lead
    airspeed_wanted_mps: np.ndarray | None = None
    airspeed_rate_mps2: np.ndarray | None = None


def close_pairs(x_m: np.ndarray, y_m: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Ordered pairs (i, j), i != j, closer than ``radius_m``.

    Of (S, n) positions (a batched run), pairs within each seed, as indices into the
    raveled arrays (seed s's agent i is s n + i), seed by seed in the single run's order.
    """
    if x_m.ndim == 2:
        return _close_pairs_per_seed(x_m, y_m, radius_m)
    n = len(x_m)
    # the tree refuses NaN and infinities (ValueError); the dense test keeps such a vehicle in no pair
    if n <= DENSE_PAIRS_MAX or not (np.isfinite(x_m).all() and np.isfinite(y_m).all()):
        d2 = (x_m[:, None] - x_m[None, :]) ** 2 + (y_m[:, None] - y_m[None, :]) ** 2
        np.fill_diagonal(d2, np.inf)
        i, j = np.nonzero(d2 < radius_m * radius_m)
        return i, j
    from scipy.spatial import cKDTree  # C neighbour search: O(n log n) where dense is O(n^2)
    # the tree's candidates a hair wider than asked (it keeps d <= r by arithmetic of its own), then
    # the dense test itself, in its order: the same pairs, summed in the same order, at any size
    found = cKDTree(np.column_stack((x_m, y_m))).query_pairs(radius_m * (1 + 1e-9), output_type="ndarray")
    i, j = found[:, 0], found[:, 1]
    close = (x_m[i] - x_m[j]) ** 2 + (y_m[i] - y_m[j]) ** 2 < radius_m * radius_m
    return in_dense_order(i[close], j[close], n, upper=False)


def _close_pairs_per_seed(x_m: np.ndarray, y_m: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    seeds, n = x_m.shape
    if n <= DENSE_PAIRS_MAX:
        d2 = (x_m[:, :, None] - x_m[:, None, :]) ** 2 + (y_m[:, :, None] - y_m[:, None, :]) ** 2
        d2[:, np.arange(n), np.arange(n)] = np.inf
        s, i, j = np.nonzero(d2 < radius_m * radius_m)
        return s * n + i, s * n + j
    each = [close_pairs(x_m[s], y_m[s], radius_m) for s in range(seeds)]
    return (np.concatenate([i + s * n for s, (i, _) in enumerate(each)]),
            np.concatenate([j + s * n for s, (_, j) in enumerate(each)]))


def step(plan: Plan, snap: Snapshot, formation_on: np.ndarray | None = None) -> YawRates:
    """Yaw-rate components for every agent from one snapshot.

    Batched (many seeds at once): the snapshot's arrays are (S, n), its target (S, 1)
    columns, the plan's link indices shared (L,) or per seed (S, L), flat (see
    :func:`mavformation.batch.stack_plans`); ``formation_on`` (S,) says which seeds fly
    their formation links yet (False: not yet engaged, as the single run's ``before`` plan).
    """
    x, y, psi, tgt = snap.x_m, snap.y_m, snap.heading_rad, snap.target
    dx, dy = x - tgt.x_m, y - tgt.y_m
    range_m = np.maximum(np.hypot(dx, dy), 1e-6)
    bearing = np.arctan2(dx, dy)  # compass bearing from the target
    speed = plan.airspeed_mps if snap.speed_mps is None else snap.speed_mps
    airspeed_cmd = wanted = wanted_rate = None
    if plan.tracking.law == "standoff":
        u_t, u_c, airspeed_cmd, wanted, wanted_rate = _standoff(plan, snap, bearing, range_m, formation_on)
    else:
        vt, psi_t = target_speed_heading(tgt.vx_mps, tgt.vy_mps)
        u_t = tracking_yaw_rate_rps(range_m, eta_rad(psi, bearing), psi, speed,
                                    plan.orbit_m, vt, psi_t, plan.k1, plan.k2)
        u_c = _formation_on(_formation_rps(plan, snap, bearing), formation_on)
    u_a = _avoidance_rps(plan, snap)
    nominal = u_t + u_c + u_a
    if plan.avoidance.filter == "none":
        return YawRates(u_t, u_c, u_a, nominal, range_m, bearing, None, airspeed_cmd, wanted, wanted_rate)
    total = _safety_filtered_rps(plan, snap, nominal, speed)
    return YawRates(u_t, u_c, u_a, total, range_m, bearing, total - nominal, airspeed_cmd, wanted, wanted_rate)


def _formation_on(u_c: np.ndarray, formation_on: np.ndarray | None) -> np.ndarray:
    """u_c where the formation flies (batched: per seed); exactly the zeros of a plan without links elsewhere."""
    return u_c if formation_on is None else np.where(formation_on[:, None], u_c, 0.0)


def _standoff(plan: Plan, snap: Snapshot, bearing: np.ndarray, range_m: np.ndarray,
              formation_on: np.ndarray | None) -> tuple[np.ndarray, ...]:
    """(u_t, u_c, airspeed command, airspeed wanted, its rate) of the standoff law (laws/standoff.py).

    The formation's cosine terms read bearings from the course relative to the target, not
    the heading: in a drift the nose points off the motion by up to asin(|d|/V), and the
    paper's relative bearing (12) would see that crab as a spacing error. And they see each
    virtual agent at the seeker's own range (:func:`_seen_at_range`), not on its orbit.
    """
    tgt = snap.target
    airspeed = plan.airspeed_mps if snap.airspeed_mps is None else snap.airspeed_mps
    course = relative_course_rad(snap.heading_rad, airspeed, tgt.vx_mps, tgt.vy_mps, snap.wind_e_mps,
                                 snap.wind_n_mps)
    u_c = _formation_on(_formation_rps(plan, replace(snap, heading_rad=course), bearing, range_m), formation_on)
    lo, hi = plan.airspeed_band_mps
    tr = plan.tracking
    u_t, command, wanted, wanted_rate = standoff_rps(
        snap.x_m, snap.y_m, snap.heading_rad, airspeed, tgt.x_m, tgt.y_m, tgt.vx_mps, tgt.vy_mps,
        getattr(tgt, "ax_mps2", 0.0), getattr(tgt, "ay_mps2", 0.0), snap.wind_e_mps, snap.wind_n_mps, plan.orbit_m,
        plan.airspeed_mps / plan.orbit_m, lo, hi, u_c, tr.phase_gain, tr.airspeed_tau_s, plan.k1, plan.k2,
        np.broadcast_to(plan.active, snap.x_m.shape), turnable_speed_mps(plan.turn_accel_mps2, plan.orbit_m, TURNABLE_MARGIN),
        0.0 if plan.phase_trim_rps is None else plan.phase_trim_rps)
    return u_t, u_c, command, wanted, wanted_rate


def _formation_rps(plan: Plan, snap: Snapshot, bearing: np.ndarray,
                   seen_at_range_m: np.ndarray | None = None) -> np.ndarray:
    """u_c: every link family's terms summed per seeker, then the dense all-to-all groups.

    ``seen_at_range_m`` (the standoff law's): every agent's range; each virtual agent is seen at
    its seeker's (:func:`_seen_at_range`). None: as the paper's (11)-(12) see them."""
    x, y, psi, tgt = snap.x_m, snap.y_m, snap.heading_rad, snap.target
    u_c = np.zeros(x.shape)
    for fam in plan.families:
        u_c += sum_per_agent(fam.seeker, _family_terms(fam, snap, bearing, seen_at_range_m), plan.n)
    for grp in plan.all_to_all:
        m = grp.members
        orbit = plan.orbit_m[m] if m.ndim == 1 else at(np.broadcast_to(plan.orbit_m, x.shape), m)
        tx, ty = _target_at(tgt, m[0])  # one layer, one target
        terms = all_to_all_rps(at(x, m), at(y, m), at(psi, m), orbit, tx, ty, grp.kappa,
                               grp.virtual, None if snap.fresh is None else at(snap.fresh, m).astype(float),
                               at_own_range=seen_at_range_m is not None and grp.virtual)
        if m.ndim == 1:
            u_c[..., m] += terms
        else:  # members per seed, flat: each seed's row at its own members
            u_c.reshape(-1)[m] += terms
    return u_c


def _family_terms(fam: LinkFamily, snap: Snapshot, bearing: np.ndarray,
                  seen_at_range_m: np.ndarray | None = None) -> np.ndarray:
    """One family's per-link terms; a stale sought agent's are 0. ``seen_at_range_m``: the
    cosine terms see each virtual agent at its seeker's range (:func:`_seen_at_range`)."""
    x, y, psi = snap.x_m, snap.y_m, snap.heading_rad
    i, j = fam.seeker, fam.sought
    if fam.kind == FamilyKind.COSINE or fam.kind == FamilyKind.DISTANCE:
        xi, yi, xj, yj = at(x, i), at(y, i), at(x, j), at(y, j)
        sx, sy = _sought_as_seen(fam, snap.target, xj, yj)
        if seen_at_range_m is not None and fam.kind == FamilyKind.COSINE and fam.virtual_scale is not None:
            sx, sy = _seen_at_range(snap.target, fam.seeker, sx, sy, at(seen_at_range_m, i))
        beta = relative_bearing_rad(xi, yi, at(psi, i), sx, sy)
        if fam.kind == FamilyKind.COSINE:
            terms = cosine_coupling_rps(beta, fam.setpoint, fam.gain)
        else:  # (16) regulates the actual distance, bearing to the virtual agent
            terms = distance_coupling_rps(beta, np.hypot(xj - xi, yj - yi), fam.setpoint, fam.gain, fam.cv)
    else:
        terms = phase_coupling_rps(separation_angle_rad(at(bearing, i), at(bearing, j)), fam.setpoint, fam.gain)
    if snap.fresh is not None:
        terms = np.where(at(snap.fresh, j), terms, 0.0)
    return terms


def _sought_as_seen(fam: LinkFamily, tgt: Estimate | SeedEstimates, xj: np.ndarray,
                    yj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the seekers steer on: eq. (11), j projected onto i's orbit (about i's own target),
    where the plan has virtual links.

    A NaN scale is a seed whose own plan had no virtual link (stacked beside seeds that
    have some): its sought agents are taken as they are, as its single run takes them.
    """
    scale = fam.virtual_scale
    if scale is None:
        return xj, yj
    tx, ty = _target_at(tgt, fam.seeker)
    px, py = tx + scale * (xj - tx), ty + scale * (yj - ty)
    unscaled = np.isnan(scale)
    if unscaled.any():
        px, py = np.where(unscaled, xj, px), np.where(unscaled, yj, py)
    return px, py


def _seen_at_range(tgt: Estimate | SeedEstimates, seeker: np.ndarray, sx_m: np.ndarray, sy_m: np.ndarray,
                   range_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sought point moved along its bearing from the seeker's target to the seeker's own range.

    The cosine terms' equilibria are angles at the target only for agents on one circle: seen
    from a seeker 2.4 m inside its orbit, a virtual agent 38.9 deg ahead on the orbit sits at the
    relative bearing of one 42.5 deg ahead, and the chain settles there (four ArduPlane SITL,
    fig6-two-orbits-arduplane, 2026-12-24: links 40.6, 41.3, 42.5 deg, the vehicles 0.3-2.4 m
    inside). On the seeker's own circle the bearing is half the angle at the target, whatever
    its range. Virtual agents only: seen so, a ring's actual neighbours around a 10 m/s car missed
    the car's bars offline (tests/test_target_flights.py), where the chord's own geometry helps.
    """
    tx, ty = _target_at(tgt, seeker)
    dx, dy = sx_m - tx, sy_m - ty
    scale = range_m / np.maximum(np.hypot(dx, dy), 1e-9)
    return tx + scale * dx, ty + scale * dy


def _target_at(tgt: Estimate | SeedEstimates, index: Any) -> tuple[Any, Any]:
    """The target's position as agents ``index`` see it: their own with several targets, else the one."""
    if isinstance(tgt, AgentTargets):
        return tgt.x_m[index], tgt.y_m[index]
    return tgt.x_m, tgt.y_m


def _conflicting(plan: Plan, snap: Snapshot, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Of pairs (i, j), those that conflict: j's position fresh, both in one altitude band.

    Indices into the raveled arrays (batched: seed s's agent k is s n + k).
    """
    if snap.fresh is not None and len(i):
        keep = snap.fresh.ravel()[j]
        i, j = i[keep], j[keep]
    if plan.avoidance.vertical_separation_m is not None and len(i):
        band = np.broadcast_to(plan.band, snap.x_m.shape).ravel()
        keep = band[i] == band[j]
        i, j = i[keep], j[keep]
    return i, j


def _avoidance_rps(plan: Plan, snap: Snapshot) -> np.ndarray:
    """Eq. (18) (or its along-track variant) over the conflicting pairs closer than detect_m.

    Batched, the seeds' agents are raveled into one list: pairs never cross seeds.
    """
    av = plan.avoidance
    if not av.enabled:
        return np.zeros(snap.x_m.shape)
    x, y, psi = snap.x_m.ravel(), snap.y_m.ravel(), snap.heading_rad.ravel()
    i, j = _conflicting(plan, snap, *close_pairs(snap.x_m, snap.y_m, av.detect_m))
    beta = relative_bearing_rad(x[i], y[i], psi[i], x[j], y[j])
    law = avoidance_yaw_rate_rps if av.variant == "paper" else orbit_avoidance_yaw_rate_rps
    u_a = law(i, beta, np.hypot(x[j] - x[i], y[j] - y[i]), av.d_min_m, av.gain, av.max_rps, x.size)
    shaped: np.ndarray = u_a.reshape(snap.x_m.shape)
    return shaped


def _safety_filtered_rps(plan: Plan, snap: Snapshot, nominal_rps: np.ndarray, speed_mps: np.ndarray) -> np.ndarray:
    """The sum (19) through the safety filter (laws/safety.py), pairs within filter_radius_m.

    A pair is a row only if both positions are fresh: a stale one is a prediction.
    """
    av = plan.avoidance
    i, j = close_pairs(snap.x_m, snap.y_m, av.filter_radius_m)
    upper = i < j
    i, j = _conflicting(plan, snap, i[upper], j[upper])
    if snap.fresh is not None and len(i):
        keep = snap.fresh.ravel()[i]
        i, j = i[keep], j[keep]
    speed = np.broadcast_to(np.asarray(speed_mps, dtype=float), snap.x_m.shape)
    if snap.x_m.ndim == 1:
        return safety_filter_rps(nominal_rps, i, j, snap.x_m, snap.y_m, snap.heading_rad, speed,
                                 av.d_min_m, av.barrier_rate_ps, plan.max_yaw_rate_rps)
    return _safety_filtered_per_seed(plan, snap, nominal_rps, speed, i, j)


def _safety_filtered_per_seed(plan: Plan, snap: Snapshot, nominal_rps: np.ndarray, speed_mps: np.ndarray,
                              i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Batched: the filter seed by seed, on the seeds with rows. Hildreth sweeps until every
    row of its problem holds, so one seed's rows must not wait on another's."""
    av, n = plan.avoidance, snap.x_m.shape[1]
    total: np.ndarray = nominal_rps.copy()  # a seed without rows: the sum as it is, as the single run returns it
    seed_of = i // n
    for s in np.unique(seed_of).tolist():
        rows = seed_of == s
        total[s] = safety_filter_rps(nominal_rps[s], i[rows] - s * n, j[rows] - s * n, snap.x_m[s], snap.y_m[s],
                                     snap.heading_rad[s], speed_mps[s], av.d_min_m, av.barrier_rate_ps,
                                     plan.max_yaw_rate_rps)
    return total
