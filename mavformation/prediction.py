"""Neighbours through gaps: where a vehicle is believed to be when its reports stop.

The paper (Sec. 7) proposes local estimates when exchanged data is missing. A
report younger than ``ARC_HORIZON_S`` is carried along the arc the vehicle was
flying (the model's exact step). An older one is flown on by the tracking law (5)
about the target as estimated: a vehicle on formation flies (5) plus small
formation terms, so (5) brings it back onto its own orbit about the moving target.
Measured on cyclic-three (docs/radio.md): 10 s after its last report a neighbour
is 2.4 m (mean) from where (5) puts it, 11 m from the end of its arc, 168 m from
its last position. Past ``predict_s`` it is dropped from its seekers' terms.

Under the standoff law (laws/standoff.py) a vehicle circles the target in the target's own frame at
the team's rate, whatever the wind and the target's motion: the older report is flown on so
(:func:`on_the_field`), not by (5), which knows neither (in 8 m/s of wind, 10 s on: 9.8 m off by
(5), docs/radio.md).
Angles in the compass sense (CONVENTIONS.md): x east, y north, heading from north.
"""
from __future__ import annotations

import numpy as np

from .estimation import AgentTargets, Estimate
from .laws.geometry import eta_rad, target_speed_heading
from .laws.tracking import tracking_yaw_rate_rps
from .model import advance
from .plan import Plan

ARC_HORIZON_S = 1.5   # younger than this: along the arc it was flying (the model's exact step)
PREDICT_DT_S = 0.25   # the step a stale neighbour is flown on by (5) with


def seen(plan: Plan, x_m: np.ndarray, y_m: np.ndarray, heading_rad: np.ndarray, speed_mps: np.ndarray,
         yaw_rate_rps: np.ndarray, age_s: np.ndarray, target: Estimate, predict_s: float,
         drift_mps: tuple[float, float] = (0.0, 0.0)) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(x, y, heading, fresh) as a seeker believes them from reports ``age_s`` old.

    Along the arc up to ``ARC_HORIZON_S``; then, if ``predict_s`` > 0, flown on by (5) (by
    :func:`on_the_field` under the standoff law) and fresh up to ``predict_s``; past it (or
    with 0) along the arc, and dropped. ``target``: the estimate now (x_m, y_m, vx_mps, vy_mps);
    ``plan`` gives rho_d, k1, k2. ``drift_mps``: the wind (east, north) carrying the arc, where
    heading and speed are the air's (simulate); 0 where they are the ground's (a report's).
    """
    x, y, psi = advance(x_m, y_m, heading_rad, speed_mps, yaw_rate_rps, age_s, *drift_mps)
    # flown on only while it counts: past predict_s it is dropped, and flying (5) for a vehicle
    # lost minutes ago would cost a step per quarter second of its age, every tick
    old = (age_s > ARC_HORIZON_S) & (age_s <= predict_s)
    if predict_s <= 0 or not old.any():
        return x, y, psi, age_s <= max(predict_s, ARC_HORIZON_S)
    tgt = target.subset(old) if isinstance(target, AgentTargets) else target
    if plan.tracking.law == "standoff":
        ox, oy, opsi = on_the_field(x_m[old], y_m[old], age_s[old], tgt, plan.orbit_m[old],
                                    (plan.airspeed_mps / plan.orbit_m)[old], plan.k1)
    else:
        ox, oy, opsi = by_tracking_law(x_m[old], y_m[old], heading_rad[old], np.broadcast_to(speed_mps, x_m.shape)[old],
                                       age_s[old], tgt, plan.orbit_m[old], plan.k1, plan.k2,
                                       np.broadcast_to(plan.max_yaw_rate_rps, x_m.shape)[old])
    x, y, psi = x.copy(), y.copy(), psi.copy()
    x[old], y[old], psi[old] = ox, oy, opsi
    return x, y, psi, age_s <= predict_s


def by_tracking_law(x_m: np.ndarray, y_m: np.ndarray, heading_rad: np.ndarray, speed_mps: np.ndarray,
                    age_s: np.ndarray, target: Estimate, orbit_m: np.ndarray, k1: float, k2: float,
                    max_rate_rps: np.ndarray, dt_s: float = PREDICT_DT_S
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each agent's last report flown on by the tracking law (5) for ``age_s``, about the target
    as estimated (its estimated velocity taken back over the age, then forward).

    A neighbour on formation flies (5) plus small formation terms: flying (5) for it
    puts it back on its own orbit, at its own speed, however far it was from it.
    """
    vt, psi_t = target_speed_heading(target.vx_mps, target.vy_mps)
    tx, ty = target.x_m - target.vx_mps * age_s, target.y_m - target.vy_mps * age_s
    x, y, psi, left = x_m.copy(), y_m.copy(), heading_rad.copy(), np.asarray(age_s, dtype=float).copy()
    while (left > 1e-9).any():
        h = np.minimum(left, dt_s)
        dx, dy = x - tx, y - ty
        rate = tracking_yaw_rate_rps(np.hypot(dx, dy), eta_rad(psi, np.arctan2(dx, dy)), psi, speed_mps,
                                     orbit_m, vt, psi_t, k1, k2)
        x, y, psi = advance(x, y, psi, speed_mps, np.clip(rate, -max_rate_rps, max_rate_rps), h)
        tx, ty, left = tx + target.vx_mps * h, ty + target.vy_mps * h, left - h
    return x, y, psi


def on_the_field(x_m: np.ndarray, y_m: np.ndarray, age_s: np.ndarray, target: Estimate, orbit_m: np.ndarray,
                 rate_rps: np.ndarray, k1: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each agent's last report flown on by the standoff law's field (F1)-(F3) for ``age_s``: about
    the target as estimated (its velocity taken back over the age), its bearing moved on clockwise
    at ``rate_rps`` (the team's, the nominal V/rho of (10)) and its range closing on the orbit as
    (F1) closes it, r - rho shrinking as exp(-k1 t); the course, the orbit's tangent.

    In the target's frame the law cancels the wind and the target's motion, so neither enters here.
    """
    tx, ty = target.x_m - target.vx_mps * age_s, target.y_m - target.vy_mps * age_s
    dx, dy = x_m - tx, y_m - ty
    bearing = np.arctan2(dx, dy) + rate_rps * age_s
    r = orbit_m + (np.hypot(dx, dy) - orbit_m) * np.exp(-k1 * age_s)
    course = (bearing + np.pi / 2 + np.pi) % (2.0 * np.pi) - np.pi
    return target.x_m + r * np.sin(bearing), target.y_m + r * np.cos(bearing), course
