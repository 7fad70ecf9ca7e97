"""Collision avoidance: eq. (18), sign corrected for the compass convention."""
from __future__ import annotations

import numpy as np


def avoidance_yaw_rate_rps(seeker_idx: np.ndarray, beta_rad: np.ndarray, distance_m: np.ndarray, d_min_m: float,
                           gain: float, max_rps: float, n_agents: int) -> np.ndarray:
    """Eq. (18): u_a = +K_r sum (d_min / d_ij) sin(beta_ij), saturated to |u_a| <= max.

    The paper prints -K_r, which is right for counter-clockwise headings; with
    compass headings (yaw rate positive to the right) that sign attracts. A
    neighbour on the left (beta > 0) must give a right turn (u > 0): hence +.
    The caller passes only the pairs that are too close.
    """
    terms = gain * (d_min_m / np.maximum(distance_m, 1e-6)) * np.sin(beta_rad)
    return _saturated_sum(seeker_idx, terms, max_rps, n_agents)


def orbit_avoidance_yaw_rate_rps(seeker_idx: np.ndarray, beta_rad: np.ndarray, distance_m: np.ndarray, d_min_m: float,
                                 gain: float, max_rps: float, n_agents: int) -> np.ndarray:
    """Not in the paper: eq. (18) plus an along-track part, -K_r (d_min/d) cos(beta).

    On a clockwise orbit every same-orbit neighbour, ahead or behind, lies on the
    right, so (18) turns both agents outward: both slow, and a chain's head, with
    only a neighbour behind it, is caught up. Turning inward speeds an agent up
    on its orbit, so a neighbour ahead (cos beta > 0) should turn it outward and
    one behind inward. The sum is (18) with the bearing rotated by 45 degrees:
    sqrt(2) K_r (d_min/d) sin(beta - pi/4). Saturated like (18).
    """
    terms = gain * (d_min_m / np.maximum(distance_m, 1e-6)) * (np.sin(beta_rad) - np.cos(beta_rad))
    return _saturated_sum(seeker_idx, terms, max_rps, n_agents)


def _saturated_sum(seeker_idx: np.ndarray, terms: np.ndarray, max_rps: float, n_agents: int) -> np.ndarray:
    """Sum each agent's pair terms, then saturate: |u_a| <= max_rps."""
    total = np.bincount(seeker_idx, weights=terms, minlength=n_agents)
    saturated: np.ndarray = np.clip(total, -max_rps, max_rps)
    return saturated
