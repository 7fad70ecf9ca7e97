"""CONVENTIONS.md traps handled, not dodged by lucky seeds: each Fig. 8 pattern
reaches its shape from random starts in 20 seeds (about 1 s of simulation each); the
sweep's progress bar on a real terminal (tmux), and none into a pipe."""
import shutil
import subprocess
import sys

import pytest

from mission_files import MISSIONS, paper
from terminal import in_tmux
from mavformation.sweep import sweep

PATTERNS = ["fig8a-balanced-line", "fig8b-uniform-line", "fig8c-balanced-triangle", "fig8d-uniform-triangle"]


@pytest.mark.slow
@pytest.mark.parametrize("name", PATTERNS)
def test_fig8_pattern_from_20_random_starts(name):
    failures = {seed: problems[0] for seed, problems in sweep(paper(name), range(20)) if problems}
    assert not failures, failures


def test_a_sweep_finds_the_same_across_processes_as_in_one():
    """The paper's own law (7) on Fig. 8(b)'s lines fails from random starts: the same seeds,
    with the same first problem, whether one process flies them or two, in batches of seeds
    or each seed as its own simulate. 60 s of the mission's 180 (three sweeps of four seeds were 18 s
    of CPU): every seed fails by then with the same first problem as at 180 s."""
    from dataclasses import replace
    base = paper("fig8b-uniform-line")
    m = replace(base, duration_s=60.0,
                layers=tuple(replace(l, variant="paper") if l.law == "chain_angle" else l for l in base.layers))
    serial, parallel = list(sweep(m, range(4), jobs=1)), list(sweep(m, range(4), jobs=2))
    unbatched = list(sweep(m, range(4), jobs=2, batched=False))
    assert serial == parallel == unbatched and [s for s, _ in serial] == [0, 1, 2, 3]
    assert any(problems for _, problems in serial)   # a comparison of failures, not of empty lists


def test_chunks_cover_the_seeds_in_order_evenly():
    from mavformation.sweep import chunks
    parts = chunks(range(10, 1010), jobs=2, most=200)
    assert len(parts) % 2 == 0 and max(map(len, parts)) <= 200 and max(map(len, parts)) - min(map(len, parts)) <= 1
    assert [s for p in parts for s in p] == list(range(10, 1010))
    assert chunks(range(3), jobs=4) == [range(0, 1), range(1, 2), range(2, 3)]


def test_a_chunk_that_cannot_be_batched_is_flown_seed_by_seed(monkeypatch):
    from dataclasses import replace
    import mavformation.sweep as sw
    m = replace(paper("balanced-cyclic"), duration_s=15.0, window_s=5.0)

    def refuse(*args, **kwargs):
        raise sw.NotBatchable("as if the seeds' plans differed")

    batched = sw.chunk_problems(m, range(2))
    monkeypatch.setattr(sw, "simulate_seeds", refuse)
    assert sw.chunk_problems(m, range(2)) == batched == [sw.seed_problems(m, s) for s in range(2)]


@pytest.mark.slow
def test_a_sweep_on_a_ray_cluster_finds_what_the_serial_one_does():
    """sweep --ray: the batches as tasks of a Ray cluster (a local one here, started for the
    test), the package shipped with them; the same (seed, problems) rows as seed-by-seed."""
    pytest.importorskip("ray", reason="Ray not installed: pip install 'mavformation[ray]'")
    from mavformation.sweep import sweep, sweep_on_ray
    m = paper("fig9-avoidance-on")
    seeds = range(3, 9)
    on_ray = list(sweep_on_ray(m, seeds, "local"))
    assert on_ray == list(sweep(m, seeds, jobs=1, batched=False))
    assert [s for s, _ in on_ray] == list(seeds)


SWEPT = MISSIONS / "paper" / "fig8c-balanced-triangle.yaml"


def test_into_a_pipe_a_sweep_shows_no_bar():
    p = subprocess.run([sys.executable, "-m", "mavformation", "sweep", str(SWEPT), "--seeds", "3", "--jobs", "1"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "3 seeds" in p.stdout or "/3 seeds" in p.stdout, p.stdout
    assert "seed/s" not in p.stderr and "s/seed" not in p.stderr and "\r" not in p.stderr, p.stderr


@pytest.mark.skipif(shutil.which("tmux") is None, reason="needs tmux for a real terminal")
def test_on_a_terminal_a_sweep_shows_its_seeds_as_a_bar(tmp_path):
    status, screen = in_tmux(f"{sys.executable} -m mavformation sweep {SWEPT} --seeds 3 --jobs 1", tmp_path)
    assert status == "0", screen
    # tqdm's bar, full, left on the screen: "NAME: 100%|████| 3/3 [00:02<00:00, 1.30seed/s]"
    bar = [line for line in screen.splitlines() if "| 3/3 [" in line]
    assert bar and "100%|" in bar[-1] and ("seed/s" in bar[-1] or "s/seed" in bar[-1]), screen
