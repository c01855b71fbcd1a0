"""What the commands share beyond options: the error exit, the scene with -o, the cache an option names, warnings and -v lines."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import click

if TYPE_CHECKING:
    from fdrender.scene import Scene


class Failure(click.ClickException):
    """An FdrenderError on its way out: exit 1, every line of its message prefixed."""

    exit_code = 1

    def show(self, file=None) -> None:
        for line in self.message.splitlines() or [""]:
            click.echo(f"fdrender: error: {line}", err=True)


def load(scene_path: Path, overrides: tuple[str, ...], output: str | None) -> Scene:
    """The scene with its --set overrides, and -o as one more (validated like output.path)."""
    from fdrender.run.load import load_scene  # noqa: PLC0415

    # json strings are TOML strings
    extra = () if output is None else (f"output.path={json.dumps(output)}",)
    return load_scene(scene_path, (*overrides, *extra))


def cache_from(option: Path | None):
    """The spectrum cache at --cache-dir, else $FDRENDER_CACHE_DIR, else the user cache folder."""
    from fdrender.io.cache import SpectrumCache, resolve_directory  # noqa: PLC0415 - numpy

    return SpectrumCache(resolve_directory(option))


def show_warnings(quiet: bool) -> None:
    """fdrender's warnings as `fdrender: warning: ...` lines on stderr (none with -q)."""
    import warnings  # noqa: PLC0415

    from fdrender.errors import FdrenderWarning  # noqa: PLC0415

    def show(message, category, filename, lineno, file=None, line=None):
        if not quiet:
            click.echo(f"fdrender: warning: {message}", err=True)

    warnings.showwarning = show
    warnings.simplefilter("always", FdrenderWarning)


def say(verbose: bool, message: str) -> None:
    """A -v line on stderr."""
    if verbose:
        click.echo(message, err=True)
