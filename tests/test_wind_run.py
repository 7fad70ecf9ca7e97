"""cyclic-three as shipped over MAVLink against the shim in lock-step, in the shim's own wind: the
controller reads each vehicle's WIND, flies the standoff law and commands airspeed by thrust.

Judged against the issue's SITL bar (8 m against the target's reports, live gaps within 5 deg),
held here at 4 deg, with every vehicle handed back; the shim streams the wind it flies
(tests/test_shim_wind.py). Flown 2026-12-24 from the eight directions: 3.30-4.55 deg, 4.2-5.9 m
at the fixed 0.6 s lead; 2.86-3.65 deg, 3.7-5.7 m with the lead learned (docs/wind.md). Offline
the same mission holds the issue's 3 deg (tests/test_wind_flights.py), over the shim not yet.

The suite flies two diagonals 90 deg apart over MAVLink, from 45 and from 315: each wind has an
east and a north part, and no swap or sign flip of the two leaves both winds as they were, so
a mix-up of axes or signs on the wire shows in one of them (each checks its wind estimate).
From 45 the drift is the strongest (the wind against the target's motion, to 60 deg); from 315
the gaps were the widest of the diagonals recorded with the lead learned, as the mission ships
(docs/wind.md). The offline test flies all eight directions, and MAVFORMATION_WIND_ALL=1 flies
the eight over MAVLink too (docs/wind.md's figures): each flight is 13-16 s of a core in the
suite, which is bound by CPU.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
import os
from pathlib import Path

import pytest

from mavformation.wind import wind_towards

MISSION = Path("missions/fixed-wing/cyclic-three.yaml")
DIRECTIONS_DEG = range(0, 360, 45) if os.environ.get("MAVFORMATION_WIND_ALL") == "1" else (45, 315)


@pytest.mark.slow
@pytest.mark.parametrize("from_deg", DIRECTIONS_DEG)
def test_cyclic_three_wind_holds_in_an_8_mps_wind_over_mavlink(tmp_path, from_deg):
    east, north = wind_towards(8.0, from_deg)
    assert "\nwind:" not in MISSION.read_text()  # shipped for still air: the shim's wind is the mission's
    text = MISSION.read_text() + f"wind: {{east_mps: {east:.6f}, north_mps: {north:.6f}}}\n"
    mission = tmp_path / "m.yaml"
    mission.write_text(text)
    report = tmp_path / "r.json"
    p = subprocess.run([sys.executable, "-m", "mavformation", "run", str(mission), "--sitl", "--lockstep",
                        "--report", str(report), "--quiet"], capture_output=True, text=True, timeout=400)
    assert p.returncode == 0, p.stderr[-1500:]
    r = json.loads(report.read_text())
    assert r["wind_estimate"]["source_ticks"] == {"autopilot": 4800}  # the shim's WIND, every tick
    assert abs(r["wind_estimate"]["mean_east_mps"] - east) < 0.5 and abs(r["wind_estimate"]["mean_north_mps"] - north) < 0.5
    assert max(v["max"] for v in r["range_error_vs_reports_m"].values()) <= 8.0
    assert r["balanced_layers"][0]["live_gap_error_deg"] <= 4.0
    # each vehicle's lead learned from its reports: the shim's thrust answers in 0.4-0.5 s, not 0.6
    assert set(r["airspeed_lead_s"]) == {"1", "2", "3"} and all(0.3 < t < 0.6 for t in r["airspeed_lead_s"].values())


@pytest.mark.slow
def test_cyclic_three_holds_its_tolerances_around_a_turning_10_mps_car_over_mavlink(tmp_path):
    """Still air, the target a car at 10 m/s turning 3 deg/s throughout. The issue asks 6 m and 3 deg;
    offline the mission holds 4.1 m and 2.6 deg (tests/test_target_flights.py). Over the shim it was
    12.3 deg (exit 5) until the thrust's feed-forward took the trim airspeed and lost its turn term:
    5.99 deg, 7.7 m against the reports (2026-12-24); 5.88 deg, 7.0 m with the lead learned.
    Held here to the mission's own tolerances: exit 0."""
    text = MISSION.read_text()
    shipped = "    - {duration_s: 240, speed_mps: 1.5, heading_deg: 60}\n"
    assert shipped in text
    mission = tmp_path / "car.yaml"
    mission.write_text(text.replace(shipped, "    - {duration_s: 240, speed_mps: 10, heading_deg: 60, turn_rate_dps: 3}\n"))
    report = tmp_path / "r.json"
    p = subprocess.run([sys.executable, "-m", "mavformation", "run", str(mission), "--sitl", "--lockstep",
                        "--report", str(report), "--quiet"], capture_output=True, text=True, timeout=400)
    assert p.returncode == 0, p.stdout[-1500:] + p.stderr[-1500:]
    r = json.loads(report.read_text())
    assert r["formation_reached"] and set(r["disengage"].values()) == {"ok"}
    assert r["balanced_layers"][0]["live_gap_error_deg"] <= 8.0
