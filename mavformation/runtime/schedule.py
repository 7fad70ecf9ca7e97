"""Per-system work due once a period, spread over the period instead of done all in one tick."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class Staggered:
    """Each of ``ids`` due once every ``period_s``, their turns spread evenly over the period.

    The TIMESYNC round trips: all 251 of a 250-vehicle team sent in one tick made that tick
    2 ms longer every 5 s, and their 251 answers came back in one burst (docs/speed.md).
    """

    def __init__(self, ids: Sequence[int], t0_s: float, period_s: float):
        self.ids = np.asarray(ids, dtype=np.int64)
        self.period_s = period_s
        n = len(self.ids)
        # system k first due (k + 1) / n of a period after t0: the last one a period after t0
        self.due_s = t0_s + period_s * (np.arange(n) + 1.0) / max(n, 1)

    def take(self, now_s: float) -> list[int]:
        """The systems due at ``now_s``, each then due a period later (from now, if it was
        more than a period late: a stalled loop does not send a backlog)."""
        due = self.due_s <= now_s + 1e-9
        if not due.any():
            return []
        later = self.due_s[due] + self.period_s
        self.due_s[due] = np.where(later > now_s + 1e-9, later, now_s + self.period_s)
        return self.ids[due].tolist()
