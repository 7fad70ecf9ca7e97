"""The recorder judged on trajectories laid out by hand: three vehicles on a ring whose
gaps, ranges and closest approach are known in closed form."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mavformation.mission import parse_mission
from mavformation.plan import make_plan
from mavformation.report import Recorder, formation_problems
from mavformation.step import YawRates

ORBIT_M, STEP_S, DURATION_S, WINDOW_S = 100.0, 0.1, 60.0, 20.0
RATE_RPS = 0.2  # V / rho: 20 m/s on 100 m


def ring_mission(layer=None, ids=(1, 2, 3)):
    layer = layer or {"name": "ring", "law": "cyclic", "members": list(ids)}
    return parse_mission({
        "name": "ring", "duration_s": DURATION_S, "step_s": STEP_S, "window_s": WINDOW_S,
        "vehicles": [{"id": v, "orbit_m": ORBIT_M, "airspeed_mps": 20.0,
                      "start": {"x_m": 0.0, "y_m": ORBIT_M, "heading_deg": 90.0}} for v in ids],
        "target": {"motion": [{"duration_s": DURATION_S, "speed_mps": 0.0, "heading_deg": 0.0}],
                   "measurement": {"rate_hz": 10.0, "noise_m": 0.0}},
        "formation": {"layers": [layer]},
    })


def fly_phases(m, phase_of_tick, radii_m, block: int = 256) -> Recorder:
    """Vehicles circling a target at rest at the origin, clockwise at the orbit rate, at tick k
    ``phase_of_tick(k)`` (radians, one per vehicle) ahead of that and ``radii_m`` from it; the
    recorder, fed every tick of the mission."""
    radii = np.asarray(radii_m, dtype=float)
    phase0 = np.asarray(phase_of_tick(0), dtype=float)
    plan = make_plan(m, radii * np.sin(phase0), radii * np.cos(phase0), 0.0, 0.0)
    rec = Recorder(m, plan, record_every=1, block=block)
    rec.set_plan(plan, 0.0)
    z = np.zeros(len(radii))
    for k in range(int(round(DURATION_S / STEP_S))):
        t = k * STEP_S
        bearing = np.asarray(phase_of_tick(k)) + RATE_RPS * t  # clockwise from north, seen from the target
        x, y = radii * np.sin(bearing), radii * np.cos(bearing)
        rec.observe_target_report(t, 0.0, 0.0)
        rec.observe(t, x, y, bearing + math.pi / 2, 0.0, 0.0, YawRates(z, z, z, z, z, z),
                    np.zeros(len(radii), dtype=bool))
    return rec


def fly(offsets_deg, radii_m, block: int = 256) -> dict:
    """The ring ``offsets_deg`` apart in phase, held: the recorder's report."""
    phase = np.radians(offsets_deg)
    return fly_phases(ring_mission(), lambda k: phase, radii_m, block).report("sitl")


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


# The verdict judges the worst live value over the window, not its mean. The window is the last
# 20 s: ticks 400-599 at 0.1 s. The default tolerances (no `tolerances:`): 5 deg, 1 m.
TOL_DEG = 5.0
WINDOW_TICKS = range(400, 600)


def rippling_ring(amplitude_deg: float) -> Recorder:
    """Vehicle 2 swings about its place 120 deg ahead of vehicle 1 by amplitude x sin(2 pi t / 10 s);
    vehicle 3 holds 240 deg. Over the window's two whole periods (100 ticks each, the sine's
    samples in +- pairs) the mean gaps are 120 deg exactly; the live gaps 1->2 and 2->3 are
    120 +- amplitude x sin, at their widest at t = 42.5 s (sin = 1): amplitude off 120."""
    ripple = lambda k: math.radians(amplitude_deg) * math.sin(2 * math.pi * k * STEP_S / 10.0)
    return fly_phases(ring_mission(), lambda k: [0.0, math.radians(120.0) + ripple(k), math.radians(240.0)],
                      [ORBIT_M] * 3)


def test_a_ring_rippling_past_its_tolerance_fails_on_its_worst_live_gap():
    rec = rippling_ring(9.0)
    r = rec.report("sitl")
    (layer,) = r["balanced_layers"]
    # the means say nothing is wrong...
    assert all(abs(g - 120.0) < 1e-6 for g in layer["gaps_deg"]) and layer["gap_error_deg"] < 1e-6
    # ...the live gaps swing 111-129 deg
    assert layer["live_gap_error_deg"] == pytest.approx(9.0, abs=1e-6)
    assert layer["live_gaps_deg"] == pytest.approx({"min": 111.0, "max": 129.0}, abs=1e-6)
    for link in r["links"]:  # each cyclic link spans one gap: those on either side of vehicle 2 swing
        swings = 2 in (link["from"], link["to"])
        assert link["check"] == "angle" and link["angle_deg"]["mean"] == pytest.approx(120.0, abs=1e-6)
        assert link["worst_off_deg"] == pytest.approx(9.0 if swings else 0.0, abs=1e-6), link
    problems = formation_problems(r, ring_mission())
    assert sorted(problems) == sorted(
        [f"link {l['from']}->{l['to']} (ring): worst live angle 9.0 deg off 120.0 deg > 5 deg (mean 120.0 deg)"
         for l in r["links"] if 2 in (l["from"], l["to"])]
        + ["layer ring: worst live gap 9.0 deg off 360/3 > 5 deg (live gaps 111.0-129.0 deg; "
           "mean gaps off by 0.0 deg)"]), problems
    # a phase's settling asks the same question of its last span
    assert not rec.holds_over(DURATION_S, WINDOW_S)


def test_the_same_ring_rippling_within_its_tolerance_passes():
    rec = rippling_ring(4.0)
    r = rec.report("sitl")
    (layer,) = r["balanced_layers"]
    assert layer["live_gap_error_deg"] == pytest.approx(4.0, abs=1e-6)
    assert layer["live_gaps_deg"] == pytest.approx({"min": 116.0, "max": 124.0}, abs=1e-6)
    assert formation_problems(r, ring_mission()) == []
    assert rec.holds_over(DURATION_S, WINDOW_S)


def chain_mission(law: str, setpoint: dict):
    return ring_mission({"name": "chain", "law": law, "members": [1, 2], "order": "listed", **setpoint}, ids=(1, 2))


def one_bad_tick(spike_deg: float, bad_tick: int = 500):
    """Vehicle 1 (the head) 40 deg ahead of vehicle 2, except at ``bad_tick``, ``spike_deg``
    further ahead; in the window's other 199 ticks it is spike/199 short of 40, so that the
    window's mean angle is 40 deg exactly."""
    def phase(k):
        if k == bad_tick:
            off = spike_deg
        elif k in WINDOW_TICKS:
            off = -spike_deg / (len(WINDOW_TICKS) - 1)
        else:
            off = 0.0
        return [math.radians(40.0 + off), 0.0]
    return phase


def test_a_chain_link_on_its_set_point_in_the_mean_but_off_at_one_tick_fails():
    m = chain_mission("chain_angle", {"separation_deg": 40.0})
    r = fly_phases(m, one_bad_tick(12.0), [ORBIT_M] * 2).report("sitl")
    (link,) = r["links"]
    assert (link["from"], link["to"], link["check"]) == (2, 1, "angle")
    assert link["angle_deg"]["mean"] == pytest.approx(40.0, abs=1e-6)
    assert link["angle_deg"]["max"] == pytest.approx(52.0, abs=1e-6)
    assert link["worst_off_deg"] == pytest.approx(12.0, abs=1e-6)
    assert formation_problems(r, m) == [
        "link 2->1 (chain): worst live angle 12.0 deg off 40.0 deg > 5 deg (mean 40.0 deg)"]
    # the same link without the bad tick: 40 deg at every tick
    calm = fly_phases(m, one_bad_tick(0.0), [ORBIT_M] * 2).report("sitl")
    assert calm["links"][0]["worst_off_deg"] == pytest.approx(0.0, abs=1e-6)
    assert formation_problems(calm, m) == []


def test_a_distance_link_is_judged_on_its_worst_live_distance():
    """A chain held at the chord of 40 deg on 100 m (68.40 m); at one tick 52 deg apart: the chord
    2 x 100 x sin(26 deg) = 87.67 m, 19.27 m long."""
    chord = lambda deg: 2 * ORBIT_M * math.sin(math.radians(deg) / 2)
    m = chain_mission("chain_distance", {"separation_m": chord(40.0)})
    r = fly_phases(m, one_bad_tick(12.0), [ORBIT_M] * 2).report("sitl")
    (link,) = r["links"]
    assert link["check"] == "distance"
    assert link["worst_off_m"] == pytest.approx(chord(52.0) - chord(40.0), abs=1e-6)
    # one tick at 52 deg, 199 at 40 - 12/199 deg: the mean, 0.02 m off the set-point, passes by far
    mean_m = (chord(52.0) + 199 * chord(40.0 - 12.0 / 199)) / 200
    assert link["distance_m"]["mean"] == pytest.approx(mean_m, abs=1e-4)
    assert abs(mean_m - chord(40.0)) < 0.1
    assert formation_problems(r, m) == [
        f"link 2->1 (chain): worst live distance {chord(52.0) - chord(40.0):.2f} m off {chord(40.0):.2f} m "
        f"> 1 m (mean {mean_m:.2f} m)"]



def test_the_report_s_column_statistics_are_each_series_own_to_the_bit():
    """The report's per-vehicle and per-link statistics are taken for all columns at once; each
    must be what one series alone gives (written out here, with its sums in a single series' order)."""
    from mavformation.report.metrics import _circular_columns_deg, _stats_columns, nan_stats_columns
    rng = np.random.default_rng(7)
    for n, k in [(1, 1), (7, 3), (200, 250), (513, 17)]:
        angle = rng.normal(rng.uniform(0, 2 * np.pi), 0.2, (n, k)) % (2 * np.pi)
        value = rng.normal(50.0, 20.0, (n, k))
        value[rng.integers(0, n), rng.integers(0, k)] = np.nan  # a lost vehicle's sample
        if k > 1:
            value[:, k - 1] = np.nan  # one lost before the window
        assert _circular_columns_deg(angle) == [_circular_one(angle[:, c]) for c in range(k)]
        assert _stats_columns(value) == [{"mean": _r(v.mean()), "min": _r(v.min()), "max": _r(v.max())}
                                         for v in value.T.copy()]
        assert nan_stats_columns(value) == [{"max": _r(v[np.isfinite(v)].max()) if np.isfinite(v).any() else None,
                                             "mean": _r(v[np.isfinite(v)].mean()) if np.isfinite(v).any() else None}
                                            for v in value.T.copy()]


def _circular_one(a):
    """One series' circular mean, min and max around its mean direction, in [0, 360)."""
    centre = float(np.angle(np.mean(np.exp(1j * a))))
    rel = (a - centre + np.pi) % (2 * np.pi) - np.pi
    return {key: _r(np.degrees(v) % 360.0) for key, v in
            (("mean", centre + rel.mean()), ("min", centre + rel.min()), ("max", centre + rel.max()))}


def _r(v):
    return round(float(v), 4) if math.isfinite(v) else None
