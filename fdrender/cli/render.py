"""`fdrender render`: the scene's frames to their files through fdrender.run.orbit, with progress bars, -v lines and the summary."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

import click

from fdrender.cli.helpers import Failure, cache_from, load, say, show_warnings
from fdrender.cli.options import (
    cache_dir_opt,
    frames_opt,
    memory_opt,
    no_cache_opt,
    output_opt,
    quiet_opt,
    scene_arg,
    set_opt,
    verbose_opt,
)
from fdrender.run import orbit


@click.command()
@scene_arg
@output_opt
@set_opt
@frames_opt
@cache_dir_opt
@no_cache_opt
@memory_opt
@quiet_opt
@verbose_opt
@click.option("--deterministic/--fast", default=False, show_default=True,
              help="Deterministic mode (as `check` renders): FFTW estimate plans without wisdom, one BLAS thread.")
@click.option("--skip-existing", is_flag=True,
              help="Skip frames whose file records this scene's hash for that frame and this fdrender version "
                   "(resumes an interrupted orbit).")
@click.option("--workers", type=click.IntRange(min=1), default=None, metavar="N",
              help="Render the frames on a local Dask cluster of N worker processes (needs dask[distributed]).")
@click.option("--scheduler", metavar="ADDRESS", default=None,
              help="Render the frames on the dask.distributed cluster at ADDRESS (e.g. tcp://host:8786); "
                   "--cache-dir must then be a folder every worker shares.")
def render(scene_path: Path, output: str | None, overrides: tuple[str, ...], frames: slice | None,
           cache_dir: Path | None, no_cache: bool, memory_limit: int | None, quiet: bool, verbose: bool,
           deterministic: bool, skip_existing: bool, workers: int | None, scheduler: str | None) -> None:
    """Render SCENE to the image file(s) its [output] section names."""
    if quiet and verbose:
        raise click.UsageError("--quiet and --verbose exclude each other")
    if workers is not None and scheduler is not None:
        raise click.UsageError("--workers and --scheduler exclude each other (--workers starts a local cluster)")
    if scheduler is not None and no_cache:
        raise click.UsageError("--scheduler needs the spectrum cache: its workers map the spectrum from --cache-dir")
    if quiet:
        show_warnings(quiet=True)
    scene = load(scene_path, overrides, output)
    if not range(scene.orbit.frames)[frames or slice(None)]:
        raise click.BadParameter(f"selects none of the {scene.orbit.frames} frames", param_hint="--frames")
    on_cluster = workers is not None or scheduler is not None
    summary = orbit.render_to_files(
        scene, frames, cache=None if no_cache else cache_from(cache_dir), deterministic=deterministic,
        skip_existing=skip_existing, memory_limit=memory_limit, workers=workers, scheduler=scheduler,
        reporter=_Report(quiet=quiet, verbose=verbose, on_cluster=on_cluster))
    if len(summary.skipped) == summary.requested:
        if not quiet:
            click.echo(f"nothing to render: all {summary.requested} frames are written for this scene", err=True)
    elif on_cluster:
        for message in summary.failed.values():
            click.echo(f"fdrender: error: {message}", err=True)
        if summary.stopped:
            click.echo(f"fdrender: error: {summary.stopped}", err=True)
        if summary.failed:
            raise Failure(summary.line())
        if not quiet:
            click.echo(summary.line(), err=True)
    elif not quiet:
        written = [w.path for w in summary.written]
        what = str(written[0]) if len(written) == 1 else f"{len(written)} frames, {written[0]} .. {written[-1]}"
        extra = f" ({len(summary.skipped)} skipped: already written for this scene)" if summary.skipped else ""
        click.echo(f"wrote {what} in {summary.seconds:.2f} s{extra}", err=True)


class _Report(orbit.Reporter):
    """The run's progress on stderr: -v lines, else progress bars where someone watches (see _progress)."""

    def __init__(self, *, quiet: bool, verbose: bool, on_cluster: bool):
        self.verbose, self.on_cluster = verbose, on_cluster
        self.bars = not (quiet or verbose)
        self.bar = None
        self.count = 0

    def rerender(self, frame: int, reason: str) -> None:
        say(self.verbose, reason)

    def skipping(self, frames: list[int]) -> None:
        say(self.verbose, f"skipping {len(frames)} frames already written for this scene")

    def prepared(self, seconds: float) -> None:
        say(self.verbose, f"prepared in {seconds:.2f} s")

    def connected(self, workers: str, address: str) -> None:
        say(self.verbose, f"{workers} at {address}")

    @contextlib.contextmanager
    def rendering(self, frames: list[int], workers: str):
        self.count = len(frames)
        label = f"rendering on {workers}" if self.on_cluster else "rendering"
        with _progress(frames, show=self.bars, label=label) as bar:
            self.bar = bar
            try:
                yield
            finally:
                self.bar = None

    def frame(self, frame: int):
        # a single frame may take minutes: its slices get the bar an orbit's frames would
        return _slice_progress(show=self.bars and self.count == 1)

    def frame_done(self, frame: int, written, error: str | None) -> None:
        if self.bar is not None:
            self.bar.update(1)
        if written is not None:
            on = f" on {written.worker}" if self.on_cluster else ""
            say(self.verbose, f"frame {frame}: {written.seconds:.2f} s{on} -> {written.path}")
        elif error is not None:
            say(self.verbose, f"frame {frame}: failed")


def _progress(indices, *, show: bool, label: str = "rendering"):
    """A progress bar over the frames on stderr when someone is watching it and there is more than one frame
    (None otherwise): its update(1) counts a frame done."""
    if show and len(indices) > 1 and sys.stderr.isatty():
        return click.progressbar(length=len(indices), label=label, file=sys.stderr)
    return contextlib.nullcontext()


@contextlib.contextmanager
def _slice_progress(*, show: bool):
    """render_frame's progress callback: a bar over the frame's slices when someone watches stderr.

    For a single frame, which may take minutes; an orbit has its per-frame bar instead.
    """
    if not (show and sys.stderr.isatty()):
        yield None
        return
    with contextlib.ExitStack() as stack:
        bar, shown = None, 0

        def progress(done: int, total: int) -> None:
            nonlocal bar, shown
            if bar is None:  # the slice count is known once render_frame has planned the view
                bar = stack.enter_context(click.progressbar(length=total, label="rendering", file=sys.stderr))
            bar.update(done - shown)
            shown = done

        yield progress
