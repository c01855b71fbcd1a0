"""How `fdrender render` shows a run as it goes: -v lines on stderr, else progress bars where someone watches."""

from __future__ import annotations

import contextlib
import sys

import click

from fdrender.cli.helpers import say
from fdrender.run import orbit


class Report(orbit.Reporter):
    """The run's progress on stderr: -v lines, else progress bars where someone watches (see _progress)."""

    def __init__(self, *, quiet: bool, verbose: bool, on_cluster: bool):
        self.verbose, self.on_cluster = verbose, on_cluster
        self.bars = not (quiet or verbose)
        self.bar = None
        self.count = 0
        self.written: list = []  # paths of the frames written, in finishing order (for an interrupted run)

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
            self.written.append(written.path)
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
