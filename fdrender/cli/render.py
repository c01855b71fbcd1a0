"""`fdrender render`: the scene's frames to their files through fdrender.run.orbit, and the run's summary."""

from __future__ import annotations

from pathlib import Path

import click

from fdrender.cli.helpers import Failure, cache_from, load, show_warnings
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
    scene = _starter_scene(scene_path, overrides, output) or load(scene_path, overrides, output)
    if not range(scene.orbit.frames)[frames or slice(None)]:
        raise click.BadParameter(f"selects none of the {scene.orbit.frames} frames", param_hint="--frames")
    from fdrender.cli.progress import Report  # noqa: PLC0415 - the run's modules: not for --help
    from fdrender.run import orbit  # noqa: PLC0415

    on_cluster = workers is not None or scheduler is not None
    report = Report(quiet=quiet, verbose=verbose, on_cluster=on_cluster)
    try:
        summary = orbit.render_to_files(
            scene, frames, cache=None if no_cache else cache_from(cache_dir), deterministic=deterministic,
            skip_existing=skip_existing, memory_limit=memory_limit, workers=workers, scheduler=scheduler,
            reporter=report)
    except KeyboardInterrupt:
        done = report.written
        what = f" ({done[0]} .. {done[-1]})" if len(done) > 1 else f" ({done[0]})" if done else ""
        click.echo(f"fdrender: interrupted: {len(done)} of {len(range(scene.orbit.frames)[frames or slice(None)])} "
                   f"frames written{what}; run the same command with --skip-existing to render only the rest",
                   err=True)
        click.get_current_context().exit(130)
    _print_summary(summary, quiet=quiet, on_cluster=on_cluster)


def _starter_scene(path: Path, overrides: tuple[str, ...], output: str | None):
    """The starter scene of a volume file given where a scene belongs (fdrender.run.starter), else None."""
    if path.suffix.lower() == ".toml":
        return None
    from fdrender.run import starter  # noqa: PLC0415 - numpy and the volume's reader

    if not starter.is_volume(path):
        return None
    import json  # noqa: PLC0415

    from fdrender.run.load import load_scene_text  # noqa: PLC0415

    click.echo(f"fdrender: {path} is a volume: rendering it with a starter scene (`fdrender new {path}` writes it "
               "to edit)", err=True)
    source = path.absolute().parent / f"{path.name} (starter scene)"
    extra = () if output is None else (f"output.path={json.dumps(output)}",)
    return load_scene_text(starter.starter_text(path, source.parent), source, (*overrides, *extra))


def _print_summary(summary, *, quiet: bool, on_cluster: bool) -> None:
    """The run's last lines on stderr; a frame failed on a cluster: each one's error, and exit 1."""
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
    if summary.movie is not None and not quiet:
        click.echo(f"wrote movie {summary.movie}", err=True)
