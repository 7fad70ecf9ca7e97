"""The closest pair of a large team, by the recorder's sweep, against every pair by brute force.

Above SEPARATION_TREE_FROM vehicles a tick's closest pair comes from a sweep over the vehicles
sorted along the wider axis. It must give the distance all pairs give, to the bit, on rings,
on bunched and on degenerate layouts (repeated points, lines along an axis, a vehicle far out).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavformation.report.metrics import SEPARATION_TREE_FROM, SWEEP_MAX_OFFSET, _min_separation_rows


def all_pairs(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Each row's closest pair by plain loops over every pair (math.sqrt of the squares, each square
    a product: Python's ** 2 is the C library's pow, one ulp off the product in about 1 of 1000)."""
    out = []
    for xs, ys in zip(x.tolist(), y.tolist()):
        best = math.inf
        for i in range(len(xs)):
            for j in range(i + 1, len(xs)):
                dx, dy = xs[i] - xs[j], ys[i] - ys[j]
                best = min(best, math.sqrt(dx * dx + dy * dy))
        out.append(best)
    return np.array(out)


LAYOUTS = ("ring", "cloud", "line_x", "line_y", "bunched", "repeats", "one_far")


def layout(kind: str, rng: np.random.Generator, ticks: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    if kind == "ring":
        th, r = rng.uniform(0, 2 * np.pi, (ticks, n)), 500 * rng.uniform(0.98, 1.02, (ticks, n))
        return r * np.sin(th), r * np.cos(th)
    if kind == "cloud":
        return rng.normal(0, 300, (ticks, n)), rng.normal(0, 300, (ticks, n))
    if kind == "line_x":   # every vehicle on one north line: the x axis sorts nothing
        return np.full((ticks, n), 12.5), rng.uniform(-1000, 1000, (ticks, n))
    if kind == "line_y":
        return rng.uniform(-1000, 1000, (ticks, n)), np.full((ticks, n), -3.0)
    if kind == "bunched":  # a thin column, wider in x only by one vehicle: the sweep's slow case
        x, y = rng.normal(0, 0.01, (ticks, n)), rng.uniform(-50, 50, (ticks, n))
        x[:, 0] = 200.0
        return x, y
    if kind == "repeats":  # two vehicles at the same place: distance 0
        x, y = rng.normal(0, 300, (ticks, n)), rng.normal(0, 300, (ticks, n))
        x[:, 7], y[:, 7] = x[:, 3], y[:, 3]
        return x, y
    x, y = rng.normal(0, 30, (ticks, n)), rng.normal(0, 30, (ticks, n))
    x[:, -1] = 1e6
    return x, y


@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from(LAYOUTS), n=st.integers(SEPARATION_TREE_FROM + 1, 200),
       ticks=st.integers(1, 6), seed=st.integers(0, 2**32 - 1))
def test_the_sweep_finds_every_pairs_closest(kind, n, ticks, seed):
    x, y = layout(kind, np.random.default_rng(seed), ticks, n)
    got, want = _min_separation_rows(x, y), all_pairs(x, y)
    assert np.array_equal(got, want), (kind, got, want)


def test_a_bunched_column_still_gets_its_closest_pair():
    """The case the offset limit is for: without it the sweep would compare nearly every pair. The
    k-d tree's pair is measured as the sweep measures: the same to the bit."""
    x, y = layout("bunched", np.random.default_rng(3), 2, 150)
    assert SWEEP_MAX_OFFSET < 150
    assert np.array_equal(_min_separation_rows(x, y), all_pairs(x, y))


def compiled_sweep():
    """compiled.separation_rows, simulate --engine compiled's recorder sweep; skips without numba."""
    pytest.importorskip("numba", reason="the compiled sweep needs numba (pip install 'mavformation[fast]')")
    from mavformation.compiled import separation_rows
    return separation_rows


def flown(kind: str, rng: np.random.Generator, ticks: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A layout moved a little each tick, as a flight's block is (the compiled sweep sorts a row from
    the order of the one before); "turning" also swaps which axis is wider halfway."""
    x, y = layout(kind if kind != "turning" else "ring", rng, 1, n)
    x, y = x + rng.normal(0, 2.0, (ticks, n)).cumsum(axis=0), y + rng.normal(0, 2.0, (ticks, n)).cumsum(axis=0)
    if kind == "turning":
        x[ticks // 2:] *= 3.0
    return x, y


@settings(max_examples=30, deadline=None)
@given(kind=st.sampled_from(LAYOUTS + ("turning",)), n=st.integers(SEPARATION_TREE_FROM + 1, 160),
       ticks=st.integers(1, 12), seed=st.integers(0, 2**32 - 1), moved=st.booleans())
def test_the_compiled_sweep_finds_what_the_numpy_sweep_does(kind, n, ticks, seed, moved):
    """compiled.separation_rows (simulate --engine compiled's recorder) against the numpy sweep and
    all pairs, to the bit: rows drawn anew each tick (the insertion sort's worst case) or moved a
    little (its usual one)."""
    separation_rows = compiled_sweep()
    rng = np.random.default_rng(seed)
    x, y = (flown if moved or kind == "turning" else layout)(kind, rng, ticks, n)
    got = separation_rows(x, y)
    assert np.array_equal(got, _min_separation_rows(x, y)), (kind, moved)
    assert np.array_equal(got, all_pairs(x, y)), (kind, moved)


@pytest.mark.parametrize("kind", LAYOUTS + ("turning",))
def test_the_compiled_sweep_on_many_blocks_of_each_layout(kind):
    """Forty blocks of each layout, drawn anew and moved: an ordering slip in the compiled sort shows
    in a few blocks of a hundred, not in every one (the numpy sweep is checked against all pairs above)."""
    separation_rows = compiled_sweep()
    for seed in range(40):
        for make in (layout, flown) if kind != "turning" else (flown,):
            x, y = make(kind, np.random.default_rng(seed), 8, 100)
            assert np.array_equal(separation_rows(x, y), _min_separation_rows(x, y)), (kind, seed, make)
