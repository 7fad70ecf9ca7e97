"""Close pairs in the dense test's order, for both engines; the compiled loop's sweep along x.

Every pair within ``radius_m`` of each other was tested on every tick, 62,500 tests at 250
agents (about 100 us a tick compiled, four times the rest of a chain's tick). Sorted by x, each
agent is tested only against those after it that are nearer than ``radius_m`` along x: a sort
and a short scan. Whatever finds the pairs (this sweep, or the numpy engine's k-d tree),
:func:`in_dense_order` gives them as the dense loops did, row by row as np.nonzero orders them, so
the laws sum them in the same order and fly the same bits.

Written for numba (compiled.jitted compiles it from this source); it runs as Python too.
"""
from __future__ import annotations

import numpy as np

DENSE_UP_TO = 48  # agents: up to here the n^2 tests cost no more than the sort (compiled: 5.4 us against 6.3 at 48)


def pairs_within(x: np.ndarray, y: np.ndarray, band: np.ndarray, radius_m: float, upper: bool,
                 banded: bool) -> tuple[np.ndarray, np.ndarray]:
    """Ordered pairs (i, j), i != j, with (x_i - x_j)^2 + (y_i - y_j)^2 < radius_m^2 (and one
    altitude band, if ``banded``), row by row in np.nonzero's order; only i < j if ``upper``."""
    n = len(x)
    if n <= DENSE_UP_TO:
        return _dense(x, y, band, radius_m * radius_m, upper, banded)
    lo, hi = _swept(x, y, band, radius_m * radius_m, banded)
    return in_dense_order(lo, hi, n, upper)


def in_dense_order(lo: np.ndarray, hi: np.ndarray, n: int, upper: bool) -> tuple[np.ndarray, np.ndarray]:
    """Pairs found once each as (lower index, higher index), in any order, as the dense test gives
    them: row by row (np.nonzero's order), each both ways unless ``upper``."""
    if not upper:
        lo, hi = np.concatenate((lo, hi)), np.concatenate((hi, lo))
    order = np.argsort(lo * n + hi)  # the keys are distinct: any sort gives np.nonzero's order
    return lo[order], hi[order]


def _swept(x: np.ndarray, y: np.ndarray, band: np.ndarray, limit: float,
           banded: bool) -> tuple[np.ndarray, np.ndarray]:
    """Each close pair once, as (lower index, higher index), in no particular order.

    The scan stops at the first agent whose x-distance squared reaches ``limit``: rounding is
    monotonic, so that pair's test and every later one's would fail too. NaN sorts last (numpy's
    and numba's argsort) and is never close; an infinity stops the scan at once."""
    n = len(x)
    by_x = np.argsort(x)
    xs = x[by_x]
    lo, hi = np.empty(4 * n, np.int64), np.empty(4 * n, np.int64)
    found = 0
    for a in range(n):
        for b in range(a + 1, n):
            dx = xs[b] - xs[a]
            if dx * dx >= limit:
                break
            i, j = by_x[a], by_x[b]
            # the dense test's very arithmetic (the squares of a - b and b - a are the same)
            if (x[i] - x[j]) ** 2 + (y[i] - y[j]) ** 2 < limit and (not banded or band[i] == band[j]):
                if found == len(lo):  # a crowd: room for twice as many
                    lo, hi = np.concatenate((lo, np.empty_like(lo))), np.concatenate((hi, np.empty_like(hi)))
                lo[found], hi[found] = min(i, j), max(i, j)
                found += 1
    return lo[:found], hi[:found]


def _dense(x: np.ndarray, y: np.ndarray, band: np.ndarray, limit: float, upper: bool,
           banded: bool) -> tuple[np.ndarray, np.ndarray]:
    """Every pair tested, row by row (a small team)."""
    n = len(x)
    pi, pj = np.empty(n * n, np.int64), np.empty(n * n, np.int64)
    pairs = 0
    for i in range(n):
        for j in range(i + 1 if upper else 0, n):
            if i != j and (x[i] - x[j]) ** 2 + (y[i] - y[j]) ** 2 < limit and (not banded or band[i] == band[j]):
                pi[pairs], pj[pairs] = i, j
                pairs += 1
    return pi[:pairs], pj[:pairs]
