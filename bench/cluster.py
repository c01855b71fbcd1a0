"""Benchmark: a 36-frame orbit on a local Dask cluster of 1 and 2 workers against the plain loop in one process.

Steady state: each way renders a short warm-up orbit first (worker imports, numba's compiled kernels,
FFTW plans, the spectrum's mapping), then the timed one. The ways are interleaved, ROUNDS times, because
the machine is shared: the table gives every round. The overhead per frame is the 1-worker orbit's time
less the loop's, over the frames (both use all cores for FFTW and BLAS); starting the cluster is a
separate, once-per-run cost.
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path

import numpy as np
from _common import blob_volume, publish, table, write_scene

from fdrender.io.cache import SpectrumCache
from fdrender.run import cluster, frames
from fdrender.run.frames import Summary
from fdrender.run.load import load_scene
from fdrender.run.prepare import prepare

SIZE = 96  # a frame of about 0.3 s on the 2-core machine: the per-frame overhead shows against it
FRAMES = 36
WARM_UP = 2
ROUNDS = 3


def _loop(scene, cache: SpectrumCache, indices: list[int]) -> float:
    started = time.perf_counter()
    prepared = prepare(scene, cache=cache)
    for f in indices:
        frames.render_to_file(scene, prepared, f, deterministic=False)
    return time.perf_counter() - started


def _on_cluster(client, scene, cache: SpectrumCache, indices: list[int], workers: int) -> tuple[float, Summary]:
    started = time.perf_counter()
    summary = Summary(requested=len(indices), workers=f"{workers} workers")
    cluster.render_orbit(client, scene, indices, cache=cache, deterministic=False, memory_limit=None, summary=summary)
    if summary.failed or len(summary.written) != len(indices):
        raise RuntimeError(f"cluster benchmark: {summary.line()}")
    return time.perf_counter() - started, summary


def main(work: Path) -> None:
    volume = blob_volume(SIZE, work)
    base = load_scene(write_scene(work, volume))
    scene = dataclasses.replace(base, orbit=dataclasses.replace(base.orbit, frames=FRAMES),
                                output=dataclasses.replace(base.output, path=work / "cluster-out" / "f_{frame:02d}.png"))
    cache = SpectrumCache(work / "cluster-cache")
    timed = list(range(FRAMES))
    warm = list(range(WARM_UP))
    # the threads each worker gets: cores / workers (fdrender's choice), and for 2 workers all cores each
    ways = [(1, None), (2, None), (2, os.cpu_count() or 1)]
    names = {(1, None): "1 worker", (2, None): "2 workers", (2, os.cpu_count() or 1): "2 workers, all cores each"}
    times: dict[str, list[float]] = {"plain loop (1 process)": [], **{names[w]: [] for w in ways}}
    starts: dict[int, list[float]] = {1: [], 2: []}
    gaps: list[float] = []  # 1 worker: the orbit's wall time per frame less the time inside its tasks
    _loop(scene, cache, warm)  # fills the cache, compiles, plans
    for _ in range(ROUNDS):
        times["plain loop (1 process)"].append(_loop(scene, cache, timed))
        for workers, threads in ways:
            started = time.perf_counter()
            with cluster.local_client(workers, threads=threads) as client:
                if threads is None:
                    starts[workers].append(time.perf_counter() - started)
                _on_cluster(client, scene, cache, warm, workers)
                wall, summary = _on_cluster(client, scene, cache, timed, workers)
                times[names[(workers, threads)]].append(wall)
                if workers == 1:
                    gaps.append((wall - sum(w.seconds for w in summary.written)) / FRAMES)

    rows = []
    for name, ts in times.items():
        rate = [FRAMES / t for t in ts]
        rows.append([name, " / ".join(f"{t:.1f} s" for t in ts), " / ".join(f"{r:.2f}" for r in rate),
                     f"{np.median(rate):.2f}", f"{1000 * np.median(ts) / FRAMES:.0f} ms"])
    loop = np.array(times["plain loop (1 process)"])
    one = np.array(times["1 worker"])
    overhead = (one - loop) / FRAMES
    speedup = np.median(loop) / np.median(times["2 workers"])
    body = "\n\n".join([
        f"{FRAMES}-frame orbit of the {SIZE}³ blob scene (composite, sampling distance 0.5, default size), "
        f"PNG frames, warm spectrum cache; each way after a {WARM_UP}-frame warm-up, {ROUNDS} interleaved rounds.",
        table(["way", "orbit time (per round)", "frames/s (per round)", "frames/s (median)", "per frame (median)"], rows),
        "- Overhead per frame of the distributed path, 1 worker: its wall time per frame less the time inside "
        "the frame's task (scheduling, the task's and result's transfer, the spectrum cache key computed once "
        "by the client): " + " / ".join(f"{1000 * g:.1f} ms" for g in gaps)
        + f" per round ({100 * np.median(gaps) * FRAMES / np.median(one):.1f} % of the orbit). The same as "
        "1 worker's orbit time less the loop's, per frame: " + " / ".join(f"{1000 * o:+.0f} ms" for o in overhead)
        + " (noisier: two runs' difference on a shared machine).",
        "- Starting the local cluster (per run, not per frame): "
        + ", ".join(f"{w} worker{'s' * (w > 1)} " + " / ".join(f"{s:.1f} s" for s in ss) for w, ss in starts.items()) + ".",
        f"- 2 workers against the loop: {speedup:.2f}x the frames/s. Threads: 1 worker gets "
        f"{cluster.threads_per_worker(1)} FFTW/BLAS threads, each of 2 gets {cluster.threads_per_worker(2)} "
        "(cores / workers); the loop uses all cores. \"All cores each\" gives each of 2 workers as many "
        "threads as the machine has cores (oversubscribed), the choice fdrender does not make.",
    ])
    publish("cluster", "Orbit on a local Dask cluster: 1 and 2 workers against the plain loop",
            ["make bench  # or: python bench/run.py cluster"], body)
