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
    "bench_engines.py": ["--smoke"],
    "bench_separation.py": ["--smoke"],
    "bench_shim.py": ["--smoke"],
    "bench_wire.py": ["--smoke"],
    "bench_loop.py": ["--sizes", "3", "--rates", "20", "--seconds", "2"],
    "degradation.py": ["--rates", "20", "--loss", "10", "--latency", "200", "--speedup", "20",
                       "--duration", "50"],
    "neighbour_gaps.py": [],
    "fig9_separation.py": ["--seeds", "1", "--random", "0", "--jobs", "1"],
    "scaling.py": ["--smoke", "--realtime"],
    "sweep_seeds.py": ["--smoke"],
    "wind_table.py": ["--smoke"],
}


def test_every_benchmark_has_a_smoke_run():
    assert sorted(p.name for p in BENCH.glob("*.py")) == sorted(SMOKE)


COMPILED = {"bench_engines.py"}  # numba compiles (or loads its cache): beside tests/test_compiled.py, once


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.xdist_group("compiled")) if n in COMPILED else n
                                  for n in sorted(SMOKE)])
def test_benchmark_runs(name):
    proc = subprocess.run([sys.executable, str(BENCH / name), *SMOKE[name]], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip(), "a benchmark that prints nothing measured nothing"
    assert "Traceback" not in proc.stderr


def test_the_scaling_table_is_written_into_the_doc_between_its_marks(tmp_path):
    rows = tmp_path / "rows.json"
    rows.write_text('[{"kind": "simulate", "vehicles": 5, "step_hz": 100, "sim_s": 2.0, "wall_s": 0.02, "rtf": 100.0}]')
    doc = tmp_path / "speed.md"
    doc.write_text("# Speed\n\nbefore\n<!-- scaling-table:begin -->\nold table\n<!-- scaling-table:end -->\nafter\n")
    proc = subprocess.run([sys.executable, str(BENCH / "scaling.py"), "--table-from", str(rows), "--into", str(doc)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    text = doc.read_text()
    assert text.startswith("# Speed\n\nbefore\n<!-- scaling-table:begin -->\n") and text.endswith(
        "<!-- scaling-table:end -->\nafter\n")
    assert "old table" not in text and "| 5 | 100x |" in text and "[the rows](rows.json)" in text
    doc.write_text("no marks\n")
    proc = subprocess.run([sys.executable, str(BENCH / "scaling.py"), "--table-from", str(rows), "--into", str(doc)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0 and "expected one <!-- scaling-table:begin --> line" in proc.stderr
    assert doc.read_text() == "no marks\n"  # nothing lost
