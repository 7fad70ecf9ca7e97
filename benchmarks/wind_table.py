"""The wind-by-target-speed table of docs/wind.md: cyclic-three offline, fixed airspeed
against the airspeed band, each cell one simulate (seed 0) judged on its worst live values.

    python benchmarks/wind_table.py [--smoke]

Wind from the west (the air moving east), the target heading 060 as shipped: their drift
|w - v_t| is near its largest for each pair. Range error against the true target over the
judged window; gaps: the worst live gap error; saturation: the largest share of ticks on the
roll limit. "refused": `check` would refuse the mission (no margin, or bank past the limit).
"room": what the band leaves for one rate around the target at the ring's worst bearing
(mission.ring_room_rps, the check's own, in m/s along the 100 m orbit); under 0 the spacing must ripple.
"""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mavformation.mission import (MissionError, Segment, Wind, _check_drift, _Node, load_mission,  # noqa: E402
                                  ring_room_rps)
from mavformation.simulate import simulate  # noqa: E402

MISSION = Path(__file__).resolve().parents[1] / "missions/fixed-wing/cyclic-three.yaml"


def cell(wind_mps: float, target_mps: float, band: bool, duration_s: float) -> str:
    m = load_mission(MISSION)
    vehicles = m.vehicles if band else tuple(replace(v, airspeed_band_mps=None) for v in m.vehicles)
    target = replace(m.target, segments=(Segment(duration_s, target_mps, 60.0, 0.0),))
    m = replace(m, vehicles=vehicles, target=target, wind=Wind(wind_mps, 0.0), duration_s=duration_s)
    refused = ""
    try:
        _check_drift(_Node(m.source, "", {}), m.wind, (m.target,), m.vehicles, m.tracking)
    except MissionError:
        refused = " (refused)"
    rep = simulate(m).report
    rng = max(v["max"] for v in rep["range_error_vs_reports_m"].values())
    gap = rep["balanced_layers"][0]["live_gap_error_deg"]
    sat = max(rep["saturated_share"].values())
    return f"{rng:.1f} m, {gap:.1f} deg, {100 * sat:.0f} %{refused}"


def room_mps(wind_mps: float, target_mps: float) -> float:
    """The band's room for one rate, at this cell's drift (west wind, target heading 060)."""
    m = load_mission(MISSION)
    drift = math.hypot(wind_mps - target_mps * math.sin(math.radians(60.0)), -target_mps * math.cos(math.radians(60.0)))
    return m.vehicles[0].orbit_m * ring_room_rps(list(m.vehicles), drift)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--smoke", action="store_true", help="one cell, a short flight (CI)")
    a = p.parse_args()
    if a.smoke:
        print(cell(5.0, 1.5, True, 80.0))
        return
    print("| wind m/s | target m/s | fixed 20 m/s: range, gaps, on roll limit | band 13-31: range, gaps, on roll limit | room m/s |")
    print("|---:|---:|---|---|---:|")
    for wind in (0.0, 5.0, 8.0):
        for target in (1.5, 5.0, 10.0):
            print(f"| {wind:g} | {target:g} | {cell(wind, target, False, 240.0)} | {cell(wind, target, True, 240.0)} "
                  f"| {room_mps(wind, target):.1f} |", flush=True)


if __name__ == "__main__":
    main()
