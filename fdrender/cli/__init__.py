"""The fdrender command line: the click group and its entry point; the only place that turns errors into exit codes.

Exit codes: 0 done, 1 an FdrenderError (printed as ``fdrender: error: ...``, no traceback),
2 a bad command line (click's usage errors). ``fdrender SCENE`` is short for ``fdrender render SCENE``.
Each command is a module here (render, validate, new, movie, golden's diff and check, info, bench, cache) that parses
its options, calls the library and prints; options several share are in options.py. The library modules
are imported inside the commands so that ``--help`` and ``validate`` stay fast.
"""

from __future__ import annotations

from typing import NoReturn

import click

from fdrender.backend import heap
from fdrender.cli import bench, cache, golden, info, movie, new, render, validate
from fdrender.cli.helpers import Failure, show_warnings
from fdrender.errors import FdrenderError
from fdrender.version import __version__


class _RenderByDefault(click.Group):
    """A group where a first argument that names no subcommand means ``render``."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        own = {"--help", "-h", "--version"}
        if args and args[0] not in self.commands and args[0] not in own:
            _no_such_command(ctx, args[0], list(self.commands))
            args = ["render", *args]
        return super().parse_args(ctx, args)

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except FdrenderError as err:
            raise Failure(str(err)) from err
        except KeyboardInterrupt:  # 130 = 128 + SIGINT, as shells report it; render says more first
            click.echo("fdrender: interrupted", err=True)
            ctx.exit(130)


def _no_such_command(ctx: click.Context, word: str, commands: list[str]) -> None:
    """A first word that is no file and close to a command's name is a misspelt command, not a scene: usage error."""
    import difflib  # noqa: PLC0415
    from pathlib import Path  # noqa: PLC0415

    if word.startswith("-") or Path(word).exists() or "." in word or "/" in word:
        return
    close = difflib.get_close_matches(word, commands, n=1, cutoff=0.6)
    if close:
        raise click.UsageError(f"no such command {word!r}, did you mean {close[0]!r}? (and no scene file {word!r} "
                               f"exists; commands: {', '.join(sorted(commands))})", ctx)


@click.group("fdrender", cls=_RenderByDefault, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="fdrender")
def cli() -> None:
    """Render volumes described by TOML scene files. `fdrender SCENE` is `fdrender render SCENE`."""
    show_warnings(quiet=False)  # every command prints fdrender's warnings the same way; render's -q silences them


for _command in (render.render, validate.validate, new.new, movie.movie, golden.diff, golden.check, info.info,
                 bench.bench, cache.cache):
    cli.add_command(_command)


def main() -> None:
    """Console-script entry point (``fdrender`` in pyproject.toml)."""
    heap.keep_pages()  # a frame's per-slice arrays reused with their pages (fdrender.backend.heap)
    try:
        cli.main(prog_name="fdrender")
    except SystemExit as done:
        _end(done.code)
    _end(0)


def _end(code) -> NoReturn:
    """Leave the process as the interpreter would, less its last step: wait for the threads and run the exit
    handlers (what Python's shutdown does first), flush the streams, then os._exit. The step left out, tearing the
    modules down, took 0.2-0.35 s after any compiled kernel had run (numba's and llvmlite's objects), against
    0.04 s: 8 % of a warm invocation of the orbit bench. Every file fdrender writes is closed by then."""
    import atexit  # noqa: PLC0415
    import os  # noqa: PLC0415
    import sys  # noqa: PLC0415
    import threading  # noqa: PLC0415

    if code is None:
        status = 0
    elif isinstance(code, int):
        status = code
    else:  # as SystemExit prints a message and exits 1
        print(code, file=sys.stderr)
        status = 1
    threading._shutdown()  # the thread pools' own exit (concurrent.futures registers it there), non-daemon threads
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed or broken pipe: nothing more reaches it
            pass
    os._exit(status)
