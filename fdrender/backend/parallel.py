"""The process's worker threads for work split into independent parts (the FFTs' slices, the warp's channels)."""

from __future__ import annotations

import concurrent.futures
import os
import threading
from typing import Callable

# (the process that made it, its threads, the pool): a fork makes another, as a forked pool's threads do not exist
_pool: tuple[int, int, concurrent.futures.ThreadPoolExecutor] | None = None
_making = threading.Lock()  # two first calls at once make one pool


def split(work: Callable[[slice], None], count: int, threads: int) -> None:
    """work(part) over 0..count-1 split into min(count, threads) runs of consecutive indices, one per thread, the
    caller's the first. The parts must be independent and release the GIL (numpy's FFTs, scipy.ndimage) to run at
    once; their results must not depend on which part an index falls in, so that the thread count changes no bit."""
    global _pool
    threads = min(count, threads)
    if threads <= 1:
        work(slice(0, count))
        return
    with _making:
        if _pool is None or _pool[0] != os.getpid() or _pool[1] < threads - 1:
            _pool = (os.getpid(), threads - 1,
                     concurrent.futures.ThreadPoolExecutor(threads - 1, thread_name_prefix="fdrender"))
        pool = _pool[2]
    bounds = [count * t // threads for t in range(threads + 1)]
    futures = [pool.submit(work, slice(lo, hi)) for lo, hi in zip(bounds[1:-1], bounds[2:])]
    try:
        work(slice(bounds[0], bounds[1]))
    finally:  # every part done before the caller goes on, even past an error: they write its arrays
        concurrent.futures.wait(futures)
    for future in futures:
        future.result()
