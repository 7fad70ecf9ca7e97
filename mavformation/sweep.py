"""Many seeds of one mission, across the machine's cores.

Seeds are flown in chunks, each chunk as one batch (:mod:`mavformation.batch`: every
seed's report the same, bit for bit, as its own ``simulate``), the chunks over a
process pool; so neither the chunks nor the processes change what a sweep finds, only
how long it takes. ``batched=False`` flies each seed as its own ``simulate``.
"""
from __future__ import annotations

import logging
import math
import os
from concurrent.futures import ProcessPoolExecutor
from typing import Iterator

from .batch import NotBatchable, simulate_seeds
from .mission import Mission
from .report import formation_problems
from .simulate import simulate

# seeds per batch: past ~100 the per-tick cost of numpy calls is spread thin (docs/speed.md),
# and a batch holds ~2.5 MB per seed (the truth track each recorder judges ranges on)
CHUNK_SEEDS = 250

Problems = tuple[int, list[str]]


def seed_problems(mission: Mission, seed: int) -> Problems:
    """One random start and noise draw: (seed, what kept it from the intended geometry)."""
    m = mission.with_seed(seed)
    return seed, formation_problems(simulate(m, seed=seed).report, m)


def chunk_problems(mission: Mission, seeds: range) -> list[Problems]:
    """``seed_problems`` of every seed, flown as one batch (seed by seed if they cannot be)."""
    try:  # no history: a sweep reads only the reports
        results = simulate_seeds(mission, seeds, record_dt_s=mission.duration_s)
    except NotBatchable:
        return [seed_problems(mission, s) for s in seeds]
    return [(s, formation_problems(r.report, mission.with_seed(s))) for s, r in zip(seeds, results)]


def chunks(seeds: range, jobs: int, most: int = CHUNK_SEEDS) -> list[range]:
    """``seeds`` cut into contiguous chunks of at most ``most``, a multiple of ``jobs`` of them
    (as even as can be: every process gets the same work)."""
    if not len(seeds):
        return []
    count = min(len(seeds), jobs * math.ceil(len(seeds) / (jobs * most)))
    bounds = [seeds.start + (len(seeds) * k // count) * seeds.step for k in range(count + 1)]
    return [range(a, b, seeds.step) for a, b in zip(bounds, bounds[1:])]


def sweep(mission: Mission, seeds: range, jobs: int | None = None, batched: bool = True) -> Iterator[Problems]:
    """(seed, problems) for every seed, in seed order; ``jobs`` processes (default: every core)."""
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(seeds)))
    if not batched:
        yield from _serial(mission, seeds, jobs)
        return
    parts = chunks(seeds, jobs)
    if jobs == 1:
        for part in parts:
            yield from chunk_problems(mission, part)
        return
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for done in pool.map(chunk_problems, [mission] * len(parts), parts):
            yield from done


def sweep_on_ray(mission: Mission, seeds: range, address: str) -> Iterator[Problems]:
    """(seed, problems) for every seed, in seed order, the chunks as tasks of the Ray cluster at
    ``address`` (``auto``: the one this machine belongs to; ``local``: a new one here). The
    package travels with the tasks (``py_modules``): a worker needs numpy and PyYAML only."""
    try:
        import ray
    except ImportError:
        raise RuntimeError("--ray needs Ray: pip install 'mavformation[ray]'") from None
    import mavformation
    ray.init(address=None if address == "local" else address, logging_level=logging.ERROR, log_to_driver=False,
             runtime_env={"py_modules": [os.path.dirname(mavformation.__file__)]})
    try:
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        task = ray.remote(chunk_problems)
        refs = [task.remote(mission, part) for part in chunks(seeds, cpus)]
        for ref in refs:  # in seed order: the same rows as the serial run, whatever finishes first
            yield from ray.get(ref)
    finally:
        ray.shutdown()


def _serial(mission: Mission, seeds: range, jobs: int) -> Iterator[Problems]:
    """Each seed its own ``simulate``: the path the batched one is compared with."""
    if jobs == 1:
        yield from (seed_problems(mission, s) for s in seeds)
        return
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        yield from pool.map(seed_problems, [mission] * len(seeds), seeds)
