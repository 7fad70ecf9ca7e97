"""simulate's two engines on the paper missions: real-time factor of each, runs alternating.

Run: python benchmarks/bench_engines.py [--rounds 3] [--smoke]
This machine's speed moves from minute to minute, so each round flies every mission once
with each engine, back to back, and the best round of each is printed beside their ratio.
The first compiled flight of the process is timed apart: it loads numba's cache (or compiles,
about a minute, the first time after a change). Nothing here asserts a time.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from mavformation.mission import load_mission
from mavformation.simulate import simulate

MISSIONS = Path(__file__).resolve().parent.parent / "missions" / "paper"


def flown_s(mission, engine: str) -> float:
    t0 = time.perf_counter()
    simulate(mission, engine=engine)
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--smoke", action="store_true", help="one mission, one round (CI)")
    args = ap.parse_args()
    files = sorted(MISSIONS.glob("*.yaml"))[:1 if args.smoke else None]
    missions = [load_mission(f) for f in files]
    first = flown_s(missions[0], "compiled")
    print(f"first compiled flight in this process: {first:.2f} s (numba's cache loaded, or compiled)")
    best = {(m.name, e): float("inf") for m in missions for e in ("numpy", "compiled")}
    for _ in range(1 if args.smoke else args.rounds):
        for m in missions:
            for engine in ("numpy", "compiled"):
                best[m.name, engine] = min(best[m.name, engine], flown_s(m, engine))
    print(f"{'mission':34s} {'sim s':>6} {'numpy':>16} {'compiled':>17} {'ratio':>6}")
    for m in missions:
        slow, fast = best[m.name, "numpy"], best[m.name, "compiled"]
        print(f"{m.name:34s} {m.duration_s:6.0f} {slow * 1e3:7.0f} ms {m.duration_s / slow:5.0f}x "
              f"{fast * 1e3:7.1f} ms {m.duration_s / fast:5.0f}x {slow / fast:5.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
