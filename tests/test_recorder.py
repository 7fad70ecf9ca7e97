"""The recorder judged on trajectories laid out by hand: three vehicles on a ring whose
gaps, ranges and closest approach are known in closed form."""
from __future__ import annotations

import math

import numpy as np

from mavformation.mission import parse_mission
from mavformation.plan import make_plan
from mavformation.report import Recorder
from mavformation.step import YawRates

ORBIT_M, STEP_S, DURATION_S, WINDOW_S = 100.0, 0.1, 60.0, 20.0
RATE_RPS = 0.2  # V / rho: 20 m/s on 100 m


def ring_mission():
    return parse_mission({
        "name": "ring", "duration_s": DURATION_S, "step_s": STEP_S, "window_s": WINDOW_S,
        "vehicles": [{"id": v, "orbit_m": ORBIT_M, "airspeed_mps": 20.0,
                      "start": {"x_m": 0.0, "y_m": ORBIT_M, "heading_deg": 90.0}} for v in (1, 2, 3)],
        "target": {"motion": [{"duration_s": DURATION_S, "speed_mps": 0.0, "heading_deg": 0.0}],
                   "measurement": {"rate_hz": 10.0, "noise_m": 0.0}},
        "formation": {"layers": [{"name": "ring", "law": "cyclic", "members": [1, 2, 3]}]},
    })


def fly(offsets_deg, radii_m, block: int = 256) -> dict:
    """Vehicles circling a target at rest at the origin, clockwise at the orbit rate,
    ``offsets_deg`` apart in phase and ``radii_m`` from it; the recorder's report."""
    m = ring_mission()
    phase = np.radians(offsets_deg)
    radii = np.asarray(radii_m, dtype=float)
    plan = make_plan(m, radii * np.sin(phase), radii * np.cos(phase), 0.0, 0.0)
    rec = Recorder(m, plan, record_every=1, block=block)
    rec.set_plan(plan, 0.0)
    z = np.zeros(3)
    for k in range(int(round(DURATION_S / STEP_S))):
        t = k * STEP_S
        bearing = phase + RATE_RPS * t          # clockwise from north, as seen from the target
        x, y = radii * np.sin(bearing), radii * np.cos(bearing)
        rec.observe_target_report(t, 0.0, 0.0)
        rec.observe(t, x, y, bearing + math.pi / 2, 0.0, 0.0, YawRates(z, z, z, z, z, z), np.zeros(3, dtype=bool))
    return rec.report("sitl")


def test_an_even_ring_on_its_orbit_has_no_error():
    r = fly([0, 120, 240], [ORBIT_M] * 3)
    (layer,) = r["balanced_layers"]
    assert all(abs(g - 120.0) < 1e-3 for g in layer["gaps_deg"]) and layer["gap_error_deg"] < 1e-3
    assert all(e["max"] < 1e-6 for e in r["range_error_m"].values())
    # closest approach: the chord of 120 deg on a 100 m circle
    assert abs(r["min_separation_m"] - 2 * ORBIT_M * math.sin(math.radians(60))) < 0.01


def test_gaps_and_ranges_off_by_what_was_laid_out():
    r = fly([0, 130, 240], [ORBIT_M, ORBIT_M + 5.0, ORBIT_M])
    gaps = sorted(r["balanced_layers"][0]["gaps_deg"])
    assert all(abs(a - b) < 1e-3 for a, b in zip(gaps, [110.0, 120.0, 130.0])), gaps
    errors = {vid: e["max"] for vid, e in r["range_error_m"].items()}
    assert abs(errors["2"] - 5.0) < 1e-6 and errors["1"] < 1e-6 and errors["3"] < 1e-6, errors
    # vehicles 2 and 3, 110 deg apart on 105 m and 100 m: the law of cosines
    chord = math.sqrt(105.0 ** 2 + 100.0 ** 2 - 2 * 105.0 * 100.0 * math.cos(math.radians(110)))
    assert abs(r["min_separation_m"] - chord) < 0.01


def test_the_block_size_changes_nothing_judged():
    """Metrics are computed a block at a time: blocks of 8 ticks and of 256 judge alike."""
    small, large = fly([0, 125, 250], [98.0, 103.0, 100.0], block=8), fly([0, 125, 250], [98.0, 103.0, 100.0])
    assert small["range_error_m"]["2"]["max"] == 3.0 and small["balanced_layers"][0]["gap_error_deg"] == 10.0
    for key in ("range_error_m", "range_error_vs_reports_m", "balanced_layers", "links", "min_separation_m",
                "min_separation_t_s", "final"):
        assert small[key] == large[key], key
