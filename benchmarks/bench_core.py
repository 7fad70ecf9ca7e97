"""Cost of the formation core: the law step against team size, and simulation speed.

Run: python benchmarks/bench_core.py [--quick]
Prints per-step times and rates; nothing here asserts a time.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from mavformation.mission import load_mission, parse_mission
from mavformation.plan import make_plan
from mavformation.simulate import simulate
from mavformation.estimation import TargetEstimate
from mavformation.step import Snapshot, step

MISSIONS = Path(__file__).resolve().parent.parent / "missions" / "paper"


def team(n: int, law: str, orbit_m: float, duration_s: float = 10.0, step_s: float = 0.01) -> dict:
    """n vehicles on one orbit near their places, one chain or all-to-all layer."""
    rng = np.random.default_rng(n)
    airspeed = 40.0
    bearings = np.sort(rng.uniform(0, 2 * np.pi, n))
    radius = orbit_m * rng.uniform(0.98, 1.02, n)
    vehicles = [{"id": k + 256, "orbit_m": orbit_m, "airspeed_mps": airspeed,
                 "start": {"x_m": float(r * math.sin(b)), "y_m": float(r * math.cos(b)),
                           "heading_deg": float(math.degrees(b) + 90) % 360}}
                for k, (b, r) in enumerate(zip(bearings, radius))]
    ids = [v["id"] for v in vehicles]
    layer = {"name": "L", "law": law, "members": ids[::-1]}
    if law == "chain_angle":
        layer["separation_deg"] = 300.0 / n  # spread over most of the circle
    return {"name": f"{law}-{n}", "duration_s": duration_s, "step_s": step_s, "window_s": min(2.0, duration_s),
            "vehicles": vehicles,
            "target": {"motion": [{"duration_s": duration_s, "speed_mps": 2.0, "heading_deg": 30}],
                       "measurement": {"rate_hz": 10, "noise_m": 0.3}},
            "formation": {"layers": [layer], "engage_within_m": 1e9}}


def time_law_step(n: int, law: str) -> float:
    m = parse_mission(team(n, law, orbit_m=max(200.0, 3.0 * n)), f"<{law}-{n}>")
    x = np.array([v.start.x_m for v in m.vehicles])
    y = np.array([v.start.y_m for v in m.vehicles])
    psi = np.radians([v.start.heading_deg for v in m.vehicles])
    plan = make_plan(m, x, y, 0.0, 0.0)
    snap = Snapshot(x, y, psi, TargetEstimate(0.0, 0.0, 1.0, 1.7))
    step(plan, snap)
    reps = max(3, int(2e5 / (n * (n if law == "all_to_all" else 30))))
    t0 = time.perf_counter()
    for _ in range(reps):
        step(plan, snap)
    return (time.perf_counter() - t0) / reps


def sim_rate(mission) -> tuple[float, float]:
    t0 = time.perf_counter()
    simulate(mission)
    wall = time.perf_counter() - t0
    return mission.duration_s / wall, wall


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="skip the 10000-agent all-to-all step")
    ap.add_argument("--smoke", action="store_true", help="seconds, not minutes: small teams, one mission (CI)")
    args = ap.parse_args()
    print("law step (tracking + formation, one snapshot), time per step:")
    print(f"  {'agents':>7} {'chain':>12} {'all-to-all':>12}")
    for n in ((10, 300) if args.smoke else (10, 100, 1000, 10000)):
        chain = time_law_step(n, "chain_angle")
        a2a = "skipped" if (args.quick and n == 10000) else f"{time_law_step(n, 'all_to_all') * 1e3:9.3f} ms"
        print(f"  {n:>7} {chain * 1e3:9.3f} ms {a2a:>12}")
    print("simulation speed (simulated s per wall s, at the mission's step):")
    for f in sorted(MISSIONS.glob("*.yaml"))[:1 if args.smoke else None]:
        m = load_mission(f)
        rate, wall = sim_rate(m)
        print(f"  {m.name:34s} {m.duration_s:5.0f} s at {1 / m.step_s:.0f} Hz in {wall:5.2f} s: {rate:6.1f}x real time")
    n = 300 if args.smoke else 1000
    m = parse_mission(team(n, "chain_angle", orbit_m=3000.0, duration_s=2.0 if args.smoke else 20.0), f"<chain-{n}>")
    rate, wall = sim_rate(m)
    print(f"  {f'{n} agents, chain, 100 Hz':34s} {m.duration_s:5.0f} s in {wall:5.2f} s: {rate:6.1f}x real time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
