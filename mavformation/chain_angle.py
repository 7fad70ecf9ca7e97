"""The separation angle a chain-by-angle link holds: where a seeker flying its orbit sees its
leader at the bearing beta0 (eq. (9)).

Shared by the mission's checks (is a beta0 reachable between two orbits?) and the plan (the
angle a link is judged against); it imports neither.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from .laws.geometry import TWO_PI


@lru_cache(maxsize=4096)
def intended_angle_for_beta0(beta0_rad: float, seeker_orbit_m: float, sought_orbit_m: float) -> float:
    """Separation angle at the target where a tangent-flying seeker sees |beta| = beta0.

    The seeker flies its orbit clockwise, the sought agent is phi ahead on its own
    orbit. cos(beta) has two roots over a turn (the two branches of eq. (9), or a
    radial line and its mirror through the target when beta0 = pi/2); the
    intended one is the smaller.
    """
    if seeker_orbit_m == sought_orbit_m:
        return 2.0 * beta0_rad  # one orbit: the tangent-chord angle, eq. (9)
    phi = np.linspace(0.0, TWO_PI, 7201)
    dx = sought_orbit_m * np.sin(phi)
    dy = sought_orbit_m * np.cos(phi) - seeker_orbit_m
    with np.errstate(invalid="ignore"):
        f = np.where(np.hypot(dx, dy) < 1e-9, np.nan, np.cos(np.arctan2(dy, dx)) - np.cos(beta0_rad))
    a, b = f[:-1], f[1:]
    exact = np.nonzero(a == 0.0)[0]
    crossing = np.nonzero(a * b < 0)[0]  # NaN compares false: the singular point is skipped
    candidates = []
    if len(exact):
        candidates.append(float(phi[exact[0]]))
    if len(crossing):
        k = crossing[0]
        candidates.append(float(phi[k] + (phi[k + 1] - phi[k]) * a[k] / (a[k] - b[k])))
    if not candidates:
        raise ValueError(f"no separation angle gives beta0 = {np.degrees(beta0_rad):.1f} deg")
    return min(candidates)
