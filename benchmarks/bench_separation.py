"""The recorder's closest pair of a large team: the sweep against scipy's k-d tree and all pairs.

    python benchmarks/bench_separation.py            # 100, 250, 500 and 1000 vehicles on a ring
    python benchmarks/bench_separation.py --smoke    # one small size, for CI

Microseconds a tick, for a block of 16 ticks at once (how `simulate` and a flight's recorder
flush) and for one tick (how `run` measures each tick above 64 vehicles), best of 5 rounds.
The three must agree on every distance, which this checks first.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from mavformation.report.metrics import _nearest_pair_m, _pairs, _swept_rows  # noqa: E402


def ring(n: int, ticks: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """n vehicles near one orbit of 3 n metres (the scaling benchmark's team)."""
    rng = np.random.default_rng(seed)
    th, r = rng.uniform(0, 2 * np.pi, (ticks, n)), 3.0 * n * rng.uniform(0.98, 1.02, (ticks, n))
    return r * np.sin(th), r * np.cos(th)


def dense(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    i, j = _pairs(x.shape[1])
    return np.sqrt(((x[:, i] - x[:, j]) ** 2 + (y[:, i] - y[:, j]) ** 2).min(axis=1))


def tree(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.array([_nearest_pair_m(x[r], y[r]) for r in range(len(x))])


def per_tick_us(fn, x: np.ndarray, y: np.ndarray, rounds: int = 5) -> float:
    reps = max(1, int(2000 / x.shape[1]))
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn(x, y)
        best = min(best, (time.perf_counter() - t0) / reps / len(x))
    return best * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true")
    args = ap.parse_args()
    sizes = [100] if args.smoke else [100, 250, 500, 1000]
    print("| vehicles | sweep, block of 16 | k-d tree, block | all pairs, block | sweep, one tick | k-d tree, one tick |")
    print("|---:|---:|---:|---:|---:|---:|")
    for n in sizes:
        x, y = ring(n, 16)
        assert np.array_equal(_swept_rows(x, y), dense(x, y)), n
        np.testing.assert_allclose(tree(x, y), dense(x, y), rtol=1e-12)
        one = (x[:1], y[:1])
        cells = [per_tick_us(_swept_rows, x, y), per_tick_us(tree, x, y),
                 per_tick_us(dense, x, y, rounds=1 if n >= 500 else 5),
                 per_tick_us(_swept_rows, *one), per_tick_us(tree, *one)]
        print(f"| {n} | " + " | ".join(f"{c:.1f} us" for c in cells) + " |")


if __name__ == "__main__":
    main()
