"""The standoff law's phase channel against aircraft that do not fly exactly as modelled.

Two effects held a chain wide of its set-point on four ArduPlane SITL (fig6-two-orbits-arduplane,
2026-12-24: 40.6, 41.3, 42.5 deg against 38.9): the cosine term's geometry for a seeker off its
orbit, and a proportional phase loop against airspeeds a fraction of a per cent off. Numbers here
are the chord's geometry by hand, or the shim flown with its EAS2TAS set over MAVLink.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from mavformation.estimation import TargetEstimate
from mavformation.lifecycle import PhaseTrim
from mavformation.mission import parse_mission
from mavformation.plan import make_plan
from mavformation.step import Snapshot, YawRates, step

ROOT = Path(__file__).resolve().parents[1]
FIG6 = ROOT / "missions" / "fixed-wing" / "fig6-two-orbits-arduplane.yaml"
SEPARATION_DEG = 38.9424

CHAIN = """
name: chain-two
duration_s: 10
step_s: 0.05
orbit_rate_rps: 0.2
gains: {k1: 0.1, k2: 0.5}
tracking: {law: LAW}
airspeed_band_mps: [13, 31]
vehicles:
  - {id: 1, orbit_m: 100, altitude_m: 120, start: {x_m: 0, y_m: 100, heading_deg: 90}}
  - {id: 2, orbit_m: 120, altitude_m: 140, airspeed_band_mps: [15.6, 31], start: {x_m: 0, y_m: -120, heading_deg: 270}}
target:
  motion:
    - {duration_s: 10, speed_mps: 0, heading_deg: 0}
formation:
  layers:
    - {name: chain, law: chain_angle, members: [2, 1], order: listed, separation_deg: SEP, kappa: 0.4, virtual_agents: true}
"""


def _u_c_of_the_follower(law: str, range_m: float, ahead_deg: float) -> float:
    """Vehicle 1 north of a still target at ``range_m``, heading east (the clockwise tangent, still
    air); vehicle 2 on its 120 m orbit ``ahead_deg`` further clockwise: vehicle 1's u_c."""
    m = parse_mission(yaml.safe_load(CHAIN.replace("LAW", law).replace("SEP", str(SEPARATION_DEG))), "<chain>")
    a = math.radians(ahead_deg)
    x, y = np.array([0.0, 120.0 * math.sin(a)]), np.array([range_m, 120.0 * math.cos(a)])
    psi = np.array([math.pi / 2, a + math.pi / 2])
    plan = make_plan(m, x, y, 0.0, 0.0)
    snap = Snapshot(x, y, psi, TargetEstimate(0.0, 0.0, 0.0, 0.0), airspeed_mps=np.array([20.0, 24.0]))
    return float(step(plan, snap).formation_rps[0])


def _settles_at_deg(range_m: float, orbit_m: float = 100.0) -> float:
    """By hand: the angle ahead at which the paper's (7) is at rest for a seeker ``range_m`` from
    the target on the tangent, its virtual agent on its orbit: the chord's bearing off the tangent,
    atan2(orbit (1 - cos phi) + (range - orbit)... written from the seeker, equals phi_s / 2."""
    beta0 = math.radians(SEPARATION_DEG) / 2

    def off(phi: float) -> float:
        along, inward = orbit_m * math.sin(phi), range_m - orbit_m * math.cos(phi)
        return math.atan2(inward, along) - beta0

    lo, hi = math.radians(20.0), math.radians(60.0)
    for _ in range(60):  # bisection: off() rises with phi here
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if off(mid) < 0 else (lo, mid)
    return math.degrees(0.5 * (lo + hi))


def test_the_standoff_chain_is_at_rest_at_its_set_point_whatever_the_seekers_range():
    for range_m in (97.6, 100.0, 103.0):
        assert _u_c_of_the_follower("standoff", range_m, SEPARATION_DEG) == pytest.approx(0.0, abs=1e-12)
    # and it still pulls the right way around it: too far behind speeds the follower up
    assert _u_c_of_the_follower("standoff", 97.6, SEPARATION_DEG + 3) > 0 > _u_c_of_the_follower(
        "standoff", 97.6, SEPARATION_DEG - 3)


def test_the_papers_chain_seen_from_inside_its_orbit_rests_where_the_arduplane_chain_sat():
    # 2.4 m inside (vehicle 1 on ArduPlane): the paper's geometry is at rest near 42.5 deg, the
    # widest link flown; on the orbit at the set-point itself
    wide = _settles_at_deg(97.6)
    assert wide == pytest.approx(42.5, abs=0.2)
    assert _u_c_of_the_follower("paper", 97.6, wide) == pytest.approx(0.0, abs=1e-9)
    assert abs(_u_c_of_the_follower("paper", 97.6, SEPARATION_DEG)) > 1e-3
    assert _settles_at_deg(100.0) == pytest.approx(SEPARATION_DEG, abs=1e-6)


def _rates(u_c: np.ndarray, cmd_mps: np.ndarray) -> YawRates:
    """A tick's outcome as the trim reads it: u_c and the airspeed command (the rest unread)."""
    z = np.zeros(len(u_c))
    return YawRates(z, u_c, z, z, z, z, None, cmd_mps)


def test_the_trim_integrates_u_c_over_its_time_and_holds_at_the_band_or_past_its_bound():
    m = parse_mission(yaml.safe_load(FIG6.read_text().replace("phase_trim_s: 30", "phase_trim_s: 20")), str(FIG6))
    plan = make_plan(m, np.array([0.0, -230, -130, 70]), np.array([-150.0, 30, 200, 260]), 0.0, 0.0)
    one = PhaseTrim(m, 4)
    assert one.tau_s == 20.0
    u_c = np.array([0.001, 0.001, 0.001, 0.006])    # vehicle 4's past 2 % of 24/120 = 0.004: a reform
    cmd = np.array([20.0, 13.0, 24.0, 24.0])        # vehicle 2 on its band's floor
    for t in np.arange(0.0, 10.0 + 1e-9, 0.05):     # 10 s of u_c 0.001 over 20 s: 0.0005
        one.update(float(t), plan, _rates(u_c, cmd))
    assert one.rps == pytest.approx([0.0005, 0.0, 0.0005, 0.0], abs=1e-9)
    bound = PhaseTrim(m, 4)
    for t in np.arange(0.0, 2000.0, 0.5):
        bound.update(float(t), plan, _rates(np.full(4, 0.0039), np.full(4, 20.0)))
    assert bound.rps == pytest.approx(0.02 * plan.airspeed_mps / plan.orbit_m)
    plain = parse_mission(yaml.safe_load(FIG6.read_text().replace(", phase_trim_s: 30", "")), str(FIG6))
    assert PhaseTrim(plain, 4).flown(plan) is plan  # off: the plan flies as planned
    assert PhaseTrim(m, 4).flown(plan).phase_trim_rps is not None


def _fly_fig6(tmp_path: Path, mission: Path, eas2tas: dict[int, float]) -> dict:
    """fig6 over a lock-step shim whose aeroplanes were told their EAS2TAS by PARAM_SET (real
    MAVLink), while the controller flies the mission's 1.07: each flies that much off its command."""
    from mavformation.runtime.sitl import start_shim
    from shim_client import Client
    shim = start_shim(str(mission), "--lockstep")
    assert shim.lockstep is not None
    try:
        for sysid, value in eas2tas.items():
            c = Client(shim.vehicles[sysid])
            try:
                c.mav.param_set_send(sysid, 1, b"SHIM_EAS2TAS", value, 9)
                got = c.wait("PARAM_VALUE", 5.0, lambda msg: msg.param_id == "SHIM_EAS2TAS")
                assert got.param_value == pytest.approx(value, rel=1e-6)
            finally:
                c.close()
        report = tmp_path / f"{mission.stem}.json"
        p = subprocess.run([sys.executable, "-m", "mavformation", "run", str(mission), "--quiet",
                            "--lockstep", f"{shim.lockstep[0]}:{shim.lockstep[1]}", "--target", shim.target[1],
                            "--connect", *(f"{k}={v}" for k, v in shim.vehicles.items()), "--report", str(report)],
                           capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stderr[-2000:]
        return json.loads(report.read_text())
    finally:
        shim.stop()


def test_a_chain_of_aeroplanes_flying_off_their_commanded_airspeed_holds_its_set_point_with_the_trim(tmp_path):
    # ArduPlane's measured EAS2TAS against the mission's 1.07, by altitude: 0.06-0.44 % fast
    flown = {1: 1.07 * 1.0006, 2: 1.07 * 1.002, 3: 1.07 * 1.003, 4: 1.07 * 1.0044}
    plain = tmp_path / "fig6-plain.yaml"
    plain.write_text(FIG6.read_text().replace(", phase_trim_s: 30", ""))
    without, trimmed = _fly_fig6(tmp_path, plain, flown), _fly_fig6(tmp_path, FIG6, flown)
    off = lambda rep: [abs(link["angle_deg"]["mean"] - SEPARATION_DEG) for link in rep["links"] if link["check"] == "angle"]
    # without the integral the last link sat 0.82 deg wide (2026-12-24); with it within 0.1
    assert max(off(without)) > 0.5, off(without)
    assert max(off(trimmed)) < 0.25, off(trimmed)
    assert trimmed["formation_reached"] and trimmed["exit_code"] == 0
