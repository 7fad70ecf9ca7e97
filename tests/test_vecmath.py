"""The compiled engine's vectorised elementary functions (vecmath.py) against the C library's.

The reference is Python's ``math`` (the C library, correctly rounded or nearly), element by
element; the bound is 2 ulp over the ranges the laws use and past them. Arguments the reductions
are not exact for (huge, NaN, inf, |x| > 1 for asin) must come out as the C library's, bit for bit.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

numba = pytest.importorskip("numba", reason="vecmath is compiled by numba (pip install 'mavformation[fast]')")
from mavformation import vecmath  # noqa: E402  (needs numba)

pytestmark = pytest.mark.xdist_group("compiled")

ONE = {name: numba.njit(error_model="numpy")(f) for name, f in {
    "sin": lambda a: vecmath.sin(a), "cos": lambda a: vecmath.cos(a), "arcsin": lambda a: vecmath.arcsin(a),
    "arctan": lambda a: vecmath.arctan(a), "wrap_pi": lambda a: vecmath.wrap_pi(a)}.items()}
TWO = {name: numba.njit(error_model="numpy")(f) for name, f in {
    "arctan2": lambda y, x: vecmath.arctan2(y, x), "hypot": lambda x, y: vecmath.hypot(x, y)}.items()}
LIBM = {"sin": math.sin, "cos": math.cos, "arcsin": math.asin, "arctan": math.atan, "arctan2": math.atan2,
        "hypot": math.hypot}


def _ulps(got: np.ndarray, want: np.ndarray) -> float:
    return float(np.max(np.abs(got - want) / np.spacing(np.maximum(np.abs(want), 1e-300))))


def _libm(name: str, *args: np.ndarray) -> np.ndarray:
    return np.array([LIBM[name](*v) for v in zip(*(a.tolist() for a in args))])


RNG = np.random.default_rng(20261225)
ANGLES = np.concatenate([RNG.uniform(-4 * np.pi, 4 * np.pi, 20000), RNG.uniform(-1e5, 1e5, 5000),
                         np.arange(-16, 17) * (np.pi / 4), np.nextafter(np.arange(-8, 9) * (np.pi / 2), np.inf),
                         [0.0, -0.0, 1e-300, -1e-300, 5e-324, 1e-8]])


@pytest.mark.parametrize("name", ["sin", "cos"])
def test_sin_and_cos_are_within_two_ulp_of_the_c_library(name):
    got, want = ONE[name](ANGLES), _libm(name, ANGLES)
    near_zero = np.abs(want) < 1e-12  # at a root of cos the ulp is of the argument's error, not the value
    assert _ulps(got[~near_zero], want[~near_zero]) <= 2.0
    assert np.max(np.abs(got[near_zero] - want[near_zero])) <= 1e-15


def test_arctan2_is_within_two_ulp_every_quadrant_and_signed_zero():
    y = np.concatenate([RNG.uniform(-500, 500, 20000), RNG.normal(0, 1e-6, 2000), [0.0, -0.0, 0.0, -0.0, 3.0, -3.0]])
    x = np.concatenate([RNG.uniform(-500, 500, 20000), RNG.normal(0, 1e6, 2000), [0.0, 0.0, -0.0, -0.0, 0.0, -0.0]])
    got, want = TWO["arctan2"](y, x), _libm("arctan2", y, x)
    assert _ulps(got, want) <= 2.0
    assert np.array_equal(np.copysign(1.0, got[-6:]), np.copysign(1.0, want[-6:]))  # +-0 and +-pi as the C library


def test_arcsin_arctan_and_hypot_are_within_two_ulp():
    u = np.concatenate([RNG.uniform(-1, 1, 20000), [-1.0, 1.0, 0.0, -0.0, np.nextafter(1.0, 0), 1e-10]])
    assert _ulps(ONE["arcsin"](u), _libm("arcsin", u)) <= 2.0
    t = np.concatenate([RNG.standard_cauchy(20000), [0.0, -0.0, 1.0, -1.0, 2 - math.sqrt(3), 1e300]])
    assert _ulps(ONE["arctan"](t), _libm("arctan", t)) <= 2.0
    a, b = RNG.uniform(-3000, 3000, 20000), RNG.uniform(-3000, 3000, 20000)
    assert _ulps(TWO["hypot"](a, b), _libm("hypot", a, b)) <= 1.0


def test_wrap_pi_is_the_laws_own_modulo_bit_for_bit():
    a = np.concatenate([RNG.uniform(-3.5 * np.pi, 2.5 * np.pi, 50000),
                        np.nextafter(np.arange(-3, 3) * np.pi, np.inf), np.nextafter(np.arange(-3, 3) * np.pi, -np.inf),
                        np.arange(-3, 3) * np.pi, [0.0, -0.0, 1e-300]])
    want = (a + np.pi) % (2.0 * np.pi) - np.pi
    assert np.array_equal(ONE["wrap_pi"](a), want)
    assert np.array_equal(np.array([ONE["wrap_pi"](float(v)) for v in a[-40:]]), want[-40:])  # scalars too


@pytest.mark.parametrize("name, args", [
    ("sin", [1e6, 3.0]), ("cos", [np.inf, 1.0]), ("sin", [np.nan, 0.5]),
    ("arcsin", [1.5, 0.5]), ("arctan", [np.nan, 2.0]), ("wrap_pi", [40.0, 1.0]),
])
def test_an_argument_the_reduction_is_not_exact_for_sends_the_array_to_the_c_library(name, args):
    a = np.array(args)
    with np.errstate(invalid="ignore"):
        want = {"sin": np.sin, "cos": np.cos, "arcsin": np.arcsin, "arctan": np.arctan,
                "wrap_pi": lambda v: (v + np.pi) % (2.0 * np.pi) - np.pi}[name](a)
    np.testing.assert_array_equal(ONE[name](a), want)


def test_arrays_of_any_shape_and_a_float_beside_an_array():
    grid = RNG.uniform(-3, 3, (7, 11))
    np.testing.assert_allclose(ONE["cos"](grid), np.cos(grid), rtol=3e-16, atol=0)
    assert ONE["cos"](grid).shape == (7, 11)
    np.testing.assert_allclose(TWO["arctan2"](grid, 2.0), np.arctan2(grid, 2.0), rtol=5e-16, atol=0)
    np.testing.assert_allclose(TWO["hypot"](3.0, grid[:, 2]), np.hypot(3.0, grid[:, 2]), rtol=3e-16, atol=0)
    assert ONE["sin"](0.5) == pytest.approx(math.sin(0.5), rel=3e-16)
    with pytest.raises(ValueError, match="different shapes"):
        TWO["hypot"](grid, grid[0])


def test_called_from_python_they_are_numpys():
    a = RNG.uniform(-3, 3, 50)
    assert np.array_equal(vecmath.arctan2(a, a[::-1]), np.arctan2(a, a[::-1]))
    assert np.array_equal(vecmath.wrap_pi(a * 3), (a * 3 + np.pi) % (2.0 * np.pi) - np.pi)
