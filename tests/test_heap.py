"""mavformation.heap: with the thresholds raised, the recorder's sized temporaries (128 ticks by 250
agents) are made again and again without the kernel faulting their pages in each time. Counted
by the kernel (minor page faults), each way in a fresh process, since the setting is the process's."""
import subprocess
import sys

import pytest

# a block's worth of the recorder's temporaries, made and freed 100 times; the faults it took
SCRIPT = """
import resource, sys
import numpy as np
if sys.argv[1] == "keep":
    from mavformation.heap import keep_freed_memory
    assert keep_freed_memory()
x = np.random.default_rng(0).normal(size=(128, 250))
def block():
    return [np.hypot(x, x), np.arctan2(x, x), x * 2.0, x + 1.0]
for _ in range(3):
    block()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(100):
    block()
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""
PAGES_PER_BLOCK = 4 * 128 * 250 * 8 // 4096   # four 256 kB arrays


def _faults(how: str) -> int:
    out = subprocess.run([sys.executable, "-c", SCRIPT, how], capture_output=True, text=True, check=True, timeout=60)
    return int(out.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt: Linux only")
def test_freed_temporaries_are_reused_without_page_faults():
    by_default = _faults("default")
    kept = _faults("keep")
    assert by_default > 10 * PAGES_PER_BLOCK   # glibc's own thresholds: pages handed back and faulted in again
    assert kept < PAGES_PER_BLOCK              # one block's pages at most, over 100 blocks
