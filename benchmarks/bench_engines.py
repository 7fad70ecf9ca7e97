"""simulate's two engines on the paper missions: real-time factor of each, runs alternating.

Run: python benchmarks/bench_engines.py [--rounds 3] [--smoke] [--only NAME] [--wind E,N,SD,TAU,SEED]
This machine's speed moves from minute to minute, so each round flies every mission once
with each engine, back to back, and the best round of each is printed beside their ratio.
Beside the twelve calm missions, Fig. 6 flies in wind (``--wind``: east, north, gusts' sd in
m/s, their correlation time in s, their seed; "" leaves it out), under the paper's law.
The first compiled flight of the process is timed apart: it loads numba's cache (or compiles,
about a minute, the first time after a change). Nothing here asserts a time.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from mavformation.heap import keep_freed_memory
from mavformation.mission import Mission, Wind, load_mission
from mavformation.simulate import simulate

MISSIONS = Path(__file__).resolve().parent.parent / "missions" / "paper"
WINDY = "fig6-uniform-angle-two-orbits"  # the mission flown in wind as well


def flown_s(mission: Mission, engine: str) -> float:
    t0 = time.perf_counter()
    simulate(mission, engine=engine)
    return time.perf_counter() - t0


def parse_wind(text: str) -> Wind | None:
    """"E,N,SD,TAU,SEED" (a prefix of it: the rest Wind's defaults); "" for none."""
    if not text:
        return None
    parts = text.split(",")
    if len(parts) > 5:
        raise argparse.ArgumentTypeError(f"--wind {text!r}: at most E,N,SD,TAU,SEED")
    try:
        values = [float(p) for p in parts[:4]] + [int(p) for p in parts[4:]]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--wind {text!r}: {exc}") from None
    return Wind(*values)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--smoke", action="store_true", help="one mission and Fig. 6 in wind, one round (CI)")
    ap.add_argument("--only", default="", help="only the missions whose name contains this")
    ap.add_argument("--wind", type=parse_wind, default=parse_wind("3,-2,0.5,5,1"),
                    help=f"the wind {WINDY} flies in too: E,N,SD,TAU,SEED (default 3,-2,0.5,5,1; '' for none)")
    args = ap.parse_args()
    keep_freed_memory()  # as `mavformation simulate` runs
    files = sorted(MISSIONS.glob("*.yaml"))[:1 if args.smoke else None]
    missions = [load_mission(f) for f in files]
    if args.wind is not None:
        base = next(m for m in missions if m.name == WINDY) if not args.smoke else load_mission(MISSIONS / f"{WINDY}.yaml")
        missions.append(dataclasses.replace(base, name=f"{WINDY} +wind", wind=args.wind))
    missions = [m for m in missions if args.only in m.name]
    if not missions:
        ap.error(f"no mission's name contains {args.only!r}")
    first = flown_s(missions[0], "compiled")
    print(f"first compiled flight in this process: {first:.2f} s (numba's cache loaded, or compiled)")
    if args.wind is not None:
        w = args.wind
        print(f"+wind: east {w.east_mps} m/s, north {w.north_mps} m/s, gusts sd {w.gust_sd_mps} m/s over "
              f"{w.gust_tau_s} s, seed {w.seed}")
    best = {(m.name, e): float("inf") for m in missions for e in ("numpy", "compiled")}
    for _ in range(1 if args.smoke else args.rounds):
        for m in missions:
            for engine in ("numpy", "compiled"):
                best[m.name, engine] = min(best[m.name, engine], flown_s(m, engine))
    print(f"{'mission':36s} {'sim s':>6} {'numpy':>16} {'compiled':>17} {'ratio':>6}")
    for m in missions:
        slow, fast = best[m.name, "numpy"], best[m.name, "compiled"]
        print(f"{m.name:36s} {m.duration_s:6.0f} {slow * 1e3:7.0f} ms {m.duration_s / slow:5.0f}x "
              f"{fast * 1e3:7.1f} ms {m.duration_s / fast:5.0f}x {slow / fast:5.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
