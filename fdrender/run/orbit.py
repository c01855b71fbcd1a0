"""A scene's orbit rendered to its files: which frames, where (this process or a dask cluster), the cache, the summary.

What `fdrender render` does between reading the scene and printing the summary, callable from Python without
the command line. Light to import: numpy, pyfftw and the renderer load once a run has a frame to render,
fdrender.run.cluster (and so dask) only for a cluster.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from fdrender.errors import FdrenderError
from fdrender.run import frames as frames_module
from fdrender.run.frames import Summary, Written
from fdrender.scene import Scene

if TYPE_CHECKING:  # numpy: only when a run starts
    from fdrender.io.cache import SpectrumCache

# Summary.workers of a run in this process (also of one that rendered nothing)
ONE_PROCESS = "1 process"


class Reporter:
    """What `render_to_files` tells its caller as the run goes; every method here does nothing.

    Subclass it and override what you want to show (the CLI prints -v lines and draws progress bars
    through one). The calls come in this order: `rerender` and `skipping` (with skip_existing), then
    `prepared` (this process) or `connected` (a cluster), then `rendering` around the frames, with
    `frame` around each frame of this process and `frame_done` as each frame is written.
    """

    def rerender(self, frame: int, reason: str) -> None:
        """skip_existing found a file for `frame` that is not this scene's frame: `reason` says why it is rendered again."""

    def skipping(self, frames: list[int]) -> None:
        """skip_existing leaves these frames (at least one) as they are: their files hold this scene's frames."""

    def prepared(self, seconds: float) -> None:
        """This process has the spectrum (from the cache or computed), `seconds` after the run began."""

    def connected(self, workers: str, address: str) -> None:
        """The cluster at the scheduler `address` has `workers` (e.g. "2 workers") to render the frames."""

    @contextlib.contextmanager
    def rendering(self, frames: list[int], workers: str) -> Iterator[None]:
        """Around the rendering of `frames` on `workers` (Summary.workers); left when they are done or a run fails."""
        yield

    @contextlib.contextmanager
    def frame(self, frame: int) -> Iterator[Callable[[int, int], None] | None]:
        """Around one frame rendered in this process; what it yields is render_frame's progress(done, total) over
        the frame's slices, or None."""
        yield None

    def frame_done(self, frame: int, written: Written | None, error: str | None) -> None:
        """`frame` is written (`written`), or failed on a cluster (`error`, its message), in finishing order."""


def render_to_files(scene: Scene, frames: slice | Iterable[int] | None = None, *, cache: SpectrumCache | None = None,
                    deterministic: bool = False, skip_existing: bool = False, memory_limit: int | None = None,
                    workers: int | None = None, scheduler: str | None = None,
                    reporter: Reporter | None = None) -> Summary:
    """Render the selected frames of the scene's orbit to the files its [output] names, as `fdrender render` does.

    Parameters
    ----------
    scene : Scene
        The scene, e.g. from fdrender.run.load.load_scene.
    frames : slice or iterable of int, optional
        The frames of the orbit to render: a slice of range(scene.orbit.frames) (``--frames``) or frame
        numbers. None: every frame.
    cache : SpectrumCache, optional
        Where the spectrum is found, or stored once computed, and FFTW's wisdom restored from and kept (not in
        deterministic mode). None: the spectrum is computed for this run only; a local cluster (`workers`)
        then shares it through a temporary cache, removed at the end.
    deterministic : bool
        Deterministic mode (fdrender.backend.determinism): FFTW estimate plans without wisdom, one BLAS thread.
    skip_existing : bool
        Leave alone the frames whose file records this scene's hash for that frame and this fdrender's version
        (fdrender.run.frames.reason_to_render): resumes an interrupted orbit.
    memory_limit : int, optional
        Bytes a render may use; None: $FDRENDER_MEMORY_LIMIT, else what is available. The spectrum is computed
        in this process under the whole of it; the frames of a local cluster each get a share of this
        machine's memory unless a limit is given.
    workers : int, optional
        Render on a local dask cluster of this many worker processes (needs dask[distributed]).
    scheduler : str, optional
        Render on the running dask.distributed cluster at this address (e.g. tcp://host:8786); `cache` must
        then be a folder every worker shares.
    reporter : Reporter, optional
        Told of the run's progress (see Reporter); None: nothing is told.

    Returns
    -------
    Summary
        The frames asked for, written, skipped and failed, the workers and the seconds the call took. In this
        process the first frame that fails raises its error (the frames before it are written); on a cluster
        a failing frame does not stop the others: it is in ``summary.failed``, and a connection to the
        scheduler lost mid-orbit leaves the frames not back there too, with ``summary.stopped`` saying why.
        Every frame skipped (``len(summary.skipped) == summary.requested``): nothing was rendered or prepared.

    Raises
    ------
    FdrenderError
        What the CLI reports as ``fdrender: error: ...`` (exit 1): the volume (VolumeError), the memory
        (ResourceError), an output that cannot be written (OutputError), a cluster that cannot be started or
        reached (ClusterError).
    ValueError
        `frames` selects no frame or one the orbit does not have, or both `workers` and `scheduler` are given.

    Examples
    --------
    Frames 0-9 of an orbit, the spectrum from the user's cache (computed and stored the first time):

    >>> from fdrender.io.cache import SpectrumCache, default_directory
    >>> from fdrender.run import load, orbit
    >>> scene = load.load_scene(Path("head.toml"))  # doctest: +SKIP
    >>> summary = orbit.render_to_files(scene, slice(0, 10), cache=SpectrumCache(default_directory()))  # doctest: +SKIP
    >>> print(summary.line())  # doctest: +SKIP
    rendered 10 of 10 frames in 4.12 s (2.43 frames/s) on 1 process, 0 failed
    """
    if workers is not None and scheduler is not None:
        raise ValueError("workers and scheduler exclude each other (workers starts a local cluster)")
    indices = _selected(scene, frames)
    frames_module.check_outputs(scene, indices)
    reporter = reporter or Reporter()
    started = time.perf_counter()
    todo, skipped = _frames_to_render(scene, indices, skip_existing, reporter)
    if not todo:
        return Summary(requested=len(indices), workers=ONE_PROCESS, skipped=skipped,
                       seconds=time.perf_counter() - started, movie=frames_module.write_movie(scene))
    from fdrender.backend import determinism  # noqa: PLC0415 - numpy and pyfftw: only once there is a frame to render

    on_cluster = workers is not None or scheduler is not None
    with contextlib.ExitStack() as stack:
        if workers is not None and cache is None:  # a local cluster's workers share a cache that lives for this run
            import tempfile  # noqa: PLC0415

            from fdrender.io.cache import SpectrumCache  # noqa: PLC0415

            cache = SpectrumCache(Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="fdrender-"))))
        if deterministic:  # plans without wisdom: none is restored or kept
            stack.enter_context(determinism.deterministic())
        elif cache is not None:
            cache.restore_wisdom()
        stack.enter_context(frames_module.out_of_memory(scene))
        if on_cluster:
            summary = _render_on_cluster(scene, todo, skipped, len(indices), cache, workers, scheduler, memory_limit,
                                         deterministic, reporter)
        else:
            summary = _render_here(scene, todo, skipped, len(indices), cache, memory_limit, deterministic, reporter,
                                   started)
            if cache is not None and not deterministic:
                cache.keep_wisdom()
    if not summary.failed and summary.stopped is None:
        summary.movie = frames_module.write_movie(scene)
    summary.seconds = time.perf_counter() - started
    return summary


def _selected(scene: Scene, frames: slice | Iterable[int] | None) -> list[int]:
    count = scene.orbit.frames
    if frames is None or isinstance(frames, slice):
        indices = list(range(count)[frames or slice(None)])
    else:
        indices = [int(f) for f in frames]
        outside = [f for f in indices if not 0 <= f < count]
        if outside:
            raise ValueError(f"frame {outside[0]} is not a frame of the scene's {count}")
    if not indices:
        raise ValueError(f"frames selects none of the {count} frames")
    return indices


def _frames_to_render(scene: Scene, indices: list[int], skip_existing: bool,
                      reporter: Reporter) -> tuple[list[int], list[int]]:
    """(frames to render, frames skipped): with skip_existing, a frame whose file records this scene's hash
    for it and this fdrender's version is skipped; a file there that is not is rendered again, and the
    reporter is told why."""
    if not skip_existing:
        return list(indices), []
    todo, skipped = [], []
    for f in indices:
        why = frames_module.reason_to_render(scene, f)
        (skipped if why is None else todo).append(f)
        if why is not None and "does not exist" not in why:
            reporter.rerender(f, why)
    if skipped:
        reporter.skipping(skipped)
    return todo, skipped


def _render_here(scene: Scene, todo: list[int], skipped: list[int], requested: int, cache, memory_limit: int | None,
                 deterministic: bool, reporter: Reporter, started: float) -> Summary:
    """The frames one after another in this process; the first that fails raises."""
    from fdrender.run.prepare import prepare, warn_if_ringing  # noqa: PLC0415

    prepared = prepare(scene, cache=cache, memory_limit=memory_limit)
    warn_if_ringing(scene, prepared)
    reporter.prepared(time.perf_counter() - started)
    summary = Summary(requested=requested, workers=ONE_PROCESS, skipped=skipped)
    with reporter.rendering(todo, summary.workers):
        for f in todo:
            t0 = time.perf_counter()
            with reporter.frame(f) as progress:
                path = frames_module.render_to_file(scene, prepared, f, deterministic=deterministic, progress=progress)
            written = Written(frame=f, path=path, seconds=time.perf_counter() - t0)
            summary.written.append(written)
            reporter.frame_done(f, written, None)
    return summary


def _render_on_cluster(scene: Scene, todo: list[int], skipped: list[int], requested: int, cache, workers: int | None,
                       scheduler: str | None, memory_limit: int | None, deterministic: bool,
                       reporter: Reporter) -> Summary:
    """The frames on a local cluster of `workers` processes, or on the one at `scheduler`."""
    from fdrender.run import cluster  # noqa: PLC0415 - dask: only for a cluster

    worker_memory_limit = None  # the limit given, else each worker's own default
    if scheduler is not None:
        client_of = cluster.remote_client(scheduler)
    else:
        client_of = cluster.local_client(workers)
        if memory_limit is None:  # the workers' frames share this machine's memory; the spectrum, computed
            from fdrender.config import default_memory_limit  # noqa: PLC0415 - here before they start, has all of it

            worker_memory_limit = default_memory_limit() // workers
    with client_of as client:
        count = len(client.scheduler_info().get("workers", {}))
        summary = Summary(requested=requested, skipped=skipped, workers=f"{count} worker{'s' * (count != 1)}")
        reporter.connected(summary.workers, client.scheduler.address)
        with reporter.rendering(todo, summary.workers):
            try:
                cluster.render_orbit(client, scene, todo, cache=cache, deterministic=deterministic,
                                     memory_limit=memory_limit, worker_memory_limit=worker_memory_limit,
                                     summary=summary, on_done=reporter.frame_done)
            except FdrenderError:
                if summary.stopped is None:  # before any frame was handed out: the error says it all
                    raise
    return summary
