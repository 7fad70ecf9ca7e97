"""Target position and velocity from its reported positions only.

A constant-velocity Kalman filter per axis (east, north are independent with
isotropic noise, so two 2-state filters replace one 4-state filter, in plain
floats: at one target this is faster than numpy). The process noise is a white
acceleration of standard deviation ``accel_noise_mps2``: larger follows turns
and speed changes faster, smaller smooths noise better. Reports may come at any
rate and with gaps; between reports the estimate is predicted forward.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar, Union, overload

import numpy as np

F = TypeVar("F", float, np.ndarray)  # one target's state, or one per seed (a batched run)


@dataclass(frozen=True)
class TargetEstimate:
    """The target as the controller believes it: position (m) and velocity (m/s), x east, y north."""
    x_m: float
    y_m: float
    vx_mps: float
    vy_mps: float
    ax_mps2: float = 0.0  # its acceleration, where the filter estimates one (a manoeuvring target)
    ay_mps2: float = 0.0


@dataclass(frozen=True)
class SeedEstimates:
    """One :class:`TargetEstimate` per seed of a batched run, as (S, 1) columns: they broadcast
    against the seeds' (S, n) agents."""
    x_m: np.ndarray
    y_m: np.ndarray
    vx_mps: np.ndarray
    vy_mps: np.ndarray

    def of(self, seed: int) -> TargetEstimate:
        """Seed number ``seed`` (its row)'s estimate."""
        return TargetEstimate(float(self.x_m[seed, 0]), float(self.y_m[seed, 0]),
                              float(self.vx_mps[seed, 0]), float(self.vy_mps[seed, 0]))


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


@overload
def _cube_fourth(dt: float) -> tuple[float, float]: ...
@overload
def _cube_fourth(dt: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...
def _cube_fourth(dt: float | np.ndarray) -> tuple[float | np.ndarray, float | np.ndarray]:
    """dt**3, dt**4 by Python's float power, also per seed: numpy's power differs from it in
    the last bit, and a batched run must equal the serial one. Few distinct gaps: each once."""
    if not isinstance(dt, np.ndarray):
        return dt ** 3, dt ** 4
    gaps, where = np.unique(dt, return_inverse=True)
    values = gaps.tolist()
    return np.array([g ** 3 for g in values])[where], np.array([g ** 4 for g in values])[where]


class _Axis(Generic[F]):
    __slots__ = ("p", "v", "ppp", "ppv", "pvv")

    def __init__(self, p: F, v: F, ppp: F, ppv: F, pvv: F):
        self.p: F = p
        self.v: F = v
        self.ppp: F = ppp
        self.ppv: F = ppv
        self.pvv: F = pvv

    def predict(self, dt: F, q: float) -> None:
        self.p += self.v * dt
        dt3, dt4 = _cube_fourth(dt)
        # P <- F P F' + Q, F = [[1, dt], [0, 1]], Q for piecewise-constant acceleration
        ppp = self.ppp + 2 * dt * self.ppv + dt * dt * self.pvv
        ppv = self.ppv + dt * self.pvv
        self.ppp = ppp + q * dt4 / 4
        self.ppv = ppv + q * dt3 / 2
        self.pvv += q * dt * dt

    def correct(self, z: F, r: float) -> None:
        s = self.ppp + r
        kp, kv = self.ppp / s, self.ppv / s
        innovation = z - self.p
        self.p += kp * innovation
        self.v += kv * innovation
        self.pvv -= kv * self.ppv
        self.ppv -= kv * self.ppp
        self.ppp -= kp * self.ppp


def _noise(accel_noise_mps2: float, noise_m: float, initial_speed_sd_mps: float) -> tuple[float, float, float]:
    """(process noise q, measurement noise r, initial velocity variance) of the filter."""
    r = max(noise_m, 0.05) ** 2  # a perfect sensor still leaves rounding
    return accel_noise_mps2 ** 2, r, initial_speed_sd_mps ** 2


class TargetEstimator:
    """Feed it :meth:`report` with each received position; ask :meth:`estimate`."""

    def __init__(self, accel_noise_mps2: float = 0.5, noise_m: float = 1.0,
                 initial_speed_sd_mps: float = 10.0):
        self._q, self._r, self._speed_var = _noise(accel_noise_mps2, noise_m, initial_speed_sd_mps)
        self._t: float | None = None
        self._axes: tuple[_Axis[float], _Axis[float]] | None = None  # east, north: from the first report on
        self.reports = 0

    @property
    def ready(self) -> bool:
        return self._t is not None

    def report(self, t_s: float, x_m: float, y_m: float) -> None:
        """Take one reported position at time ``t_s`` (seconds, non-decreasing)."""
        self.reports += 1
        if self._t is None or self._axes is None:
            self._axes = (_Axis(x_m, 0.0, self._r, 0.0, self._speed_var), _Axis(y_m, 0.0, self._r, 0.0, self._speed_var))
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

    def state(self) -> tuple[float, float, float, float, float]:
        """(x, vx, y, vy, the last report's time): what :meth:`estimate` extrapolates from."""
        if self._t is None or self._axes is None:
            raise RuntimeError("no target report received yet")
        ax, ay = self._axes
        return ax.p, ax.v, ay.p, ay.v, self._t

    def estimate(self, t_s: float) -> TargetEstimate:
        """Position predicted to ``t_s`` and velocity; state is not changed."""
        if self._t is None or self._axes is None:
            raise RuntimeError("no target report received yet")
        dt = max(t_s - self._t, 0.0)
        ax, ay = self._axes
        return TargetEstimate(ax.p + ax.v * dt, ay.p + ay.v * dt, ax.v, ay.v)


class SeedEstimator:
    """:class:`TargetEstimator` for S seeds at once: the same filter (the same ``_Axis``) on
    (S,) arrays, each seed's state moved only by its own reports."""

    def __init__(self, seeds: int, accel_noise_mps2: float = 0.5, noise_m: float = 1.0,
                 initial_speed_sd_mps: float = 10.0):
        self._q, self._r, self._speed_var = _noise(accel_noise_mps2, noise_m, initial_speed_sd_mps)
        self._t = np.zeros(seeds)
        self._axes: tuple[_Axis[np.ndarray], _Axis[np.ndarray]] | None = None
        self.reports = np.zeros(seeds, dtype=np.int64)

    def report(self, sent: np.ndarray, t_s: float, x_m: np.ndarray, y_m: np.ndarray) -> None:
        """The positions reported at ``t_s`` by the seeds where ``sent`` (x_m, y_m: every seed's)."""
        self.reports += sent
        if self._axes is None:  # every seed's first report is at the first tick (target.report_noise)
            if not sent.all():
                raise ValueError("every seed needs its first report at the first tick")
            self._axes = (self._first(x_m), self._first(y_m))
            self._t[:] = t_s
            return
        idx = np.nonzero(sent)[0]
        dt = t_s - self._t[idx]
        if (dt < 0).any():  # the serial filter drops a late report; a batch's clock never sends one
            raise ValueError("reports out of order")
        for axis, z in zip(self._axes, (x_m[idx], y_m[idx])):
            part = _Axis(*(getattr(axis, name)[idx] for name in _Axis.__slots__))
            part.predict(dt, self._q)
            part.correct(z, self._r)
            for name in _Axis.__slots__:
                getattr(axis, name)[idx] = getattr(part, name)
        self._t[idx] = t_s

    def _first(self, z: np.ndarray) -> "_Axis[np.ndarray]":
        """One axis started at the first reports; every field its own array (updated in place)."""
        seeds = len(z)
        return _Axis(z.astype(float, copy=True), np.zeros(seeds), np.full(seeds, self._r), np.zeros(seeds),
                     np.full(seeds, self._speed_var))

    def estimate(self, t_s: float) -> SeedEstimates:
        """Every seed's position predicted to ``t_s`` and velocity, as (S, 1) columns."""
        if self._axes is None:
            raise RuntimeError("no target report received yet")
        dt = np.maximum(t_s - self._t, 0.0)
        ax, ay = self._axes
        return SeedEstimates((ax.p + ax.v * dt)[:, None], (ay.p + ay.v * dt)[:, None],
                             ax.v[:, None].copy(), ay.v[:, None].copy())


class ManoeuvreEstimator:
    """A target that turns, speeds up and stops: a constant-acceleration Kalman filter per axis.

    The state is (position, velocity, acceleration) on each axis, the process noise a white
    jerk of standard deviation ``jerk_mps3`` (a car turning at 3 deg/s at 10 m/s changes its
    acceleration at about 0.03 m/s^3; braking from 10 m/s in 3 s is a step of 3 m/s^2). The same
    interface as :class:`TargetEstimator`; its estimate carries the acceleration, which the
    standoff law feeds forward (the drift's rate).
    """

    def __init__(self, jerk_mps3: float = 0.5, noise_m: float = 1.0, initial_speed_sd_mps: float = 10.0):
        self._q = jerk_mps3 ** 2
        self._r = max(noise_m, 0.05) ** 2
        self._p0 = np.diag([self._r, initial_speed_sd_mps ** 2, 4.0])  # up to 2 m/s^2 at first
        self._t: float | None = None
        self._x = np.zeros((3, 2))  # rows: position, velocity, acceleration; columns: east, north
        self._p = self._p0.copy()   # one covariance serves both axes: the same noise on each
        self.reports = 0

    @property
    def ready(self) -> bool:
        return self._t is not None

    def report(self, t_s: float, x_m: float, y_m: float) -> None:
        """Take one reported position at time ``t_s`` (seconds, non-decreasing)."""
        self.reports += 1
        if self._t is None:
            self._x[:] = 0.0
            self._x[0] = (x_m, y_m)
            self._t = t_s
            return
        dt = t_s - self._t
        if dt < 0:
            return
        f = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        g = np.array([dt ** 3 / 6.0, dt * dt / 2.0, dt])
        self._x = f @ self._x
        self._p = f @ self._p @ f.T + self._q * np.outer(g, g)
        gain = self._p[:, 0] / (self._p[0, 0] + self._r)
        self._x += np.outer(gain, np.array([x_m, y_m]) - self._x[0])
        self._p -= np.outer(gain, self._p[0])
        self._t = t_s

    def estimate(self, t_s: float) -> TargetEstimate:
        """Position, velocity and acceleration predicted to ``t_s``; state is not changed."""
        if self._t is None:
            raise RuntimeError("no target report received yet")
        dt = max(t_s - self._t, 0.0)
        p, v, a = self._x
        return TargetEstimate(float(p[0] + v[0] * dt + 0.5 * a[0] * dt * dt),
                              float(p[1] + v[1] * dt + 0.5 * a[1] * dt * dt),
                              float(v[0] + a[0] * dt), float(v[1] + a[1] * dt), float(a[0]), float(a[1]))


def target_estimator(model: str, accel_noise_mps2: float, noise_m: float) -> "TargetEstimator | ManoeuvreEstimator":
    """The filter a target's ``model`` names: constant velocity (the paper's), or with acceleration
    (its ``accel_noise_mps2`` read as the jerk's standard deviation)."""
    if model == "acceleration":
        return ManoeuvreEstimator(accel_noise_mps2, noise_m)
    return TargetEstimator(accel_noise_mps2, noise_m)


class WindEstimator:
    """The wind from what the vehicles fly: ground velocity less air velocity (true airspeed along
    the heading), averaged over the vehicles that said both, low-passed over ``tau_s``.

    Where an autopilot streams its own estimate (ArduPilot's WIND, PX4's WIND_COV), the controller
    takes that instead; this is the fallback, and what ``simulate`` flies by.
    """

    def __init__(self, tau_s: float = 3.0):
        self.tau_s = tau_s
        self.east_mps = 0.0
        self.north_mps = 0.0
        self._t: float | None = None

    def update(self, t_s: float, ground_e_mps: np.ndarray, ground_n_mps: np.ndarray,
               airspeed_mps: np.ndarray, heading_rad: np.ndarray) -> tuple[float, float]:
        """One tick's samples (NaN where a vehicle said nothing); the estimate after them."""
        we = ground_e_mps - airspeed_mps * np.sin(heading_rad)
        wn = ground_n_mps - airspeed_mps * np.cos(heading_rad)
        ok = np.isfinite(we) & np.isfinite(wn)
        if not ok.any():
            return self.east_mps, self.north_mps
        me, mn = float(we[ok].mean()), float(wn[ok].mean())
        if self._t is None:
            self.east_mps, self.north_mps = me, mn
        else:
            a = 1.0 - math.exp(-max(t_s - self._t, 0.0) / self.tau_s)
            self.east_mps += a * (me - self.east_mps)
            self.north_mps += a * (mn - self.north_mps)
        self._t = t_s
        return self.east_mps, self.north_mps
