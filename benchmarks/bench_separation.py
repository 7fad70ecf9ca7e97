"""The recorder's closest pair of a large team: the sweep against scipy's k-d tree and all pairs.

    python benchmarks/bench_separation.py            # 100, 250, 500 and 1000 vehicles on a ring
    python benchmarks/bench_separation.py --smoke    # one small size, for CI

Microseconds a tick, for a block of 16 ticks at once (how `simulate` and a flight's recorder
flush) and for one tick, best of 5 rounds; and, where numba is installed, the compiled sweep
that simulate --engine compiled's recorder uses, over the block. All must agree on every
distance, to the bit, which this checks first.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from mavformation.report.metrics import _nearest_pair2, _pairs, _swept_rows  # noqa: E402


def ring(n: int, ticks: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """n vehicles near one orbit of 3 n metres (the scaling benchmark's team)."""
    rng = np.random.default_rng(seed)
    th, r = rng.uniform(0, 2 * np.pi, (ticks, n)), 3.0 * n * rng.uniform(0.98, 1.02, (ticks, n))
    return r * np.sin(th), r * np.cos(th)


def dense(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    i, j = _pairs(x.shape[1])
    return np.sqrt(((x[:, i] - x[:, j]) ** 2 + (y[:, i] - y[:, j]) ** 2).min(axis=1))


def tree(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.sqrt([_nearest_pair2(x[r], y[r]) for r in range(len(x))])


def per_tick_us(fn, x: np.ndarray, y: np.ndarray, rounds: int = 5) -> float:
    reps = max(1, int(2000 / x.shape[1]))
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn(x, y)
        best = min(best, (time.perf_counter() - t0) / reps / len(x))
    return best * 1e6


def _compiled_sweep():
    """simulate --engine compiled's sweep (compiled.separation_rows), where numba is installed."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return None
    from mavformation.compiled import separation_rows
    return separation_rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true")
    args = ap.parse_args()
    sizes = [100] if args.smoke else [100, 250, 500, 1000]
    compiled = _compiled_sweep()
    print("| vehicles | sweep, block of 16 | k-d tree, block | all pairs, block | sweep, one tick | k-d tree, one tick |"
          + (" compiled sweep, block |" if compiled else ""))
    print("|---:|---:|---:|---:|---:|---:|" + ("---:|" if compiled else ""))
    for n in sizes:
        x, y = ring(n, 16)
        assert np.array_equal(_swept_rows(x, y), dense(x, y)), n
        assert np.array_equal(tree(x, y), dense(x, y)), n   # the tree's pair, measured as the others measure
        one = (x[:1], y[:1])
        cells = [per_tick_us(_swept_rows, x, y), per_tick_us(tree, x, y),
                 per_tick_us(dense, x, y, rounds=1 if n >= 500 else 5),
                 per_tick_us(_swept_rows, *one), per_tick_us(tree, *one)]
        if compiled:
            assert np.array_equal(compiled(x, y), dense(x, y)), n
            cells.append(per_tick_us(compiled, x, y))
        print(f"| {n} | " + " | ".join(f"{c:.1f} us" for c in cells) + " |")


if __name__ == "__main__":
    main()
