"""Collision avoidance: eq. (18), sign corrected for the compass convention."""
from __future__ import annotations

import numpy as np


def avoidance_yaw_rate_rps(seeker_idx, beta_rad, distance_m, d_min_m: float,
                           gain: float, max_rps: float, n_agents: int) -> np.ndarray:
    """Eq. (18): u_a = +K_r sum (d_min / d_ij) sin(beta_ij), saturated to |u_a| <= max.

    The paper prints -K_r, which is right for counter-clockwise headings; with
    compass headings (yaw rate positive to the right) that sign attracts. A
    neighbour on the left (beta > 0) must give a right turn (u > 0): hence +.
    The caller passes only the pairs that are too close.
    """
    terms = gain * (d_min_m / np.maximum(distance_m, 1e-6)) * np.sin(beta_rad)
    total = np.bincount(seeker_idx, weights=terms, minlength=n_agents)
    return np.clip(total, -max_rps, max_rps)
