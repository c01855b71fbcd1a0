"""fdrender.backend.heap: with keep_pages, the pages of a frame's freed arrays stay with the process for the next
allocation, where glibc's defaults give them back to the system (to be faulted in and zeroed again)."""

import subprocess
import sys

import pytest

from fdrender.backend import heap

# the resident memory (MiB) that four 12 MiB arrays, written and freed, leave behind
_KEPT = """
import os, sys
import numpy as np
from fdrender.backend import heap
if sys.argv[1] == "keep":
    assert heap.keep_pages()
def resident():
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
before = resident()
arrays = [np.ones(3 << 20, np.float32) for _ in range(4)]
del arrays
print(resident() - before)
"""


def kept(mode: str) -> float:
    done = subprocess.run([sys.executable, "-c", _KEPT, mode], capture_output=True, text=True, check=True)
    return float(done.stdout)


@pytest.mark.skipif(heap.glibc_mallopt() is None, reason="the C library is not glibc")
def test_freed_pages_stay_with_the_process():
    """48 MiB written and freed: glibc's defaults give it back (unmapped), keep_pages keeps it for the next array."""
    assert kept("default") < 8
    assert kept("keep") > 40
