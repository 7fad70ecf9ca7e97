"""The compiled loop's close pairs (mavformation/pairs.py): a sweep along x that must find what
testing every pair finds, in the same order (row by row, as np.nonzero gives them), so that the
avoidance law sums them in the same order. The reference here is numpy's own broadcast test."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavformation import pairs

numba = pytest.importorskip("numba", reason="the compiled engine needs numba (pip install 'mavformation[fast]')")
# compiled once per worker, beside the compiled engine's tests
pytestmark = pytest.mark.xdist_group("compiled")


@pytest.fixture(scope="module")
def compiled_pairs():
    from mavformation.compiled import jitted
    return jitted(pairs.pairs_within)


def every_pair(x, y, band, radius_m, upper, banded):
    """Every pair tested at once (numpy broadcasting), in np.nonzero's order."""
    with np.errstate(invalid="ignore"):  # inf - inf: NaN, in no pair
        d2 = (x[:, None] - x[None, :]) ** 2 + (y[:, None] - y[None, :]) ** 2
    close = d2 < radius_m * radius_m
    np.fill_diagonal(close, False)
    if banded:
        close &= band[:, None] == band[None, :]
    if upper:
        close = np.triu(close, 1)
    return np.nonzero(close)


# positions on a half-metre grid: ties along x and pairs exactly radius_m apart (not close) are common
grid = st.integers(-40, 40).map(lambda k: 0.5 * k)


@st.composite
def teams(draw, min_size=1, max_size=120):
    n = draw(st.integers(min_size, max_size))
    x = np.array(draw(st.lists(grid, min_size=n, max_size=n)))
    y = np.array(draw(st.lists(grid, min_size=n, max_size=n)))
    band = np.array(draw(st.lists(st.integers(0, 2), min_size=n, max_size=n)), dtype=np.int64)
    return x, y, band


@settings(max_examples=150, deadline=None)
@given(teams(), st.sampled_from([0.5, 1.0, 2.5, 5.0, 7.25]), st.booleans(), st.booleans())
def test_the_sweep_finds_every_close_pair_in_the_order_of_testing_them_all(compiled_pairs, team, radius_m,
                                                                          upper, banded):
    x, y, band = team
    i, j = compiled_pairs(x, y, band, radius_m, upper, banded)
    want_i, want_j = every_pair(x, y, band, radius_m, upper, banded)
    assert i.tolist() == want_i.tolist() and j.tolist() == want_j.tolist()


@settings(max_examples=40, deadline=None)
@given(teams(min_size=pairs.DENSE_UP_TO + 1, max_size=90), st.booleans())
def test_as_python_too(team, upper):
    """The same source run by the interpreter (as numba compiles it, it must mean the same)."""
    x, y, band = team
    i, j = pairs.pairs_within(x, y, band, 3.0, upper, True)
    want_i, want_j = every_pair(x, y, band, 3.0, upper, True)
    assert i.tolist() == want_i.tolist() and j.tolist() == want_j.tolist()


def test_a_crowd_beyond_the_first_room_and_real_positions(compiled_pairs):
    """Sixty agents within a metre (1,770 pairs, past the 4 n first made room for); then a
    250-agent ring with jitter, where pairs are few and far along x apart."""
    rng = np.random.default_rng(7)
    band = np.zeros(60, np.int64)
    x, y = rng.uniform(0, 0.5, 60), rng.uniform(0, 0.5, 60)
    i, j = compiled_pairs(x, y, band, 1.0, False, False)
    assert len(i) == 60 * 59
    want = every_pair(x, y, band, 1.0, False, False)
    assert i.tolist() == want[0].tolist() and j.tolist() == want[1].tolist()
    b = np.sort(rng.uniform(0, 2 * np.pi, 250))
    r = 750 * rng.uniform(0.98, 1.02, 250)
    x, y, band = r * np.sin(b), r * np.cos(b), np.zeros(250, np.int64)
    i, j = compiled_pairs(x, y, band, 10.5, True, False)
    want = every_pair(x, y, band, 10.5, True, False)
    assert len(i) > 10 and i.tolist() == want[0].tolist() and j.tolist() == want[1].tolist()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_position_that_is_not_finite_is_in_no_pair(compiled_pairs, bad):
    """NaN (sorted last) and infinities (whose x-distance stops the scan) are never close."""
    rng = np.random.default_rng(3)
    x, y, band = rng.uniform(0, 5, 80), rng.uniform(0, 5, 80), np.zeros(80, np.int64)
    x[[4, 50]] = bad
    y[7] = bad
    i, j = compiled_pairs(x, y, band, 1.5, False, False)
    want = every_pair(x, y, band, 1.5, False, False)
    assert len(i) > 0 and i.tolist() == want[0].tolist() and j.tolist() == want[1].tolist()
    assert not set(i.tolist()) & {4, 7, 50}


@settings(max_examples=60, deadline=None)
@given(teams(min_size=100, max_size=200), st.sampled_from([1.0, 2.5, 5.0]))
def test_the_numpy_engines_pairs_from_a_tree_are_the_dense_ones_in_their_order(team, radius_m):
    """step.close_pairs: a k-d tree above DENSE_PAIRS_MAX agents, whose own d <= r must not
    decide a pair exactly radius_m apart (the half-metre grid has many)."""
    from mavformation.step import DENSE_PAIRS_MAX, close_pairs
    x, y, _ = team
    assert DENSE_PAIRS_MAX < 200
    i, j = close_pairs(x, y, radius_m)
    want_i, want_j = every_pair(x, y, None, radius_m, False, False)
    assert i.tolist() == want_i.tolist() and j.tolist() == want_j.tolist()


def test_a_team_that_needs_the_tree_has_scipy_imported_before_its_first_tick():
    """Importing scipy takes 1-2 s; report.warm_up imports it for the recorder's team sizes, which
    must cover the close pairs' tree too, or a live tick would wait for the import."""
    from mavformation.report.metrics import SEPARATION_TREE_FROM
    from mavformation.step import DENSE_PAIRS_MAX
    assert DENSE_PAIRS_MAX >= SEPARATION_TREE_FROM


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_the_numpy_engine_keeps_a_position_that_is_not_finite_in_no_pair(bad):
    """scipy's tree refuses NaN and infinities: past DENSE_PAIRS_MAX such a team is tested densely."""
    from mavformation.step import DENSE_PAIRS_MAX, close_pairs
    rng = np.random.default_rng(5)
    n = DENSE_PAIRS_MAX + 30
    x, y = rng.uniform(0, 20, n), rng.uniform(0, 20, n)
    x[3], y[9] = bad, bad
    with np.errstate(invalid="ignore"):  # inf - inf in the dense test
        i, j = close_pairs(x, y, 1.0)
    want = every_pair(x, y, None, 1.0, False, False)
    assert len(i) > 0 and i.tolist() == want[0].tolist() and j.tolist() == want[1].tolist()
    assert not set(i.tolist()) & {3, 9}
