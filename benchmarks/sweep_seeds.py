"""Issue 14: seeds per second of `mavformation sweep`, batched (the default) and serial.

Both paths run through ``mavformation.sweep.sweep`` over --jobs processes, as the command
does. The batched path flies all --seeds; the serial one (each seed its own simulate) only
--serial-seeds of them, its time for --seeds extrapolated (it is linear in seeds: each
seed costs the same). Before timing, --check seeds are flown both ways and their
(seed, problems) compared: a faster sweep that finds something else is no sweep.

Run: python benchmarks/sweep_seeds.py [--mission missions/paper/fig8a-balanced-line.yaml]
     [--seeds 1000] [--serial-seeds 40] [--jobs N] [--check 4] [--smoke]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from mavformation.mission import Mission, load_mission  # noqa: E402
from mavformation.sweep import sweep  # noqa: E402

FIG8A = HERE.parent / "missions" / "paper" / "fig8a-balanced-line.yaml"


def timed(mission: Mission, seeds: range, jobs: int, batched: bool) -> tuple[float, list]:
    """(wall seconds, the sweep's rows) of one sweep."""
    t0 = time.perf_counter()
    rows = list(sweep(mission, seeds, jobs, batched=batched))
    return time.perf_counter() - t0, rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(FIG8A))
    ap.add_argument("--seeds", type=int, default=1000, help="seeds the batched path flies")
    ap.add_argument("--serial-seeds", type=int, default=40, help="seeds the serial path flies (then extrapolated)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--check", type=int, default=4, help="seeds flown both ways and compared first")
    ap.add_argument("--smoke", action="store_true", help="a few seconds: 4 seeds of 10 s, 2 serial, 1 job")
    args = ap.parse_args()
    mission = load_mission(args.mission)
    if args.smoke:
        mission = replace(mission, duration_s=10.0, window_s=min(mission.window_s, 5.0))
        args.seeds, args.serial_seeds, args.jobs, args.check = 4, 2, 1, 2
    if args.check:
        check = range(args.check)
        if timed(mission, check, args.jobs, True)[1] != timed(mission, check, args.jobs, False)[1]:
            print(f"batched and serial sweeps differ on seeds 0-{args.check - 1}", file=sys.stderr)
            return 1
    batch_s, rows = timed(mission, range(args.seeds), args.jobs, True)
    serial_s, _ = timed(mission, range(args.serial_seeds), args.jobs, False)
    serial_total = serial_s * args.seeds / args.serial_seeds
    ok = sum(1 for _, p in rows if not p)
    print(f"{mission.name}, {mission.duration_s:g} s at {mission.step_s:g} s, {len(mission.vehicles)} vehicles, "
          f"{args.jobs} jobs; {ok}/{len(rows)} seeds reach the formation")
    print(f"batched: {args.seeds} seeds in {batch_s:.1f} s, {args.seeds / batch_s:.1f} seeds/s")
    print(f"serial:  {args.serial_seeds} seeds in {serial_s:.1f} s, {args.serial_seeds / serial_s:.2f} seeds/s; "
          f"{args.seeds} seeds {serial_total:.0f} s (extrapolated)")
    print(f"speed-up: {serial_total / batch_s:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
