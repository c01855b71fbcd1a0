"""fdrender.backend.heap: with keep_pages, a frame's freed arrays come back to the next allocation with their pages,
where glibc's defaults give them back to the system and fault them in again."""

import subprocess
import sys

import pytest

from fdrender.backend import heap

# four 12 MiB arrays written and freed, five times over (after one round that pages the heap in): the page faults
_CYCLES = """
import resource, sys
import numpy as np
from fdrender.backend import heap
if sys.argv[1] == "keep":
    assert heap.keep_pages()
def cycle():
    arrays = [np.ones(3 << 20, np.float32) for _ in range(4)]
    del arrays
cycle()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(5):
    cycle()
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def faults(mode: str) -> int:
    done = subprocess.run([sys.executable, "-c", _CYCLES, mode], capture_output=True, text=True, check=True)
    return int(done.stdout)


@pytest.mark.skipif(heap.glibc_mallopt() is None, reason="the C library is not glibc")
def test_kept_pages_are_not_faulted_in_again():
    """48 MiB written five times: ~10,000 page faults with glibc's defaults (the heap's top given back each time),
    next to none once keep_pages has run."""
    assert faults("default") > 5000
    assert faults("keep") < 500

