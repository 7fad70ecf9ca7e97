"""Range tracking of a moving target by yaw rate alone: eqs. (2) and (5)."""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .geometry import Values, wrap_pi


def zeta(airspeed_mps: Values, target_speed_mps: Values, target_heading_rad: Values,
         heading_rad: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (2): zeta1, zeta2 such that range rate = zeta1 sin(eta + zeta2).

    zeta2 uses plain atan (not atan2), as printed. Needs V > Vt (the paper's
    V >> Vt, checked when a mission is read), so that rho_s < 0 and zeta1 < 0.
    """
    dpsi = target_heading_rad - np.asarray(heading_rad)
    rho_s = target_speed_mps * np.cos(dpsi) - airspeed_mps
    rho_c = target_speed_mps * np.sin(dpsi)
    return np.sign(rho_s) * np.hypot(rho_s, rho_c), np.arctan(rho_c / rho_s)


def tracking_yaw_rate_rps(range_m: np.ndarray, eta: np.ndarray, heading_rad: np.ndarray,
                          airspeed_mps: Values, orbit_m: Values,
                          target_speed_mps: Values, target_heading_rad: Values,
                          k1: float, k2: float) -> np.ndarray:
    """Eq. (5): yaw rate that drives the 2D range to ``orbit_m`` (rho_d).

    ``target_speed_mps`` and ``target_heading_rad`` are estimates, never truth (one per
    seed, as (S, 1) columns, in a batched run).
    The asin argument is clipped to [-1, 1]: far from the orbit the law saturates
    into flying straight at (or away from) the orbit.
    """
    zeta1, zeta2 = zeta(airspeed_mps, target_speed_mps, target_heading_rad, heading_rad)
    arg = np.minimum(np.maximum(k1 * (range_m - orbit_m) / -zeta1, -1.0), 1.0)
    eta_d = np.arcsin(arg) - zeta2
    rel = (target_heading_rad - heading_rad) + eta
    feedforward = (airspeed_mps * np.cos(eta) - target_speed_mps * np.cos(rel)) / range_m
    rate: np.ndarray = feedforward - k2 * wrap_pi(eta - eta_d)
    return rate
