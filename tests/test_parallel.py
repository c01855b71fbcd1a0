"""backend.parallel.split: every index once, in runs of consecutive indices, and every part done before an error
comes back."""

import threading
import time

import pytest

from fdrender.backend import parallel


@pytest.mark.parametrize("count, threads", [(1, 4), (3, 4), (7, 3), (10, 2), (5, 1), (0, 2)])
def test_every_index_once_in_min_count_threads_runs(count, threads):
    """The parts cover 0..count-1 once, as min(count, threads) runs of consecutive indices that differ in length
    by at most one; the caller runs the first (the pool the others)."""
    parts, lock = [], threading.Lock()

    def work(part: slice) -> None:
        with lock:
            parts.append((part, threading.current_thread() is threading.main_thread()))

    parallel.split(work, count, threads)
    runs = sorted(part for part, _ in parts)
    covered = [i for part in runs for i in range(part.start, part.stop)]
    assert covered == list(range(count))
    assert len(runs) == max(1, min(count, threads))
    lengths = [part.stop - part.start for part in runs]
    assert max(lengths) - min(lengths) <= 1
    assert [part for part, caller in parts if caller] == [runs[0]]


@pytest.mark.parametrize("failing", [0, 2])
def test_an_error_comes_back_after_every_part_is_done(failing):
    """An error in the caller's part (0) or in a pool thread's (2) is raised to the caller, and only once every
    other part has finished: they write into the caller's arrays."""
    finished = []

    def work(part: slice) -> None:
        if part.start == failing:
            raise RuntimeError(f"part {part.start}")
        time.sleep(0.05)
        finished.append(part.start)

    with pytest.raises(RuntimeError, match=f"part {failing}"):
        parallel.split(work, 4, 4)
    assert sorted(finished) == sorted({0, 1, 2, 3} - {failing})
