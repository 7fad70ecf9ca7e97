"""The target's true motion, from a mission's segments (simulation side only).

The controller never reads this: it sees only reported positions, through
:mod:`mavformation.estimation`.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from .mission import Measurement, Target
from .model import advance


def target_truth(target: Target, t_s: np.ndarray, motion_offset_s: float = 0.0
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """True (x_m, y_m, vx_mps, vy_mps) at times ``t_s``, the motion ``motion_offset_s`` in.

    After the last segment the target keeps that segment's motion: a controller that
    starts late against the SITL shim (whose clock starts first) sees no stop that
    the mission does not have. ``simulate`` ends at the mission's duration. With an
    offset, time 0 is ``motion_offset_s`` into the segments (``--starts-from``).
    """
    t_s = np.asarray(t_s, dtype=float)
    if motion_offset_s:
        t_s = t_s + motion_offset_s
    x = np.full(t_s.shape, target.start_x_m)
    y = np.full(t_s.shape, target.start_y_m)
    vx, vy = np.zeros(t_s.shape), np.zeros(t_s.shape)
    x0, y0, psi0, t0 = target.start_x_m, target.start_y_m, 0.0, 0.0
    for k, seg in enumerate(target.segments):
        if seg.heading_deg is not None:
            psi0 = np.radians(seg.heading_deg)
        rate = np.radians(seg.turn_rate_dps)
        last = k == len(target.segments) - 1
        inside = (t_s >= t0) & ((t_s < t0 + seg.duration_s) | last)
        tau = t_s[inside] - t0
        # the target's track is the same exact constant-turn arc as a UAV's
        x[inside], y[inside], psi = advance(x0, y0, psi0, seg.speed_mps, rate, tau)
        vx[inside], vy[inside] = seg.speed_mps * np.sin(psi), seg.speed_mps * np.cos(psi)
        x0, y0, psi0 = (float(v) for v in advance(x0, y0, psi0, seg.speed_mps, rate, seg.duration_s))
        t0 += seg.duration_s
    return x, y, vx, vy


def target_seed(seed: int, k: int) -> int | list[int]:
    """The noise seed of a mission's target ``k``: ``seed`` for the first (a one-target mission
    draws as it always did), ``[seed, k]`` for the others. ``simulate`` and the shim's rovers
    both draw from it, so a run and a simulation see the same reports."""
    return seed if k == 0 else [seed, k]


def per_agent(xs: Sequence[float], ys: Sequence[float], target_of: np.ndarray) -> tuple[Any, Any]:
    """One target's (x, y) as floats, or, with several, each agent's own target's as arrays."""
    if len(xs) == 1:
        return xs[0], ys[0]
    return np.asarray(xs)[target_of], np.asarray(ys)[target_of]


def target_started_at(target: Target, x_m: float, y_m: float, motion_t_s: float) -> Target:
    """``target`` moved so that, ``motion_t_s`` into its motion, it is at (x_m, y_m).

    The segments move the target the same way from any start, so only the start shifts.
    """
    x, y, _, _ = target_truth(target, np.array([motion_t_s]))
    return replace(target, start_x_m=target.start_x_m + (x_m - float(x[0])),
                   start_y_m=target.start_y_m + (y_m - float(y[0])))


def report_every_ticks(measurement: Measurement, step_s: float) -> int:
    """Ticks of ``step_s`` between two reports: 1/rate_hz, rounded to ticks."""
    return max(1, int(round(1.0 / (measurement.rate_hz * step_s))))


def report_noise(measurement: Measurement, seed: int | list[int], steps: int, step_s: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Per tick of ``step_s``: the report's noise (steps, 2) in metres and whether it is sent.

    Reports fall every 1/rate_hz (rounded to ticks), each dropped with the mission's
    dropout, the first never. ``simulate`` and the SITL shim's rover both draw from
    this, so the same seed gives both the same reports.
    """
    rng = np.random.default_rng(seed)
    every = report_every_ticks(measurement, step_s)
    noise = rng.normal(0.0, measurement.noise_m, size=(steps, 2)) if measurement.noise_m > 0 else np.zeros((steps, 2))
    reported = (np.arange(steps) % every == 0) & (rng.random(steps) >= measurement.dropout)
    reported[0] = True  # the controller needs a first report before it can steer
    return noise, reported
