"""The wind a mission flies in: steady plus gusts, one truth for simulate, the engines and the shim.

Gusts are a first-order Gauss-Markov process per axis (the Dryden model's simplest
relative): g[k+1] = a g[k] + sd sqrt(1 - a^2) N(0, 1), a = exp(-dt / tau), started at a
draw of its stationary law. Drawn from the mission's ``wind.seed`` alone, so a simulation
and a shim flight of one mission meet the same gusts at the same step size.
"""
from __future__ import annotations

import math

import numpy as np

from .mission import Wind


class WindField:
    """The wind at each step of ``step_s``, east and north in m/s (the direction the air moves to)."""

    def __init__(self, wind: Wind, step_s: float):
        self.wind = wind
        self._a = math.exp(-step_s / wind.gust_tau_s)
        self._kick = wind.gust_sd_mps * math.sqrt(1.0 - self._a * self._a)
        self._rng = np.random.default_rng([wind.seed, 0x57494E44])  # 'WIND': its own stream of the seed
        self._g = self._rng.standard_normal(2) * wind.gust_sd_mps if wind.gust_sd_mps > 0 else np.zeros(2)

    def series(self, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """The next ``steps`` winds (each step's value, then the process moves on)."""
        east = np.full(steps, self.wind.east_mps)
        north = np.full(steps, self.wind.north_mps)
        if self.wind.gust_sd_mps <= 0 or steps == 0:
            return east, north
        from scipy.signal import lfilter  # the recursion in C: a Python loop took 50 ms for Fig. 6's 9000 ticks
        draws = self._rng.standard_normal((steps, 2)) * self._kick
        # g[0] = g_now, g[k] = a g[k-1] + draws[k-1]: the filter over the draws, started at a * g_now
        nxt = lfilter([1.0], [1.0, -self._a], draws, axis=0, zi=(self._a * self._g)[None, :])[0]
        g = np.vstack((self._g[None, :], nxt[:-1]))
        self._g = nxt[-1].copy()
        return east + g[:, 0], north + g[:, 1]

    def next(self) -> tuple[float, float]:
        e, n = self.series(1)
        return float(e[0]), float(n[0])


def wind_from_deg(east_mps: float, north_mps: float) -> float:
    """The direction the wind comes *from*, compass degrees in [0, 360), as ArduPilot's WIND.direction
    means it (ArduPlane sends it in [-180, 180]: the same bearing; :func:`wind_towards` takes either)."""
    return math.degrees(math.atan2(-east_mps, -north_mps)) % 360.0


def wind_towards(speed_mps: float, from_deg: float) -> tuple[float, float]:
    """(east, north) of a wind of ``speed_mps`` coming from ``from_deg`` (ArduPilot's SIM_WIND_DIR)."""
    rad = math.radians(from_deg)
    return -speed_mps * math.sin(rad), -speed_mps * math.cos(rad)
