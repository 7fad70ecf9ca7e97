"""Where the vehicles start: a mission's given poses, or random ones from its spawn section.

Kept apart from :mod:`mavformation.simulate` so that the SITL shim can place its
planes without importing the control stack.
"""
from __future__ import annotations

import numpy as np

from .mission import Mission, MissionError


def initial_poses(mission: Mission, target_x_m: float, target_y_m: float):
    """Start poses: as given, or drawn from the spawn seed for vehicles without one."""
    n = len(mission.vehicles)
    x, y, psi = np.zeros(n), np.zeros(n), np.zeros(n)
    rng = np.random.default_rng(mission.spawn.seed) if mission.spawn else None
    placed: list[int] = []
    for k, v in enumerate(mission.vehicles):
        if v.start is not None:
            x[k], y[k], psi[k] = v.start.x_m, v.start.y_m, np.radians(v.start.heading_deg)
            placed.append(k)
    for k, v in enumerate(mission.vehicles):
        if v.start is not None:
            continue
        sp = mission.spawn
        for _attempt in range(10000):  # rejection sampling keeps the starts apart
            r = np.sqrt(rng.uniform(sp.min_range_m ** 2, sp.max_range_m ** 2))
            a = rng.uniform(0, 2 * np.pi)
            x[k], y[k] = target_x_m + r * np.sin(a), target_y_m + r * np.cos(a)
            if not placed or np.hypot(x[placed] - x[k], y[placed] - y[k]).min() >= sp.min_spacing_m:
                break
        else:
            raise MissionError(mission.source, "spawn", f"cannot place {len(mission.vehicles)} vehicles "
                               f"{sp.min_spacing_m:g} m apart between {sp.min_range_m:g} and "
                               f"{sp.max_range_m:g} m; widen the annulus or lower min_spacing_m")
        psi[k] = rng.uniform(-np.pi, np.pi)
        placed.append(k)
    return x, y, psi
