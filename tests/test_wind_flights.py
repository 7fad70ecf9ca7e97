"""The issue's bar offline: cyclic-three as shipped (the standoff law, airspeed band [13, 31] m/s true)
in an 8 m/s wind from each of eight directions, judged on its worst live values.

simulate's range error "vs reports" is measured from the target's true track; the gaps are the
recorder's live gap error over the judged window (the worst tick, not a mean).
"""
from __future__ import annotations

import math
from dataclasses import replace

import pytest

from mavformation.mission import Segment, Wind, load_mission
from mavformation.report import formation_problems
from mavformation.simulate import simulate
from mavformation.wind import wind_towards

MISSION = "missions/fixed-wing/cyclic-three.yaml"


def worst_live(report: dict) -> tuple[float, float]:
    """(worst range error vs reports, worst live gap error) over the judged window."""
    rng = max(v["max"] for v in report["range_error_vs_reports_m"].values())
    return rng, report["balanced_layers"][0]["live_gap_error_deg"]


@pytest.mark.slow
@pytest.mark.parametrize("from_deg", range(0, 360, 45))
def test_an_8_mps_wind_from_any_side_holds_range_and_gaps_live(from_deg):
    m = load_mission(MISSION)
    east, north = wind_towards(8.0, from_deg)
    m = replace(m, wind=Wind(east, north), duration_s=150.0)  # engaged by 35 s; the last 40 s judged
    rep = simulate(m).report
    rng, gap = worst_live(rep)
    assert rng <= 6.0 and gap <= 3.0, (rng, gap)
    assert formation_problems(rep, m) == []


@pytest.mark.slow
def test_the_paper_law_in_the_same_wind_is_what_the_issue_measured():
    # the control: the same mission flown by (5), which knows no wind, falls apart
    m = load_mission(MISSION)
    m = replace(m, wind=Wind(*wind_towards(8.0, 270.0)), tracking=replace(m.tracking, law="paper"))
    rng, gap = worst_live(simulate(m).report)
    assert rng > 20.0 and gap > 20.0
