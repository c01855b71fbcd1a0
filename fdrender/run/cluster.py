"""An orbit's frames on a dask.distributed cluster, local or at an address: the only dask importer.

The spectrum is computed once, by the client, into the spectrum cache; every worker maps that entry
(once per worker process, not per frame) from the same directory, which for a remote cluster must be on a
filesystem every worker shares. A worker never computes it: a worker that cannot find the entry fails its
frames saying so. Each frame is one task that renders and writes its file atomically; a worker lost
mid-frame costs that frame, which the scheduler gives to another worker (dask's allowed-failures, 3 by
default, bounds how often), and the rename keeps a file whole even if two workers wrote it.

Start workers with `dask worker --nthreads 1` (and as many --nworkers as the cores allow, FFTW's threads
shared out by FDRENDER_FFT_THREADS): frames in one process take turns, because the FFT plans and their
buffers are per process, so a worker of several threads renders one frame at a time all the same, and
says so once in its log.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

from fdrender.errors import ClusterError, FdrenderError
from fdrender.run import frames as frames_module
from fdrender.scene import Scene

INSTALL_HINT = "pip install 'fdrender[cluster]' (dask[distributed])"
# how long --scheduler waits for the scheduler to answer
CONNECT_SECONDS = 10.0


def _distributed(option: str):
    try:
        import distributed  # noqa: PLC0415 - only orbits on a cluster pay for dask
    except ImportError as err:
        raise ClusterError(f"{option}: dask.distributed is not installed (got {err}; expected {INSTALL_HINT})") from err
    return distributed


def threads_per_worker(workers: int, cores: int | None = None) -> int:
    """The FFTW and BLAS threads each of `workers` processes gets: the cores shared out, at least one."""
    if cores is None:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return max(1, cores // workers)


def worker_environment(threads: int) -> dict[str, str]:
    """The thread settings a worker process starts with (fft.py reads FDRENDER_FFT_THREADS at import;
    OpenBLAS and OpenMP read theirs when they load), so N workers do not oversubscribe the cores."""
    count = str(threads)
    return {"FDRENDER_FFT_THREADS": count, "OPENBLAS_NUM_THREADS": count, "OMP_NUM_THREADS": count,
            "MKL_NUM_THREADS": count, "OMP_WAIT_POLICY": "PASSIVE"}


@contextlib.contextmanager
def local_client(workers: int, threads: int | None = None) -> Iterator[object]:
    """A dask Client of a local cluster of `workers` processes, one task at a time each; closed on exit."""
    distributed = _distributed("--workers")
    threads = threads or threads_per_worker(workers)
    # the HTTP server on a free port (8787 may be taken by another cluster); dask's own log lines stay out of
    # the CLI's output: a lost worker is reported in the summary
    with distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                                  silence_logs=logging.ERROR, env=worker_environment(threads)) as cluster, \
            distributed.Client(cluster) as client:
        yield client


@contextlib.contextmanager
def remote_client(address: str, timeout: float | None = None) -> Iterator[object]:
    """A dask Client of the running scheduler at `address`; closed (the cluster left running) on exit."""
    distributed = _distributed("--scheduler")
    try:
        client = distributed.Client(address, timeout=timeout or CONNECT_SECONDS)
    except (OSError, TimeoutError, ValueError) as err:
        raise ClusterError(f"--scheduler: cannot connect to {address} (got {err or type(err).__name__}; "
                           "expected the address of a running dask scheduler, e.g. tcp://host:8786)") from err
    with client:
        try:  # tasks handed to a cluster without workers would wait for ever
            client.wait_for_workers(1, timeout=timeout or CONNECT_SECONDS)
        except (OSError, TimeoutError) as err:
            raise ClusterError(f"--scheduler: the scheduler at {address} has no workers (got none within "
                               f"{timeout or CONNECT_SECONDS:g} s; expected at least one `dask worker {address}`)") from err
        yield client


@dataclass(frozen=True)
class _Job:
    """What a worker needs for one frame: picklable, with absolute paths (a worker's folder is its own)."""

    scene: Scene
    frame: int
    cache_dir: str | None  # None: a spatial method, whose coefficients each worker computes once
    cache_key: str
    deterministic: bool
    memory_limit: int | None
    run_id: str = ""  # in the temporary files' names, so the run removes its own leftovers, not another's
    cache_shared: bool = False  # the client's cache is a shared one (fdrender.io.cache: its trust rule)


# per worker process: the prepared volume of the last scene (a worker renders one orbit's frames in a row)
_worker_prepared: dict[tuple, object] = {}
# the worker's own log (its handlers show it on the worker's stderr and in client.get_worker_logs())
_worker_log = logging.getLogger("distributed.worker.fdrender")
_warned_threads = False  # per worker process: said once


def _prepared_for(job: _Job):
    """The worker's prepared volume for `job`, mapped from the shared cache the first time; (it, mapped now)."""
    from fdrender.config import default_memory_limit  # noqa: PLC0415
    from fdrender.io.cache import SpectrumCache  # noqa: PLC0415
    from fdrender.renderer import pipeline  # noqa: PLC0415 - runs on the worker
    from fdrender.run.prepare import prepare  # noqa: PLC0415

    # the cache key covers the spectrum, not what prepare does beyond it: the method picks the
    # coefficients of a spatial orbit (cubic's are prefiltered, the others' are the voxels), and the volume
    # spec and precision are named again so that, when in doubt, a worker prepares anew
    scene = job.scene
    key = (job.cache_dir, job.cache_key, scene.render.method, scene.render.precision, scene.volume, job.memory_limit)
    if key in _worker_prepared:
        return _worker_prepared[key], False
    _worker_prepared.clear()  # one volume at a time: the last orbit's mapping is let go
    limit = job.memory_limit if job.memory_limit is not None else default_memory_limit()
    if job.cache_dir is None:
        prepared = prepare(job.scene, memory_limit=limit)
    else:
        spectrum = SpectrumCache(Path(job.cache_dir), shared=job.cache_shared).load(job.cache_key)
        if spectrum is None:
            raise ClusterError(
                f"{job.cache_dir}: the spectrum the client computed is not in this worker's cache (got no entry "
                f"{job.cache_key} on {_worker_name()}; expected --cache-dir on a filesystem every worker shares)")
        prepared = pipeline.Prepared(spectrum=spectrum, spacing=job.scene.volume.spacing, memory_limit=limit)
    _worker_prepared[key] = prepared
    return prepared, True


def _worker_name() -> str:
    try:
        from distributed import get_worker  # noqa: PLC0415 - runs on a worker, where dask is loaded

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"process {os.getpid()}"


def _warn_if_threaded() -> None:
    """Say once, in the worker's log, that a worker of several threads renders its frames one at a time."""
    global _warned_threads
    if _warned_threads:
        return
    try:
        from distributed import get_worker  # noqa: PLC0415 - runs on a worker, where dask is loaded

        worker = get_worker()
    except (ImportError, ValueError):  # not on a worker (a test calling render_job)
        return
    # distributed keeps it in the worker's state machine (2022.11 on), before that on the worker
    nthreads = getattr(getattr(worker, "state", None), "nthreads", None) or getattr(worker, "nthreads", 1)
    if nthreads > 1:
        _warned_threads = True
        _worker_log.warning(
            "fdrender: %s runs %d threads, but its frames are serialised: the FFT plans and their buffers are "
            "per process, so one frame renders at a time (start workers with `dask worker --nthreads 1` and "
            "more --nworkers instead)", _worker_name(), nthreads)


def render_job(job: _Job) -> frames_module.Written:
    """One frame on a worker: map the spectrum (first frame only), render, write. The task dask runs."""
    import time  # noqa: PLC0415

    from fdrender.backend import determinism  # noqa: PLC0415

    started = time.perf_counter()
    _warn_if_threaded()
    prepared, mapped = _prepared_for(job)
    mode = determinism.deterministic() if job.deterministic else contextlib.nullcontext()
    with mode:
        path = frames_module.render_to_file(job.scene, prepared, job.frame, deterministic=job.deterministic,
                                            temporary_tag=job.run_id or None)
    return frames_module.Written(frame=job.frame, path=path, seconds=time.perf_counter() - started,
                                 worker=_worker_name(), mapped_spectrum=mapped)


def render_orbit(client, scene: Scene, frames: list[int], *, cache, deterministic: bool,
                 memory_limit: int | None, summary: frames_module.Summary,
                 on_done: Callable[[int, frames_module.Written | None, str | None], None] | None = None,
                 worker_memory_limit: int | None = None) -> None:
    """Render `frames` of `scene` on the cluster behind `client` into `summary` (written, failed, rerun).

    cache : the SpectrumCache every worker reads (required for method "fourier"). The spectrum is
        computed here, once, before any frame is handed out. Call inside determinism.deterministic()
        when `deterministic`: the spectrum's planner must be the frames'.
    memory_limit : the spectrum's budget here (None: config.default_memory_limit()); it is computed alone,
        before any worker runs.
    worker_memory_limit : each frame's budget on its worker (None: memory_limit, else the worker's own
        default), e.g. a share of this machine's memory for a local cluster.
    on_done(frame, written, error) : called in the client as each frame finishes, in finishing order.
    A frame that fails (its error, or its workers lost too often) is recorded in summary.failed; the
    others go on. A connection to the scheduler lost mid-orbit raises ClusterError once the frames not
    back are recorded as failed and summary.stopped says why.
    """
    distributed = _distributed("--workers")
    from fdrender.io import cache as cache_module  # noqa: PLC0415
    from fdrender.run.prepare import prepare, warn_if_ringing  # noqa: PLC0415

    scene = frames_module.with_absolute_output(scene)
    material = cache_module.key_material(scene)
    key = cache_module.key_of(material)
    fourier = scene.render.method == "fourier"
    if fourier:
        if cache is None:
            raise ClusterError("--no-cache: the workers share the spectrum through the cache "
                               "(got --no-cache; expected a --cache-dir every worker can read)")
        with frames_module.out_of_memory(scene):
            warn_if_ringing(scene, prepare(scene, cache=cache, memory_limit=memory_limit))  # computed and stored, or found
        if not cache.path(key).exists():  # store() warned why
            raise ClusterError(f"{cache.directory}: the spectrum could not be stored in the cache the workers "
                               "read (got no entry after computing it; expected a writable --cache-dir)")
    for f in frames:
        frames_module.make_parent(frames_module.output_path(scene, f))
    cache_dir = str(Path(cache.directory).absolute()) if fourier else None
    per_frame = worker_memory_limit if worker_memory_limit is not None else memory_limit
    run_id = os.urandom(4).hex()
    jobs = {f: _Job(scene=scene, frame=f, cache_dir=cache_dir, cache_key=key, deterministic=deterministic,
                    memory_limit=per_frame, run_id=run_id, cache_shared=bool(cache is not None and cache.shared))
            for f in frames}
    # pure=False: a rerun of the same orbit is new work (the files may have been removed), and the key
    # names the frame for dask's own diagnostics
    futures: dict[object, int] = {}
    cancelled = []
    try:
        for f, job in jobs.items():
            futures[client.submit(render_job, job, pure=False, key=f"fdrender-frame-{f}-{os.urandom(4).hex()}")] = f
        for future in distributed.as_completed(futures):
            f = futures[future]
            written, error = None, None
            if future.status == "finished":
                written = future.result()
                summary.written.append(written)
            elif future.status == "cancelled":
                cancelled.append(f)
                error = (f"frame {f}: not written: it was cancelled (got status cancelled; expected the frame's "
                         "result or its error)")
                summary.failed[f] = error
            else:
                error = _describe(future.exception(), f, distributed)
                summary.failed[f] = error
            if on_done is not None:
                on_done(f, written, error)
    except _DROPPED as err:  # the scheduler or the network went away: what did not come back is failed
        raise _connection_lost(client, frames, summary, f"{type(err).__name__}: {err or 'no detail'}") from err
    if cancelled and getattr(client, "status", "running") != "running":
        # a client that cannot reconnect to its scheduler closes itself and cancels every future it holds
        for f in cancelled:
            del summary.failed[f]
        raise _connection_lost(client, frames, summary, f"the client closed itself after {len(cancelled)} frames "
                                                         "were out, cancelling them")
    _count_reruns(client, futures, summary)
    # every frame is back, written or failed: what this run's killed writers left goes (after a lost
    # connection the workers may still be writing, so their temporaries are left alone)
    frames_module.remove_temporaries([frames_module.output_path(scene, f) for f in frames], run_id)


def _connection_lost(client, frames: list[int], summary: frames_module.Summary, cause: str) -> ClusterError:
    """The frames not back recorded as failed, summary.stopped set; the error to raise."""
    done = {w.frame for w in summary.written} | set(summary.failed)
    missing = [f for f in frames if f not in done]
    for f in missing:
        summary.failed[f] = f"frame {f}: not written: the connection to the cluster was lost before it came back"
    summary.rerun_unknown = "the connection to the cluster was lost"
    summary.stopped = (
        f"{_address(client)}: lost the connection to the scheduler with {len(missing)} of {len(frames)} frames "
        f"not back (got {cause}; expected it to answer until every frame is back; run again with "
        "--skip-existing to render only what is missing)")
    return ClusterError(summary.stopped)


# what a dropped scheduler connection raises in the client: distributed's CommClosedError is an OSError; a
# future cancelled under us raises concurrent.futures' CancelledError (distributed's own) or asyncio's
_DROPPED = (OSError, concurrent.futures.CancelledError, asyncio.CancelledError)


def _count_reruns(client, futures: dict, summary: frames_module.Summary) -> None:
    """The frames rendered again after a lost worker, into summary.rerun; read before the futures are released.

    The scheduler counts, per task, the workers lost while it ran there ("suspicious"). Asking it runs
    fdrender's function there: a scheduler that cannot import fdrender (or any other failure) leaves the
    count unknown, said in the summary, rather than losing the frames' report.
    """
    try:
        lost = client.run_on_scheduler(_lost_worker_counts, [future.key for future in futures])
    except Exception as err:  # noqa: BLE001 - whatever the scheduler raised, the frames are done
        expected = "the scheduler to answer" if isinstance(err, OSError) else "fdrender importable there"
        summary.rerun_unknown = f"got {type(err).__name__}: {err} from the scheduler; expected {expected}"
        return
    summary.rerun.extend(f for future, f in futures.items() if lost.get(future.key, 0) > 0)


def _address(client) -> str:
    try:
        return str(client.scheduler.address)
    except Exception:  # noqa: BLE001 - only for the message
        return "the scheduler"


def _describe(err: BaseException, frame: int, distributed) -> str:
    if isinstance(err, distributed.KilledWorker):
        return (f"frame {frame}: not written: every worker that took it was lost (got {err}; expected a "
                "worker to finish it within dask's distributed.scheduler.allowed-failures)")
    return str(err) if isinstance(err, FdrenderError) else f"frame {frame}: {type(err).__name__}: {err}"


def _lost_worker_counts(keys: list[str], dask_scheduler=None) -> dict[str, int]:
    tasks = dask_scheduler.tasks
    return {key: int(getattr(tasks.get(key), "suspicious", 0) or 0) for key in keys if key in tasks}
