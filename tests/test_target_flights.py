"""The issue's bar around a moving target, offline: cyclic-three as shipped (the standoff law, airspeed
band [13, 31] m/s true) around a car, judged on its worst live values over the judged window.

The cars are the issue's: 10 m/s turning at 3 deg/s; straight, a turn, straight again; one that
stops and starts (speed steps, the hardest case for a filter). The closest approach is over the
whole flight, against the mission's d_min.
"""
from __future__ import annotations

import math
from dataclasses import replace

import pytest

from mavformation.mission import Segment, Wind, load_mission
from mavformation.report import formation_problems
from mavformation.simulate import simulate

from test_wind_flights import MISSION, worst_live

CARS = {
    "turning": (Segment(240.0, 10.0, 60.0, 3.0),),
    "straight-turn-straight": (Segment(80.0, 10.0, 60.0, 0.0), Segment(60.0, 10.0, None, 3.0),
                               Segment(100.0, 10.0, None, 0.0)),
    "stops-and-starts": (Segment(70.0, 10.0, 60.0, 0.0), Segment(40.0, 0.0, None, 0.0),
                         Segment(60.0, 10.0, None, 0.0), Segment(70.0, 0.0, None, 0.0)),
}


def _flown(segments: tuple[Segment, ...], wind: Wind = Wind(0.0, 0.0)) -> tuple[dict, object]:
    m = load_mission(MISSION)
    m = replace(m, wind=wind, target=replace(m.target, segments=segments))
    return simulate(m).report, m


@pytest.mark.slow
@pytest.mark.parametrize("car", sorted(CARS))
def test_a_10_mps_car_in_still_air_holds_range_and_gaps_live(car):
    rep, m = _flown(CARS[car])
    rng, gap = worst_live(rep)
    assert rng <= 6.0 and gap <= 3.0, (rng, gap)
    assert rep["min_separation_m"] >= m.avoidance.d_min_m
    assert formation_problems(rep, m) == []


@pytest.mark.slow
@pytest.mark.parametrize("relative_deg", [0, 90, 270])
def test_a_5_mps_wind_and_an_8_mps_car_hold_where_the_band_allows_one_rate(relative_deg):
    """Wind with the car, or across it: drift 3 or 9.4 m/s. Against it (12-13 m/s) no rate around
    the target is inside [13, 31] for three vehicles at every bearing; `check` warns of it
    (test_standoff), and docs/wind.md gives what it flies."""
    towards = math.radians(60.0 + relative_deg)
    rep, m = _flown((Segment(240.0, 8.0, 60.0, 0.0),), Wind(5.0 * math.sin(towards), 5.0 * math.cos(towards)))
    rng, gap = worst_live(rep)
    assert rng <= 8.0 and gap <= 5.0, (rng, gap)
    assert rep["min_separation_m"] >= m.avoidance.d_min_m
