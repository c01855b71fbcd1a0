"""The process's C heap: glibc's malloc told to keep a frame's large per-slice arrays paged in between slices.

A frame allocates arrays of megabytes per slice (a window's gradients, its cell weights and path, the final rays'
stacks), frees them, and allocates the same sizes again. glibc's malloc maps each block above its mmap threshold
anew (the threshold grows only as far as the largest block freed) and unmaps it on free, so every slice faults its
pages in and has the kernel zero them again. With the threshold fixed high and the heap's top kept, a freed block
comes back to the next allocation with its pages. Paired A/B frames (docs/speed.md): the CT head 0.93x, S2 0.94x,
S1 0.97x; S2's peak RSS 827 -> 831 MiB.

The command line (fdrender.cli.main) and the benchmarks, which stand for it, call keep_pages once; a library caller
may. Nothing else changes the process's allocator.
"""

from __future__ import annotations

import ctypes
import functools
import sys

# glibc's mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
# blocks up to this size come from the heap: glibc's own ceiling for its dynamic threshold (32 MiB on 64-bit), above
# any one array a frame makes per slice
MMAP_THRESHOLD = 32 << 20
# free memory at the heap's top kept for the next allocation, not given back to the system
TRIM_THRESHOLD = 256 << 20


@functools.cache
def keep_pages() -> bool:
    """Fix glibc's mmap threshold at MMAP_THRESHOLD and its trim threshold at TRIM_THRESHOLD (once per process);
    True where it did, False where the C library is not glibc (macOS, musl) or refused."""
    mallopt = glibc_mallopt()
    if mallopt is None:
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))


def glibc_mallopt():
    """glibc's mallopt, None where the process's C library is another (musl, macOS's) or none is found."""
    if not sys.platform.startswith("linux"):
        return None
    try:  # glibc's soname; find_library would run ldconfig at every start of the command line
        libc = ctypes.CDLL("libc.so.6")
        mallopt = libc.mallopt
        libc.gnu_get_libc_version  # noqa: B018 - glibc's alone: musl has mallopt but not this
    except (OSError, AttributeError):
        return None
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return mallopt
