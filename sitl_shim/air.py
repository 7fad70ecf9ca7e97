"""The air the shim's world flies in: the mission's wind, and the autopilot's estimate of it.

The truth is the core's :class:`mavformation.wind.WindField` (steady plus first-order
Gauss-Markov gusts drawn from the mission's ``wind.seed``) sampled on a grid of simulated
time, one sample per physics step (the world's ``dt_s``): the wind over [k dt, (k+1) dt) is
sample k. The grid is of time, not of steps, so a lock-step world (whose last step before
a STEP's time may be shorter), a real-time one and one that skipped ahead when late all
meet the same wind at the same simulated time, and every part of a split world the same
wind as the whole (each draws the same series from the same seed).

The estimate is what an autopilot's EKF would report (ArduPilot's WIND, PX4's WIND_COV):
the same air, followed through a first-order low-pass of :data:`ESTIMATE_TAU_S`, one step a
sample. EKF3 and EKF2 carry the wind as a random-walk state (EK3_WIND_P_NSE, EKF2_WIND_NSD),
so a gust shows in their estimate seconds later and smoothed; the time constant is the
shim's choice, not a measurement. In steady air the estimate is the wind itself.
"""
from __future__ import annotations

import math

from mavformation.mission import Wind
from mavformation.wind import WindField

ESTIMATE_TAU_S = 2.0   # the estimate's lag behind a gust (the shim's choice)


class Air:
    """The wind (east, north, m/s, the direction the air moves to) at the world's time."""

    def __init__(self, wind: Wind, step_s: float, estimate_tau_s: float = ESTIMATE_TAU_S):
        self.spec, self.step_s = wind, step_s
        self._field = WindField(wind, step_s)
        self._gusty = wind.gust_sd_mps > 0
        self._follow = 1.0 - math.exp(-step_s / estimate_tau_s) if estimate_tau_s > 0 else 1.0
        self._tau_s = estimate_tau_s
        self._index = 0
        self.truth: tuple[float, float] = self._field.next()   # sample 0
        # the autopilots have been flying since boot: their estimate has long settled
        self.estimate: tuple[float, float] = self.truth

    def at(self, t_s: float) -> tuple[float, float]:
        """The wind at ``t_s`` (never earlier than the last asked): the field moves on to the sample
        ``t_s`` falls in, and the estimate follows every sample on the way."""
        index = int(math.floor(t_s / self.step_s + 1e-6))  # t is a sum of steps: 0.02 * 50 may be 0.99999...
        if index > self._index and self._gusty:
            east, north = self._field.series(index - self._index)
            e_est, n_est = self.estimate
            e_now, n_now = self.truth
            a = self._follow
            for e_next, n_next in zip(east.tolist(), north.tolist()):
                # the estimate takes in each sample as its step ends, then the field moves on
                e_est, n_est = e_est + a * (e_now - e_est), n_est + a * (n_now - n_est)
                e_now, n_now = e_next, n_next
            self.truth, self.estimate = (e_now, n_now), (e_est, n_est)
        self._index = max(self._index, index)
        return self.truth

    def estimate_variance_m2s2(self) -> float:
        """Each axis's variance of the estimate's error, stationary: a gust of variance sd^2 and
        correlation time tau_g seen through a first-order lag tau_f leaves sd^2 tau_f / (tau_f + tau_g)."""
        sd, tau_g = self.spec.gust_sd_mps, self.spec.gust_tau_s
        if sd <= 0 or self._tau_s <= 0:
            return 0.0
        return sd * sd * self._tau_s / (self._tau_s + tau_g)


def as_wind(wind: Wind | tuple[float, float]) -> Wind:
    """A steady (east, north) as a :class:`Wind`; a Wind as it is."""
    if isinstance(wind, Wind):
        return wind
    east, north = wind
    return Wind(float(east), float(north))
