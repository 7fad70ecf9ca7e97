"""Per-system work due on each system's own grid: setpoints at each vehicle's rate, and round
trips once a period spread over the period instead of all in one tick."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

EPS_S = 1e-6  # a tick within a microsecond of a turn is on time (times are sums of float steps)


def take_due(next_s: np.ndarray, period_s: np.ndarray, ks: np.ndarray, now_s: float) -> np.ndarray:
    """Those of ``ks`` (indices) due at ``now_s``; each then due a period later, or a period from
    now if it was more than a period late (a stalled loop sends no backlog). ``next_s`` is
    updated in place."""
    due = ks[now_s >= next_s[ks] - EPS_S]
    later = next_s[due] + period_s[due]
    next_s[due] = np.where(later > now_s + EPS_S, later, now_s + period_s[due])
    return due


class Staggered:
    """Each of ``ids`` due once every ``period_s``, their turns spread evenly over the period.

    The TIMESYNC round trips: all 251 of a 250-vehicle team sent in one tick made that tick
    2 ms longer every 5 s, and their 251 answers came back in one burst (docs/speed.md).
    """

    def __init__(self, ids: Sequence[int], t0_s: float, period_s: float):
        self.ids = np.asarray(ids, dtype=np.int64)
        n = len(self.ids)
        self._all = np.arange(n)
        self._period_s = np.full(n, period_s)
        # system k first due (k + 1) / n of a period after t0: the last one a period after t0
        self.due_s = t0_s + period_s * (self._all + 1.0) / max(n, 1)

    def take(self, now_s: float) -> list[int]:
        """The systems due at ``now_s`` (see take_due)."""
        return self.ids[take_due(self.due_s, self._period_s, self._all, now_s)].tolist()
