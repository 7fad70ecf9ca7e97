"""Kinematic fixed-wing model: constant airspeed, yaw rate bounded by the roll limit.

One model for the offline simulator and the SITL shim. A step at constant yaw
rate is integrated exactly (an arc, not an Euler segment): Euler at 100 Hz
leaves a 0.6 m range error on the paper's 15 m orbits that is the integrator's.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .laws.geometry import Values, wrap_pi

G_MPS2 = 9.80665


def max_yaw_rate_rps(airspeed_mps: ArrayLike, roll_limit_rad: ArrayLike) -> np.ndarray:
    """Yaw rate of a coordinated turn at the roll limit: g tan(phi_max) / V."""
    rate: np.ndarray = G_MPS2 * np.tan(roll_limit_rad) / np.asarray(airspeed_mps)
    return rate


def bank_for_yaw_rate_rad(airspeed_mps: ArrayLike, yaw_rate_rps: Values) -> np.ndarray:
    """Coordinated-turn bank: phi = atan(V r / g)."""
    bank: np.ndarray = np.arctan(np.asarray(airspeed_mps) * yaw_rate_rps / G_MPS2)
    return bank


def yaw_rate_for_bank_rps(airspeed_mps: ArrayLike, bank_rad: ArrayLike) -> np.ndarray:
    """Coordinated-turn yaw rate: r = g tan(phi) / V."""
    rate: np.ndarray = G_MPS2 * np.tan(bank_rad) / np.asarray(airspeed_mps)
    return rate


def _sinc(h: ArrayLike) -> np.ndarray:
    """sin(h) / h, 1 at h = 0 (np.sinc is normalised and slower)."""
    h = np.asarray(h, dtype=np.float64)  # np.float64, not float: numba compiles this too (compiled.py)
    small = np.abs(h) < 1e-4
    safe = np.where(small, 1.0, h)
    return np.where(small, 1.0 - h * h / 6.0, np.sin(safe) / safe)


def advance(x_m: Values, y_m: Values, heading_rad: Values, airspeed_mps: Values, yaw_rate_rps: ArrayLike,
            dt_s: Values, wind_east_mps: float = 0.0, wind_north_mps: float = 0.0
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move every vehicle along its arc for ``dt_s`` at constant yaw rate.

    x' = V sin(psi) + w_e, y' = V cos(psi) + w_n, psi' = r. Exact for constant r:
    the chord is V dt sinc(r dt / 2) along the mid-step heading.
    Returns new (x_m, y_m, heading_rad), heading wrapped to [-pi, pi).
    """
    half = 0.5 * np.asarray(yaw_rate_rps) * dt_s
    mid = heading_rad + half
    chord = airspeed_mps * dt_s * _sinc(half)
    new_heading = wrap_pi(mid + half)
    return (x_m + chord * np.sin(mid) + wind_east_mps * dt_s,
            y_m + chord * np.cos(mid) + wind_north_mps * dt_s,
            new_heading)
