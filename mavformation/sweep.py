"""Many seeds of one mission, across the machine's cores.

Each seed is its own simulation, bit for bit the same in any process, so fanning them
out over a process pool changes how long a sweep takes, never what it finds.
"""
from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from typing import Iterator

from .mission import Mission
from .report import formation_problems
from .simulate import simulate


def seed_problems(mission: Mission, seed: int) -> tuple[int, list[str]]:
    """One random start and noise draw: (seed, what kept it from the intended geometry)."""
    m = mission.with_seed(seed)
    return seed, formation_problems(simulate(m, seed=seed).report, m)


def sweep(mission: Mission, seeds: range, jobs: int | None = None) -> Iterator[tuple[int, list[str]]]:
    """(seed, problems) for every seed, in seed order; ``jobs`` processes (default: every core)."""
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(seeds)))
    if jobs == 1:
        yield from (seed_problems(mission, s) for s in seeds)
        return
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        yield from pool.map(seed_problems, [mission] * len(seeds), seeds)
