"""The report's numbers rounded over arrays (metrics._rounded) are Python's ``round(v, 4)`` of
each value, bit for bit: the reports and their hashes do not move when the rounding is vectorised."""
import math
import struct

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mavformation.report.metrics import _rounded


def _python(values, digits=4):
    """The reference: the builtin, one value at a time."""
    return [round(v, digits) if math.isfinite(v) else None for v in map(float, values)]


def _same(got, want):
    """Equal as the report's JSON writes them: the bits, so -0.0 is not 0.0."""
    assert len(got) == len(want)
    for g, w in zip(got, want):
        assert (g is None and w is None) or struct.pack("<d", g) == struct.pack("<d", w), (g, w)


def _neighbours(values, steps=3):
    """Each value and the doubles a few ulps either side of it."""
    out = []
    for v in values:
        out.append(v)
        lo = hi = v
        for _ in range(steps):
            lo, hi = math.nextafter(lo, -math.inf), math.nextafter(hi, math.inf)
            out += [lo, hi]
    return np.array(out)


def test_halves_and_the_doubles_beside_them_round_as_the_builtin_does():
    # k + 1/2 in units of the fourth decimal, as decimals (most not doubles: the nearest one is on a
    # side the product may or may not keep) and as exact binary halves (0.5, 0.25 ... are doubles)
    rng = np.random.default_rng(29)
    k = np.concatenate((np.arange(-2000, 2000), rng.integers(-10**12, 10**12, 4000)))
    decimal_halves = [float(f"{n}5e-5") for n in k.tolist()]
    binary = [m / 2.0 ** e for m in range(-64, 65) for e in range(1, 12)]
    values = _neighbours(decimal_halves + binary)
    _same(_rounded(values), _python(values))
    _same(_rounded(-values), _python(-values))


def test_what_is_not_finite_is_none_and_huge_values_are_the_builtins():
    values = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, -4e-5, 4e-5, 1e300, -1e300, 2.0 ** 51 / 1e4,
                       2.0 ** 52, 9.007199254740993e11, 5e-324, -5e-324])
    _same(_rounded(values), _python(values))
    for digits in (0, 1, 2, 6, 10, -1, -3):
        _same(_rounded(values, digits), _python(values, digits))


def test_digits_past_what_a_power_of_ten_holds_round_as_the_builtin_does():
    # 10^22 is the last power of ten that is a double: tiny values at 23 digits and more
    tiny = np.random.default_rng(23).uniform(-1e-10, 1e-10, 5000)
    for digits in (22, 23, 25, 30):
        _same(_rounded(tiny, digits), _python(tiny, digits))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=0, max_size=60),
       st.integers(min_value=-2, max_value=9))
def test_any_doubles_round_as_the_builtin_does(values, digits):
    _same(_rounded(np.array(values, dtype=float), digits), _python(values, digits))


def test_a_reports_spread_of_values_rounds_as_the_builtin_does():
    rng = np.random.default_rng(7)
    values = np.concatenate((rng.normal(0, 300, 20000), rng.uniform(0, 360, 20000), rng.normal(0, 1e-3, 5000)))
    _same(_rounded(values), _python(values))
