"""Every benchmark runs, briefly, so that none can break unseen (their figures are not judged here)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # left out by -m "not slow"

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"
SMOKE = {
    "bench_core.py": ["--smoke"],
    "bench_shim.py": ["--smoke"],
    "bench_wire.py": ["--smoke"],
    "bench_loop.py": ["--sizes", "3", "--rates", "20", "--seconds", "2"],
    "degradation.py": ["--rates", "20", "--loss", "10", "--latency", "200", "--speedup", "20",
                       "--duration", "50"],
    "neighbour_gaps.py": [],
    "fig9_separation.py": ["--seeds", "1", "--random", "0", "--jobs", "1"],
    "scaling.py": ["--smoke"],
    "sweep_seeds.py": ["--smoke"],
}


def test_every_benchmark_has_a_smoke_run():
    assert sorted(p.name for p in BENCH.glob("*.py")) == sorted(SMOKE)


@pytest.mark.parametrize("name", sorted(SMOKE))
def test_benchmark_runs(name):
    proc = subprocess.run([sys.executable, str(BENCH / name), *SMOKE[name]], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip(), "a benchmark that prints nothing measured nothing"
    assert "Traceback" not in proc.stderr
