"""Target position and velocity from its reported positions only.

A constant-velocity Kalman filter per axis (east, north are independent with
isotropic noise, so two 2-state filters replace one 4-state filter, in plain
floats: at one target this is faster than numpy). The process noise is a white
acceleration of standard deviation ``accel_noise_mps2``: larger follows turns
and speed changes faster, smaller smooths noise better. Reports may come at any
rate and with gaps; between reports the estimate is predicted forward.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Union

import numpy as np


@dataclass(frozen=True)
class TargetEstimate:
    """The target as the controller believes it: position (m) and velocity (m/s), x east, y north."""
    x_m: float
    y_m: float
    vx_mps: float
    vy_mps: float


@dataclass(frozen=True)
class AgentTargets:
    """Each agent's own target as estimated, with several targets: arrays indexed like the
    plan's agents, with TargetEstimate's field names (the laws read either)."""
    x_m: np.ndarray
    y_m: np.ndarray
    vx_mps: np.ndarray
    vy_mps: np.ndarray

    @classmethod
    def of(cls, estimates: Sequence[TargetEstimate], target_of: np.ndarray) -> "AgentTargets":
        """Agent k's target is ``estimates[target_of[k]]``."""
        table = np.array([[e.x_m, e.y_m, e.vx_mps, e.vy_mps] for e in estimates])[target_of]
        return cls(table[:, 0], table[:, 1], table[:, 2], table[:, 3])

    def subset(self, keep: np.ndarray) -> "AgentTargets":
        return AgentTargets(self.x_m[keep], self.y_m[keep], self.vx_mps[keep], self.vy_mps[keep])


Estimate = Union[TargetEstimate, AgentTargets]  # one target for all, or each agent's own


def agents_estimate(estimates: Sequence[TargetEstimate], target_of: np.ndarray) -> Estimate:
    """What the control step is given: the one estimate, or each agent's own if there are several."""
    return estimates[0] if len(estimates) == 1 else AgentTargets.of(estimates, target_of)


class _Axis:
    __slots__ = ("p", "v", "ppp", "ppv", "pvv")

    def __init__(self, p: float, var_p: float, var_v: float):
        self.p, self.v = p, 0.0
        self.ppp, self.ppv, self.pvv = var_p, 0.0, var_v

    def predict(self, dt: float, q: float) -> None:
        self.p += self.v * dt
        # P <- F P F' + Q, F = [[1, dt], [0, 1]], Q for piecewise-constant acceleration
        ppp = self.ppp + 2 * dt * self.ppv + dt * dt * self.pvv
        ppv = self.ppv + dt * self.pvv
        self.ppp = ppp + q * dt**4 / 4
        self.ppv = ppv + q * dt**3 / 2
        self.pvv += q * dt * dt

    def correct(self, z: float, r: float) -> None:
        s = self.ppp + r
        kp, kv = self.ppp / s, self.ppv / s
        innovation = z - self.p
        self.p += kp * innovation
        self.v += kv * innovation
        self.pvv -= kv * self.ppv
        self.ppv -= kv * self.ppp
        self.ppp -= kp * self.ppp


class TargetEstimator:
    """Feed it :meth:`report` with each received position; ask :meth:`estimate`."""

    def __init__(self, accel_noise_mps2: float = 0.5, noise_m: float = 1.0,
                 initial_speed_sd_mps: float = 10.0):
        self._q = accel_noise_mps2 ** 2
        self._r = max(noise_m, 0.05) ** 2  # a perfect sensor still leaves rounding
        self._speed_var = initial_speed_sd_mps ** 2
        self._t: float | None = None
        self._axes: tuple[_Axis, _Axis] | None = None  # east, north: from the first report on
        self.reports = 0

    @property
    def ready(self) -> bool:
        return self._t is not None

    def report(self, t_s: float, x_m: float, y_m: float) -> None:
        """Take one reported position at time ``t_s`` (seconds, non-decreasing)."""
        self.reports += 1
        if self._t is None or self._axes is None:
            self._axes = (_Axis(x_m, self._r, self._speed_var), _Axis(y_m, self._r, self._speed_var))
            self._t = t_s
            return
        dt = t_s - self._t
        if dt < 0:
            return  # a late, out-of-order report carries nothing new
        ax, ay = self._axes
        ax.predict(dt, self._q)
        ay.predict(dt, self._q)
        ax.correct(x_m, self._r)
        ay.correct(y_m, self._r)
        self._t = t_s

    def estimate(self, t_s: float) -> TargetEstimate:
        """Position predicted to ``t_s`` and velocity; state is not changed."""
        if self._t is None or self._axes is None:
            raise RuntimeError("no target report received yet")
        dt = max(t_s - self._t, 0.0)
        ax, ay = self._axes
        return TargetEstimate(ax.p + ax.v * dt, ay.p + ay.v * dt, ax.v, ay.v)
