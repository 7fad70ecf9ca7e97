"""geometry.mod_two_pi (and so wrap_pi and separation_angle_rad) is numpy's ``a % 2 pi``, bit for
bit, on the arrays it computes by C's fmod (those of MOD_BY_FMOD_FROM elements or more): the laws
and the reports do not move. The reference is numpy's remainder itself, and Python's ``%``."""
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from mavformation.laws.geometry import MOD_BY_FMOD_FROM, TWO_PI, mod_two_pi, separation_angle_rad, wrap_pi

RNG = np.random.default_rng(29)
EDGES = np.array([0.0, -0.0, TWO_PI, -TWO_PI, math.pi, -math.pi, np.nextafter(TWO_PI, 0.0), -np.nextafter(TWO_PI, 0.0),
                  np.nextafter(TWO_PI, 7.0), 3 * TWO_PI, -3 * TWO_PI, 1e-300, -1e-300, 5e-324, -5e-324, 1e10, -1e10,
                  1e300, -1e300, np.nan, np.inf, -np.inf, -1e-17, 1e-17])


def _bits(a):
    return np.asarray(a, dtype=np.float64).view(np.uint64)


def _numpy_mod(a):
    with np.errstate(invalid="ignore"):
        return a % TWO_PI


def _big(values):
    """``values`` padded to an array that takes the fmod path."""
    pad = max(0, MOD_BY_FMOD_FROM - len(values))
    return np.concatenate([values, RNG.uniform(-10, 10, pad)])


def test_turns_multiples_and_edges_are_numpys_remainder():
    k = np.arange(-64, 65) * TWO_PI
    values = _big(np.concatenate([EDGES, k, np.nextafter(k, np.inf), np.nextafter(k, -np.inf),
                                  RNG.uniform(-4 * np.pi, 4 * np.pi, 20000), RNG.normal(0, 1e6, 5000)]))
    with np.errstate(invalid="ignore"):
        got = mod_two_pi(values)
    assert np.array_equal(_bits(got), _bits(_numpy_mod(values)))
    # and as Python's % of each float: what the scalar path and the laws on one agent give
    want = np.array([v % TWO_PI if math.isfinite(v) else math.nan for v in values.tolist()])
    finite = np.isfinite(values)
    assert np.array_equal(_bits(got[finite]), _bits(want[finite])) and np.isnan(got[~finite]).all()


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, st.integers(MOD_BY_FMOD_FROM, 3 * MOD_BY_FMOD_FROM),
              elements=st.floats(allow_nan=True, allow_infinity=True, width=64)))
def test_any_large_array_is_numpys_remainder(values):
    with np.errstate(invalid="ignore"):
        assert np.array_equal(_bits(mod_two_pi(values)), _bits(_numpy_mod(values)))


def test_wrap_and_separation_angles_keep_their_bits_on_large_arrays():
    a = _big(np.concatenate([EDGES[np.isfinite(EDGES)], RNG.uniform(-3 * np.pi, 3 * np.pi, 4000)]))
    b = RNG.uniform(-np.pi, np.pi, len(a))
    assert np.array_equal(_bits(wrap_pi(a)), _bits((a + np.pi) % TWO_PI - np.pi))
    assert np.array_equal(_bits(separation_angle_rad(b, a)), _bits((a - b) % TWO_PI))
    # a (ticks, links) block as the recorder passes it
    block = RNG.uniform(-np.pi, np.pi, (128, 249))
    assert np.array_equal(_bits(wrap_pi(block)), _bits((block + np.pi) % TWO_PI - np.pi))


def test_small_arrays_and_floats_keep_their_own_types_and_values():
    assert isinstance(wrap_pi(3.5 * math.pi), float) and wrap_pi(3.5 * math.pi) == (4.5 * math.pi) % TWO_PI - math.pi
    small = RNG.uniform(-10, 10, 10)
    assert np.array_equal(_bits(mod_two_pi(small)), _bits(small % TWO_PI))
