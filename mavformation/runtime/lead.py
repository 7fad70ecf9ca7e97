"""Each vehicle's airspeed lead, learned in flight (``tracking.lead_learn_s``).

The standoff law leads its airspeed command by the autopilot's response, V + tau V'
(``tracking.airspeed_tau_s``). A fixed tau fits one airframe at best, and the spacing is
sensitive to the rest: offline in 8 m/s of wind, an airspeed that lags 0.2 s more than its
lead leaves cyclic-three's live gaps 3.3 deg off, 0.4 s more 5.1 (1.5 matched; docs/wind.md).

Where the response lags by L, the airspeed flown is about V + (tau - L) V': its error against
the airspeed wanted is proportional to V'. So each vehicle's tau is moved against the error's
correlation with V' (a normalised least-mean-squares step), comparing each airspeed report
with what was wanted when it was received. It learns only while V' moves (in still air around a
slow target it stays as set) and never on a band's edge, where the command is not V + tau V'.
"""
from __future__ import annotations

from collections import deque

import numpy as np

LEAD_MIN_S, LEAD_MAX_S = 0.0, 2.0
RATE_FLOOR_MPS2 = 0.2   # below this rms V' the error says nothing of the lag: no learning
POWER_TAU_S = 10.0      # how long the rms of V' is averaged over
HISTORY_S = 2.0         # how far back the wanted airspeed is kept, to meet a report's time


class AirspeedLead:
    """tau per vehicle: set from the mission, moved in flight if ``learn_s`` > 0."""

    def __init__(self, n: int, lead_s: float, learn_s: float):
        self.lead_s = np.full(n, lead_s)
        self.learn_s = learn_s
        self._power = np.zeros(n)
        self._history: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self._last_report_t = np.full(n, -np.inf)

    def command(self, wanted_mps: np.ndarray, rate_mps2: np.ndarray, lo_mps: np.ndarray | float,
                hi_mps: np.ndarray | float) -> np.ndarray:
        """The airspeed to ask (true): the wanted one led by each vehicle's tau, inside its band."""
        out: np.ndarray = np.clip(wanted_mps + self.lead_s * rate_mps2, lo_mps, hi_mps)
        return out

    def learn(self, now_s: float, dt_s: float, wanted_mps: np.ndarray, rate_mps2: np.ndarray,
              free: np.ndarray, flown_mps: np.ndarray, flown_t_s: np.ndarray) -> None:
        """One tick: remember what is wanted now; for each new airspeed report (true, received at
        ``flown_t_s``) of a vehicle whose command is ``free`` (off its band's edges), move its tau."""
        if self.learn_s <= 0.0:  # a fixed lead: nothing to remember
            return
        self._history.append((now_s, wanted_mps.copy(), rate_mps2.copy()))
        while self._history and self._history[0][0] < now_s - HISTORY_S:
            self._history.popleft()
        self._power += (np.square(rate_mps2) - self._power) * min(1.0, dt_s / POWER_TAU_S)
        new = np.isfinite(flown_t_s) & (flown_t_s > self._last_report_t) & np.isfinite(flown_mps)
        previous = self._last_report_t.copy()
        self._last_report_t = np.where(new, flown_t_s, self._last_report_t)
        ks = np.nonzero(new & (self._power > RATE_FLOOR_MPS2 ** 2) & free)[0]
        if not len(ks):
            return
        # each report against the last tick at or before it (one search for all of them)
        times = np.fromiter((t for t, _, _ in self._history), float, len(self._history))
        rows = np.searchsorted(times, flown_t_s[ks] + 1e-9, side="right") - 1
        ks, rows = ks[rows >= 0], rows[rows >= 0]
        wanted = np.array([self._history[r][1][k] for r, k in zip(rows, ks)])
        rate = np.array([self._history[r][2][k] for r, k in zip(rows, ks)])
        error = flown_mps[ks] - wanted  # about (tau - L) V'
        # each report moves tau by the share of a second it stands for
        gap = flown_t_s[ks] - previous[ks]
        period = np.where(np.isfinite(gap), np.minimum(np.maximum(gap, dt_s), 1.0), dt_s)
        step = error * rate / self._power[ks] * period / self.learn_s
        self.lead_s[ks] = np.clip(self.lead_s[ks] - step, LEAD_MIN_S, LEAD_MAX_S)
