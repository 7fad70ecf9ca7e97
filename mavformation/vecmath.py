"""Elementary functions the compiled engine's loops vectorise: its sin, cos, arctan2, arcsin,
arctan, hypot and wrap_pi in place of the C library's.

A compiled step called thirteen C-library functions and four modulos an agent, each a call that
LLVM cannot put in a vector instruction (about 13 ns each here, most of the 250-agent loop's
time). These are the same functions as a range reduction and a polynomial, without branches (both
sides of each choice computed, one kept), so that a loop over the agents runs four or eight of
them an instruction. The polynomials are Taylor series, cut where the next term is below a
thousandth of an ulp; the reductions are exact over the arguments checked for
(``_REDUCED_UP_TO``, ``_WRAP_UP_TO``). An array with any argument outside that range (or not
finite) is computed by the C library instead, whole.

Numerics: within 2 ulp of the C library's (tests/test_vecmath.py, over the ranges the laws use and
past them), no fused multiply-add, deterministic. ``wrap_pi`` is bit-equal to the laws' own
``(a + pi) % 2 pi - pi``.

Used only by compiled.py: the laws' globals ``np``, ``wrap_pi`` and ``mod_two_pi`` are rebound to
:data:`NUMPY`, :func:`wrap_pi` and :func:`mod_two_pi` before numba compiles them. Called from
Python, each function is numpy's.
"""
from __future__ import annotations

import math
import types
from decimal import Decimal, getcontext
from typing import Any

import numpy as np
from numba import types as nbtypes
from numba.extending import overload, register_jitable

from .laws import geometry
from .laws.geometry import TWO_PI

getcontext().prec = 50
_PI = Decimal("3.14159265358979323846264338327950288419716939937510")


def _split(value: Decimal, bits: int) -> float:
    """``value`` cut to its first ``bits`` significant bits: k times it is exact for k < 2^(53 - bits)."""
    mantissa, exponent = math.frexp(float(value))
    return math.ldexp(math.floor(mantissa * 2.0 ** bits) / 2.0 ** bits, exponent)


# pi/2 in three parts (Cody and Waite): x - k (P1 + P2 + P3) with each k P exact for k < 2^20
P1 = _split(_PI / 2, 33)
P2 = _split(_PI / 2 - Decimal(P1), 33)
P3 = float(_PI / 2 - Decimal(P1) - Decimal(P2))
TWO_OVER_PI = float(2 / _PI)
PI = float(_PI)
HALF_PI = float(_PI / 2)
SIXTH_PI = float(_PI / 6)
SQRT3 = float(Decimal(3).sqrt())
TAN_PI_12 = float(2 - Decimal(3).sqrt())
# the reductions' range: k < 2^20 quarter turns for sin and cos; wrap_pi's k in {-2, ..., 1}
_REDUCED_UP_TO = 2.0 ** 19
_WRAP_UP_TO = 2.0 * TWO_PI

# Taylor coefficients: sin r = r + r^3 S1 + ..., cos r = 1 + r^2 C1 + ... on |r| <= pi/4, atan u =
# u + u^3 A1 + ... on |u| <= tan(pi/12); the first term left out is at most 2e-19 of the value
S1, S2, S3, S4, S5, S6, S7, S8 = ((-1.0) ** k / math.factorial(2 * k + 1) for k in range(1, 9))
C1, C2, C3, C4, C5, C6, C7, C8, C9 = ((-1.0) ** k / math.factorial(2 * k) for k in range(1, 10))
(A1, A2, A3, A4, A5, A6, A7, A8, A9, A10, A11, A12, A13, A14) = ((-1.0) ** k / (2 * k + 1) for k in range(1, 15))


@register_jitable(inline="always")
def _sin_poly(r: float) -> float:
    z = r * r
    return r + r * z * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * (S6 + z * (S7 + z * S8)))))))


@register_jitable(inline="always")
def _cos_poly(r: float) -> float:
    z = r * r
    return 1.0 + z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * (C6 + z * (C7 + z * (C8 + z * C9))))))))


@register_jitable(inline="always")
def _quarter(x: float) -> tuple[float, float]:
    """(r, q): x = r + k pi/2 with |r| <= pi/4 and q = k mod 4, as a float (no integer conversion,
    which LLVM leaves undefined for NaN)."""
    k = np.rint(x * TWO_OVER_PI)
    r = ((x - k * P1) - k * P2) - k * P3
    k4 = np.rint(k * 0.25)
    return r, k - 4.0 * (k4 - 1.0 if k4 > k * 0.25 else k4)  # k mod 4, floor as in _wrap1


@register_jitable(inline="always")
def _sin1(x: float) -> float:
    r, q = _quarter(x)
    s, c = _sin_poly(r), _cos_poly(r)
    v = c if (q == 1.0 or q == 3.0) else s
    return -v if q >= 2.0 else v


@register_jitable(inline="always")
def _cos1(x: float) -> float:
    r, q = _quarter(x)
    s, c = _sin_poly(r), _cos_poly(r)
    v = s if (q == 1.0 or q == 3.0) else c
    return -v if (q == 1.0 or q == 2.0) else v


@register_jitable(inline="always")
def _atan01(t: float) -> float:
    """atan t for 0 <= t <= 1: atan t = pi/6 + atan((t sqrt3 - 1) / (t + sqrt3)) above tan(pi/12)."""
    far = t > TAN_PI_12
    w = (t * SQRT3 - 1.0) / (t + SQRT3)  # computed either way: a division under a branch is not vectorised
    u = w if far else t
    z = u * u
    p = A1 + z * (A2 + z * (A3 + z * (A4 + z * (A5 + z * (A6 + z * (A7 + z * (
        A8 + z * (A9 + z * (A10 + z * (A11 + z * (A12 + z * (A13 + z * A14))))))))))))
    a = u + u * z * p
    return SIXTH_PI + a if far else a


@register_jitable(inline="always")
def _atan2_1(y: float, x: float) -> float:
    ax, ay = abs(x), abs(y)
    lo, hi = min(ax, ay), max(ax, ay)
    a = _atan01(lo / (hi if hi > 0.0 else 1.0))
    a = HALF_PI - a if ay > ax else a
    a = PI - a if math.copysign(1.0, x) < 0.0 else a  # x = -0.0 too, as the C library
    return math.copysign(a, y)


@register_jitable(inline="always")
def _asin1(x: float) -> float:
    return _atan2_1(x, math.sqrt((1.0 - x) * (1.0 + x)))


@register_jitable(inline="always")
def _hypot1(y: float, x: float) -> float:
    return math.sqrt(x * x + y * y)


@register_jitable(inline="always")
def _wrap1(a: float) -> float:
    """(a + pi) % 2 pi - pi for |a + pi| < 4 pi, bit for bit. There k 2 pi is exact, so s - k 2 pi is
    fmod's exact remainder. A quotient rounded up onto an integer makes k one too many (never one
    too few: rounding is monotonic), mended by adding 2 pi, one rounding as in Python's %."""
    s = a + PI
    q = s / TWO_PI
    k = np.rint(q)
    k = k - 1.0 if k > q else k  # floor(q); numba's np.floor is a call, rint an instruction
    r = s - k * TWO_PI
    r = r + TWO_PI if r < 0.0 else r
    return r - PI


# the argument checks: False sends the whole array to the C library
@register_jitable(inline="always")
def _fits_turn(x: float) -> bool:
    return abs(x) <= _REDUCED_UP_TO  # False for NaN


@register_jitable(inline="always")
def _fits_wrap(a: float) -> bool:
    return abs(a + PI) < _WRAP_UP_TO


@register_jitable(inline="always")
def _fits_unit(x: float) -> bool:
    return abs(x) <= 1.0


@register_jitable(inline="always")
def _fits_finite(x: float) -> bool:
    return abs(x) < math.inf


@register_jitable(inline="always")
def _fits_pair(y: float, x: float) -> bool:
    m = max(abs(x), abs(y))
    return m < 1e150 and (m > 1e-150 or m == 0.0)  # squares that neither overflow nor go subnormal


# Called from Python these are numpy's; numba compiles the overloads below in their place
def sin(x: Any) -> Any:
    return np.sin(x)


def cos(x: Any) -> Any:
    return np.cos(x)


def arcsin(x: Any) -> Any:
    return np.arcsin(x)


def arctan(x: Any) -> Any:
    return np.arctan(x)


def arctan2(y: Any, x: Any) -> Any:
    return np.arctan2(y, x)


def hypot(y: Any, x: Any) -> Any:  # named as arctan2's: one overload serves both
    return np.hypot(y, x)


def wrap_pi(angle_rad: Any) -> Any:
    return geometry.wrap_pi(angle_rad)


def mod_two_pi(angle_rad: Any) -> Any:
    return geometry.mod_two_pi(angle_rad)


def _unary(fast: Any, fits: Any, exact: Any) -> Any:
    """numba overload for one argument: a float, or an array of any shape (a new array)."""
    def typer(x):  # numba: the typer's and each impl's signatures must match, annotations too
        if isinstance(x, nbtypes.Float):
            return lambda x: fast(x) if fits(x) else exact(x)
        if isinstance(x, nbtypes.Array) and isinstance(x.dtype, nbtypes.Float):
            def array(x):
                flat = np.ascontiguousarray(x).reshape(x.size)
                out = np.empty(x.size)
                bad = 0
                for i in range(x.size):
                    v = flat[i]
                    out[i] = fast(v)
                    bad |= not fits(v)
                if bad:
                    for i in range(x.size):
                        out[i] = exact(flat[i])
                return out.reshape(x.shape)
            return array
        return None
    return typer


def _binary(fast: Any, exact: Any) -> Any:
    """numba overload for two arguments: floats or arrays of one shape, or an array and a float."""
    def pairs(fy, fx):  # flat arrays of one size
        out = np.empty(fy.size)
        bad = 0
        for i in range(fy.size):
            out[i] = fast(fy[i], fx[i])
            bad |= not _fits_pair(fy[i], fx[i])
        if bad:
            for i in range(fy.size):
                out[i] = exact(fy[i], fx[i])
        return out
    pairs = register_jitable(**_OPTIONS)(pairs)

    def typer(y, x):  # unannotated, as _unary's
        ya = isinstance(y, nbtypes.Array) and isinstance(y.dtype, nbtypes.Float) and y.ndim > 0
        xa = isinstance(x, nbtypes.Array) and isinstance(x.dtype, nbtypes.Float) and x.ndim > 0
        yf, xf = isinstance(y, nbtypes.Float), isinstance(x, nbtypes.Float)
        if yf and xf:
            return lambda y, x: fast(y, x) if _fits_pair(y, x) else exact(y, x)
        if ya and xa:
            def both(y, x):
                if y.shape != x.shape:
                    raise ValueError("vecmath: arrays of different shapes")
                return pairs(np.ascontiguousarray(y).reshape(y.size),
                             np.ascontiguousarray(x).reshape(x.size)).reshape(y.shape)
            return both
        if ya and xf:
            return lambda y, x: pairs(np.ascontiguousarray(y).reshape(y.size), np.full(y.size, x)).reshape(y.shape)
        if yf and xa:
            return lambda y, x: pairs(np.full(x.size, y), np.ascontiguousarray(x).reshape(x.size)).reshape(x.shape)
        return None
    return typer


@register_jitable(inline="always")
def _libm_atan2(y: float, x: float) -> float:
    return math.atan2(y, x)


@register_jitable(inline="always")
def _libm_hypot(y: float, x: float) -> float:
    return math.hypot(y, x)


@register_jitable(inline="always")
def _libm_sin(x: float) -> float:
    return math.sin(x)


@register_jitable(inline="always")
def _libm_cos(x: float) -> float:
    return math.cos(x)


@register_jitable(inline="always")
def _libm_asin(x: float) -> float:
    return math.asin(x) if abs(x) <= 1.0 else math.nan  # numpy's nan, not math's exception


@register_jitable(inline="always")
def _atan1(x: float) -> float:
    return _atan2_1(x, 1.0)


@register_jitable(inline="always")
def _libm_atan(x: float) -> float:
    return math.atan(x)


@register_jitable(inline="always")
def _libm_wrap(a: float) -> float:
    return (a + PI) % TWO_PI - PI


@register_jitable(inline="always")
def _mod_turn(a: float) -> float:
    return a % TWO_PI   # numba's float modulo is Python's, as the laws' numpy one is


@register_jitable(inline="always")
def _fits_any(a: float) -> bool:
    return True


# error_model "numpy": a division needs no zero check, which would keep the loop from vectorising
_OPTIONS: Any = {"error_model": "numpy"}
overload(sin, jit_options=_OPTIONS)(_unary(_sin1, _fits_turn, _libm_sin))
overload(cos, jit_options=_OPTIONS)(_unary(_cos1, _fits_turn, _libm_cos))
overload(arcsin, jit_options=_OPTIONS)(_unary(_asin1, _fits_unit, _libm_asin))
overload(arctan, jit_options=_OPTIONS)(_unary(_atan1, _fits_finite, _libm_atan))
overload(wrap_pi, jit_options=_OPTIONS)(_unary(_wrap1, _fits_wrap, _libm_wrap))
overload(mod_two_pi, jit_options=_OPTIONS)(_unary(_mod_turn, _fits_any, _mod_turn))
overload(arctan2, jit_options=_OPTIONS)(_binary(_atan2_1, _libm_atan2))
overload(hypot, jit_options=_OPTIONS)(_binary(_hypot1, _libm_hypot))


class _Numpy(types.ModuleType):
    """numpy with the functions above in place of its own: what ``np`` is in the compiled laws."""

    def __getattr__(self, name: str) -> Any:
        return getattr(np, name)


NUMPY = _Numpy("mavformation.vecmath.numpy")
NUMPY.sin, NUMPY.cos, NUMPY.arcsin, NUMPY.arctan = sin, cos, arcsin, arctan  # type: ignore[attr-defined]
NUMPY.arctan2, NUMPY.hypot = arctan2, hypot  # type: ignore[attr-defined]


def twins() -> dict[int, Any]:
    """What compiled.jitted puts in place of a law's global, by the global's id: numpy,
    geometry.wrap_pi and geometry.mod_two_pi (whose numpy-array test numba would not compile)."""
    return {id(np): NUMPY, id(geometry.wrap_pi): wrap_pi, id(geometry.mod_two_pi): mod_two_pi}
