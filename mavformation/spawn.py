"""Where the vehicles start: a mission's given poses, or random ones from its spawn section.

Kept apart from :mod:`mavformation.simulate` so that the SITL shim can place its
planes without importing the control stack.
"""
from __future__ import annotations

import numpy as np

from .mission import Mission, MissionError, Spawn

MAX_ATTEMPTS = 10000  # draws per vehicle before the annulus is judged too small


def initial_poses(mission: Mission, target_x_m: float | np.ndarray, target_y_m: float | np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Start poses: as given, or drawn from the spawn seed for vehicles without one (about each
    vehicle's own target, given as arrays, with several)."""
    n = len(mission.vehicles)
    x, y, psi = np.zeros(n), np.zeros(n), np.zeros(n)
    placed: list[int] = []
    for k, v in enumerate(mission.vehicles):
        if v.start is not None:
            x[k], y[k], psi[k] = v.start.x_m, v.start.y_m, np.radians(v.start.heading_deg)
            placed.append(k)
    unplaced = [k for k, v in enumerate(mission.vehicles) if v.start is None]
    if not unplaced:
        return x, y, psi
    sp = mission.spawn
    if sp is None:  # the parser refuses this; a mission built in code may not
        raise MissionError(mission.source, "spawn", "missing; vehicles without a start need a spawn section")
    rng = np.random.default_rng(sp.seed)
    for k in unplaced:
        tx, ty = (float(np.broadcast_to(v, (len(mission.vehicles),))[k]) for v in (target_x_m, target_y_m))
        x[k], y[k] = _draw_apart(mission, sp, rng, x[placed], y[placed], tx, ty)
        psi[k] = rng.uniform(-np.pi, np.pi)
        placed.append(k)
    return x, y, psi


def _draw_apart(mission: Mission, sp: Spawn, rng: np.random.Generator, placed_x: np.ndarray,
                placed_y: np.ndarray, target_x_m: float, target_y_m: float) -> tuple[float, float]:
    """A point in the spawn annulus at least ``min_spacing_m`` from every placed one
    (rejection sampling: uniform over the annulus' area)."""
    for _attempt in range(MAX_ATTEMPTS):
        r = np.sqrt(rng.uniform(sp.min_range_m ** 2, sp.max_range_m ** 2))
        a = rng.uniform(0, 2 * np.pi)
        px, py = target_x_m + r * np.sin(a), target_y_m + r * np.cos(a)
        if not len(placed_x) or np.hypot(placed_x - px, placed_y - py).min() >= sp.min_spacing_m:
            return float(px), float(py)
    raise MissionError(mission.source, "spawn", f"cannot place {len(mission.vehicles)} vehicles "
                       f"{sp.min_spacing_m:g} m apart between {sp.min_range_m:g} and "
                       f"{sp.max_range_m:g} m; widen the annulus or lower min_spacing_m")
