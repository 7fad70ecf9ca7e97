"""The target's true motion, from a mission's segments (simulation side only).

The controller never reads this: it sees only reported positions, through
:mod:`mavformation.estimation`.
"""
from __future__ import annotations

import numpy as np

from .mission import Target
from .model import advance


def target_truth(target: Target, t_s: np.ndarray):
    """True (x_m, y_m, vx_mps, vy_mps) at times ``t_s``.

    After the last segment the target keeps that segment's motion: a controller that
    starts late against the SITL shim (whose clock starts first) sees no stop that
    the mission does not have. ``simulate`` ends at the mission's duration.
    """
    t_s = np.asarray(t_s, dtype=float)
    x = np.full(t_s.shape, target.start_x_m)
    y = np.full(t_s.shape, target.start_y_m)
    vx, vy = np.zeros(t_s.shape), np.zeros(t_s.shape)
    x0, y0, psi0, t0 = target.start_x_m, target.start_y_m, 0.0, 0.0
    for k, seg in enumerate(target.segments):
        if seg.heading_deg is not None:
            psi0 = np.radians(seg.heading_deg)
        rate = np.radians(seg.turn_rate_dps)
        last = k == len(target.segments) - 1
        inside = (t_s >= t0) & ((t_s < t0 + seg.duration_s) | last)
        tau = t_s[inside] - t0
        # the target's track is the same exact constant-turn arc as a UAV's
        x[inside], y[inside], psi = advance(x0, y0, psi0, seg.speed_mps, rate, tau)
        vx[inside], vy[inside] = seg.speed_mps * np.sin(psi), seg.speed_mps * np.cos(psi)
        x0, y0, psi0 = (float(v) for v in advance(x0, y0, psi0, seg.speed_mps, rate, seg.duration_s))
        t0 += seg.duration_s
    return x, y, vx, vy

