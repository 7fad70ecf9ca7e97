"""The allocator told to keep the memory numpy frees, for the compiled engine's two threads.

glibc's malloc hands an array over 128 kB (at first) to the kernel as a mapping of its own and
gives it back when it is freed. The recorder at 250 agents makes such temporaries a dozen times a
block (128 ticks by 250 agents, 256 kB each), so every one of them is page-faulted in anew, and every
``munmap`` interrupts the other thread's core to flush its TLB. On this machine (a VM, where such
an interrupt costs a VM exit) the loop on the other thread flew 30 % slower for it (docs/speed.md).
With the thresholds raised, freed blocks stay in the heap and the next temporary reuses them.
"""
from __future__ import annotations

import ctypes
import sys

# glibc's malloc.h; the largest threshold it takes on 64-bit (DEFAULT_MMAP_THRESHOLD_MAX)
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD_BYTES = 32 * 1024 * 1024
TRIM_THRESHOLD_BYTES = 2 * MMAP_THRESHOLD_BYTES   # the heap's free top given back past this


def keep_freed_memory() -> bool:
    """Raise the process's mmap and trim thresholds (glibc's ``mallopt``); True if it took them.
    Elsewhere (another C library, another system) nothing changes, and False says so."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):   # musl has no mallopt to find
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(mallopt(M_TRIM_THRESHOLD,
                                                                                   TRIM_THRESHOLD_BYTES))
