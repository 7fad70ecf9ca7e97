"""The wind and each vehicle's air velocity as the controller knows them (the standoff law's inputs).

The autopilot's own estimate comes first (ArduPilot's WIND, PX4's WIND_COV: the EKF has
the airspeed sensor, the IMU and the GPS). Where it is missing, stale (older than
``WIND_STALE_S``) or absurd (not finite, or faster than the vehicle's own airspeed: no
heading would then hold an orbit, and no estimator should say so), the controller's own
estimate takes over: ground velocity less the true airspeed along the nose's heading,
averaged over the vehicles that said both (estimation.WindEstimator). Each fallback is
said once per vehicle, and the report counts which source flew each tick.

The air velocity the law needs is then ground velocity less wind: its direction the
heading, its length the true airspeed. It is consistent with the wind by construction,
whichever source it came from.
"""
from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Sequence

import numpy as np

from ..estimation import WindEstimator
from ..mav.vehicle import Vehicle
from ..mission import Mission
from .lead import AirspeedLead

WIND_STALE_S = 5.0   # ArduPilot streams WIND at 1-4 Hz; five seconds without one is a gap
AUTOPILOT, OWN = "autopilot", "own estimate"


class AirSense:
    """One per flight: :meth:`sense` each tick; :meth:`summary` for the report."""

    def __init__(self, mission: Mission, warn: Callable[[str], None]):
        self.eas2tas = np.array([v.airframe.eas2tas for v in mission.vehicles])
        self.ids = mission.vehicle_ids
        self.lead = AirspeedLead(len(mission.vehicles), mission.tracking.airspeed_tau_s, mission.tracking.lead_learn_s)
        self.own = WindEstimator()
        self.sources: Counter[str] = Counter()
        self.warn = warn
        self._said: set[int] = set()
        self._sum = np.zeros(2)
        self.latest: tuple[float, float, str] | None = None  # this tick's wind (east, north) and source

    def sense(self, vs: Sequence[Vehicle], now_s: float, ground_e: np.ndarray, ground_n: np.ndarray,
              indicated_mps: np.ndarray) -> tuple[float, float, np.ndarray, np.ndarray]:
        """(wind east, wind north, each vehicle's air heading, true airspeed) this tick."""
        true_mps = indicated_mps * self.eas2tas
        nose = np.array([math.nan if v.attitude is None else v.attitude.yaw_rad for v in vs])
        own = self.own.update(now_s, ground_e, ground_n, true_mps, nose)
        reported = [self._usable(v, now_s, float(true_mps[k])) for k, v in enumerate(vs)]
        winds = [w for w in reported if w is not None]
        if winds:
            we, wn = (float(c) for c in np.mean(winds, axis=0))
            source = AUTOPILOT
        else:
            we, wn = own
            source = OWN
        self.sources[source] += 1
        self.latest = (float(we), float(wn), source)
        self._sum += (we, wn)
        air_e, air_n = ground_e - we, ground_n - wn
        return we, wn, np.arctan2(air_e, air_n), np.hypot(air_e, air_n)

    def _usable(self, v: Vehicle, now_s: float, true_mps: float) -> tuple[float, float] | None:
        """The vehicle's own wind if fresh and sane, else None (said once)."""
        w = v.wind
        why = None
        if w is None:
            why = "sends no wind estimate"
        elif now_s - w[0] > WIND_STALE_S:
            why = f"its wind estimate is {now_s - w[0]:.0f} s old"
        elif not (math.isfinite(w[1]) and math.isfinite(w[2])):
            why = "its wind estimate is not a number"
        elif math.isfinite(true_mps) and math.hypot(w[1], w[2]) >= true_mps:
            why = f"its wind estimate ({math.hypot(w[1], w[2]):.1f} m/s) is faster than its airspeed"
        if why is None:
            self._said.discard(v.sysid)
            assert w is not None
            return w[1], w[2]
        if v.sysid not in self._said:
            self._said.add(v.sysid)
            self.warn(f"vehicle {v.sysid}: {why}; the wind is the controller's own estimate")
        return None

    def summary(self) -> dict:
        """The report's ``wind_estimate`` (which source flew how many ticks, and the mean wind flown
        by) and, where it was learned, each vehicle's ``airspeed_lead_s`` at the end."""
        ticks = sum(self.sources.values())
        if not ticks:
            return {}
        mean = self._sum / ticks
        lead = ({"airspeed_lead_s": {str(vid): round(float(t), 3) for vid, t in zip(self.ids, self.lead.lead_s)}}
                if self.lead.learn_s > 0 else {})
        return {"wind_estimate": {"source_ticks": dict(self.sources),
                                  "mean_east_mps": round(float(mean[0]), 3), "mean_north_mps": round(float(mean[1]), 3)},
                **lead}
