"""CONVENTIONS.md traps handled, not dodged by lucky seeds: each Fig. 8 pattern
reaches its shape from random starts in 20 seeds (about 1 s of simulation each)."""
import pytest

from conftest import paper
from mavformation.report import formation_problems
from mavformation.simulate import simulate

PATTERNS = ["fig8a-balanced-line", "fig8b-uniform-line", "fig8c-balanced-triangle", "fig8d-uniform-triangle"]


@pytest.mark.slow
@pytest.mark.parametrize("name", PATTERNS)
def test_fig8_pattern_from_20_random_starts(name):
    base = paper(name)
    failures = {}
    for seed in range(20):
        m = base.with_seed(seed)
        problems = formation_problems(simulate(m, seed=seed).report, m)
        if problems:
            failures[seed] = problems[0]
    assert not failures, failures
