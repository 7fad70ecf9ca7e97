"""Angles and positions shared by the laws: eqs. (1), (3), (11), (12)."""
from __future__ import annotations

import math
from typing import Any, Union, overload

import numpy as np
from numpy.typing import ArrayLike

TWO_PI = 2.0 * np.pi
# per-agent values, or one value for every agent (numpy broadcasts either)
Values = Union[np.ndarray, float]


# from this many elements mod_two_pi takes C's fmod: below it, a call's own cost is most of the time
MOD_BY_FMOD_FROM = 1024


@overload
def mod_two_pi(angle_rad: float) -> float: ...
@overload
def mod_two_pi(angle_rad: np.ndarray) -> np.ndarray: ...
def mod_two_pi(angle_rad: Values) -> Values:
    """``angle_rad % 2 pi``, in [0, 2 pi), the same to the bit.

    numpy's float modulo is a scalar loop (22 ns an element here, most of the recorder's angle
    work at 250 agents); C's fmod is exact and vectorised, and Python's modulo of a positive
    divisor is fmod's remainder with one turn added where it is negative (+0.0 where it is zero:
    -0.0 + 0.0 is +0.0). Small arrays and single values keep numpy's and Python's own.
    """
    if not isinstance(angle_rad, np.ndarray) or angle_rad.size < MOD_BY_FMOD_FROM:
        return angle_rad % TWO_PI
    turn = np.fmod(angle_rad, TWO_PI)
    turn += TWO_PI * (turn < 0.0)
    return turn


@overload
def wrap_pi(angle_rad: float) -> float: ...
@overload
def wrap_pi(angle_rad: np.ndarray) -> np.ndarray: ...
def wrap_pi(angle_rad: Values) -> Values:
    """Wrap angles to [-pi, pi)."""
    return mod_two_pi(angle_rad + np.pi) - np.pi


def compass_bearing_rad(from_x_m: Values, from_y_m: Values, to_x_m: ArrayLike, to_y_m: ArrayLike) -> np.ndarray:
    """Compass bearing (clockwise from north) of ``to`` seen from ``from``."""
    bearing: np.ndarray = np.arctan2(np.asarray(to_x_m) - from_x_m, np.asarray(to_y_m) - from_y_m)
    return bearing


def eta_rad(heading_rad: ArrayLike, bearing_from_target_rad: Values) -> np.ndarray:
    """Eq. (1): angle between the velocity and the normal to the line of sight.

    With the compass bearing alpha from the target to the UAV,
    eta = wrap(psi - alpha - pi/2); eta = 0 flies a clockwise orbit.
    """
    eta: np.ndarray = np.asarray(heading_rad) - bearing_from_target_rad - np.pi / 2
    return wrap_pi(eta)


@overload
def target_speed_heading(vx_mps: float, vy_mps: float) -> tuple[float, float]: ...
@overload
def target_speed_heading(vx_mps: np.ndarray, vy_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...
@overload
def target_speed_heading(vx_mps: Values, vy_mps: Values) -> tuple[Values, Values]: ...
def target_speed_heading(vx_mps: Values, vy_mps: Values) -> tuple[Values, Values]:
    """Eq. (3): target speed and compass heading from east/north velocity (one target, or one per seed).

    Per seed (arrays) by the same ``math`` functions, element by element: numpy's hypot
    and arctan2 differ from math's in the last bit, and a batched run must equal the serial.
    """
    if isinstance(vx_mps, np.ndarray) and isinstance(vy_mps, np.ndarray):
        vx, vy = vx_mps.ravel().tolist(), vy_mps.ravel().tolist()
        return (np.array(list(map(math.hypot, vx, vy))).reshape(vx_mps.shape),
                np.array(list(map(math.atan2, vx, vy))).reshape(vx_mps.shape))
    return math.hypot(float(vx_mps), float(vy_mps)), math.atan2(float(vx_mps), float(vy_mps))


def at(values: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``values[idx]`` along the agent axis: values (n,) or per seed (S, n).

    A batched run stacks its seeds on a leading axis. Shared indices (L,) read every seed
    alike; per-seed indices (S, L) are flat, into the raveled (S, n) values (seed s's agent
    k is s n + k): made once per plan, they make a tick's gather one ``take``.
    """
    if idx.ndim == 1:  # a single run's (n,) values: plain indexing, a third of the Ellipsis' cost
        return values[idx] if values.ndim == 1 else values[..., idx]
    return np.take(values, idx)


def virtual_agent_xy(x_j_m: ArrayLike, y_j_m: ArrayLike, target_x_m: float, target_y_m: float,
                     orbit_i_m: ArrayLike, orbit_j_m: Values) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (11): agent j projected through the target onto agent i's orbit."""
    scale = np.asarray(orbit_i_m) / orbit_j_m
    return (target_x_m + scale * (np.asarray(x_j_m) - target_x_m),
            target_y_m + scale * (np.asarray(y_j_m) - target_y_m))


def relative_bearing_rad(x_i_m: Values, y_i_m: Values, heading_i_rad: ArrayLike,
                         x_j_m: ArrayLike, y_j_m: ArrayLike) -> np.ndarray:
    """Eq. (12): bearing of j from i, counter-clockwise from i's velocity.

    theta_i = pi/2 - psi_i is the math angle of the velocity; result in [-pi, pi).
    """
    line_of_sight = np.arctan2(np.asarray(y_j_m) - y_i_m, np.asarray(x_j_m) - x_i_m)
    bearing: np.ndarray = line_of_sight - (np.pi / 2 - np.asarray(heading_i_rad))
    return wrap_pi(bearing)


def separation_angle_rad(bearing_from_rad: Values, bearing_to_rad: np.ndarray) -> np.ndarray:
    """Angle at the target from one agent to another in the direction of travel.

    Agents orbit clockwise, so the angle is the compass-bearing increase, in [0, 2 pi).
    """
    angle: np.ndarray = mod_two_pi(bearing_to_rad - bearing_from_rad)
    return angle
