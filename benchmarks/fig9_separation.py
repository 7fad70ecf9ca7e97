"""Fig. 9's closest approach per noise seed, without avoidance, with (18) and with the safety
filter, and the same from random starts (docs/separation.md).

    .venv/bin/python benchmarks/fig9_separation.py [--seeds 20] [--random 20] [--jobs 2]

Each row is one `mavformation simulate missions/paper/NAME.yaml --seed N`; a random start is
`Mission.with_seed(N)` (the spawn annulus 20-60 m from the target, 15 m apart, random headings),
as `mavformation sweep` flies it. A * marks a run whose formation was not reached.
"""
from __future__ import annotations

import argparse
from multiprocessing import Pool
from pathlib import Path

from mavformation.mission import load_mission
from mavformation.report import formation_problems
from mavformation.simulate import simulate

PAPER = Path(__file__).resolve().parent.parent / "missions" / "paper"
NAMES = ("fig9-avoidance-off", "fig9-avoidance-on", "fig9-avoidance-safety")
D_MIN_M = 7.0


def one(job: tuple[str, int, bool]) -> tuple[float, bool]:
    """(closest approach m, formation reached) of one seed, from the mission's starts or random ones."""
    name, seed, random_start = job
    m = load_mission(PAPER / f"{name}.yaml")
    if random_start:
        m = m.with_seed(seed)
    rep = simulate(m, seed=seed).report
    return float(rep["min_separation_m"]), not formation_problems(rep, m)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--random", type=int, default=20)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    jobs = [(n, s, r) for r, count in ((False, args.seeds), (True, args.random)) for n in NAMES for s in range(count)]
    with Pool(args.jobs) as pool:
        out = dict(zip(jobs, pool.map(one, jobs)))
    for random_start, count in ((False, args.seeds), (True, args.random)):
        if not count:
            continue
        print(f"\n{'random starts' if random_start else 'the mission starts'}: closest approach (m) per seed")
        print("| seed | " + " | ".join(NAMES) + " |\n|---:|" + "---:|" * len(NAMES))
        for s in range(count):
            cells = [out[(n, s, random_start)] for n in NAMES]
            print(f"| {s} | " + " | ".join(f"{d:.2f}{'' if ok else ' *'}" for d, ok in cells) + " |")
        for n in NAMES:
            rows = [out[(n, s, random_start)] for s in range(count)]
            held = sum(d >= D_MIN_M for d, _ in rows)
            both = sum(d >= D_MIN_M and ok for d, ok in rows)
            print(f"{n}: >= {D_MIN_M:g} m in {held}/{count} ({min(d for d, _ in rows):.2f}-"
                  f"{max(d for d, _ in rows):.2f} m), formation reached in {sum(ok for _, ok in rows)}/{count}, "
                  f"both in {both}/{count}")


if __name__ == "__main__":
    main()
