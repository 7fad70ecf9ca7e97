"""The target as the shim flies it: a ground rover reporting its position, with noise and
dropouts drawn as ``simulate`` draws them; and every system's boot age.

Imports the core's target motion and measurement schedule, and the shim's endpoint type.
"""
from __future__ import annotations

import numpy as np

from mavformation.mission import Target
from mavformation.target import report_every_ticks, report_noise, target_truth

from .network import Endpoint

# Every system has its own boot: time_boot_ms, TIMESYNC and ArduPilot's GPS_RAW_INT.time_usec
# count from it. By default vehicle k (mission order, from 0) booted 30 + 7.3 k s before the
# shim started and the target 5 s before: younger than the aircraft, as in the field.
VEHICLE_BOOT_AGE_S, VEHICLE_BOOT_STEP_S, TARGET_BOOT_AGE_S = 30.0, 7.3, 5.0


class Rover:
    """The target: a ground rover reporting its position, with noise and dropouts.

    Velocity fields are sent as 0 and the heading as unknown: nothing tells the
    controller the target's true velocity.
    """

    def __init__(self, target: Target, endpoint: Endpoint, seed: int | list[int] = 0, step_s: float | None = None,
                 duration_s: float = 0.0):
        self.target, self.ep = target, endpoint
        self.rng = np.random.default_rng(seed)
        self.period_s = 1.0 / target.measurement.rate_hz
        # within the mission's duration, the noise and dropouts simulate draws for the same seed
        self.step_s = step_s
        self.schedule: tuple[np.ndarray, np.ndarray] | None = None  # simulate's (noise, sent) per tick
        if step_s is not None and duration_s > 0:
            self.period_s = report_every_ticks(target.measurement, step_s) * step_s  # on simulate's ticks
            self.schedule = report_noise(target.measurement, seed, int(round(duration_s / step_s)), step_s)
        self.next_s = 0.0
        self.reports = 0   # reports due
        self.sent = 0      # reports sent (the rest dropped)
        self.last_sent_xy: tuple[float, float] | None = None
        self.last_report = None   # the last GLOBAL_POSITION_INT sent (a frozen lock-step world repeats it)
        self.boot_age_s = TARGET_BOOT_AGE_S
        self.stats_interval_s: float | None = None  # the shim's counters: off until asked for
        self.stats_last_s = -1e9

    def boot_s(self, t_s: float) -> float:
        return t_s + self.boot_age_s

    def position(self, t_s: float) -> tuple[float, float]:
        x, y, _, _ = target_truth(self.target, np.array([t_s]))
        return float(x[0]), float(y[0])
