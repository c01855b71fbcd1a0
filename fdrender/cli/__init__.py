"""The fdrender command line: click commands, and the only place that turns errors into exit codes.

Exit codes: 0 done, 1 an FdrenderError (printed as ``fdrender: error: ...``, no traceback),
2 a bad command line (click's usage errors). ``fdrender SCENE`` is short for ``fdrender render SCENE``.
The library modules are imported inside the commands so that ``--help`` and ``validate`` stay fast.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from pathlib import Path

import click

from fdrender.errors import FdrenderError, OutputError
from fdrender.run.frames import make_parent as _make_parent
from fdrender.run.frames import out_of_memory as _out_of_memory
from fdrender.run.load import load_scene
from fdrender.scene import Scene, split_override
from fdrender.version import __version__


class _Failure(click.ClickException):
    """An FdrenderError on its way out: exit 1, every line of its message prefixed."""

    exit_code = 1

    def show(self, file=None) -> None:
        for line in self.message.splitlines() or [""]:
            click.echo(f"fdrender: error: {line}", err=True)


class _RenderByDefault(click.Group):
    """A group where a first argument that names no subcommand means ``render``."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        own = {"--help", "-h", "--version"}
        if args and args[0] not in self.commands and args[0] not in own:
            args = ["render", *args]
        return super().parse_args(ctx, args)

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except FdrenderError as err:
            raise _Failure(str(err)) from err


def _check_set(ctx: click.Context, param: click.Parameter, values: tuple[str, ...]) -> tuple[str, ...]:
    # The syntax is the scene's (split_override); checking it here makes a bad --set a usage error (exit 2).
    for item in values:
        try:
            split_override(item)
        except ValueError as err:
            raise click.BadParameter(f"{item!r} is {err}") from None
    return values


def _parse_frames(ctx: click.Context, param: click.Parameter, value: str | None) -> slice | None:
    if value is None:
        return None
    parts = value.split(":")
    try:
        if not 2 <= len(parts) <= 3:
            raise ValueError
        start, stop, *step = (int(p) if p.strip() else None for p in parts)
    except ValueError:
        raise click.BadParameter(f"{value!r} is not START:STOP[:STEP] (e.g. 0:10, 5:, ::2)") from None
    if step and step[0] == 0:
        raise click.BadParameter(f"{value!r} has a step of 0")
    return slice(start, stop, step[0] if step else None)


# Options defined once and reused by name (as rasterio's rio does).
scene_arg = click.argument("scene_path", metavar="SCENE", type=click.Path(dir_okay=True, path_type=Path))
output_opt = click.option("-o", "--output", metavar="PATH", help="Output file (overrides output.path).")
set_opt = click.option(
    "--set", "overrides", multiple=True, metavar="KEY=VALUE", callback=_check_set,
    help="Override a scene key with a TOML value, e.g. --set camera.azimuth=30 (repeatable).",
)
frames_opt = click.option(
    "--frames", metavar="START:STOP[:STEP]", callback=_parse_frames,
    help="Render only this Python-slice subset of the orbit's frames.",
)
def _parse_memory(ctx: click.Context, param: click.Parameter, value: str | None) -> int | None:
    if value is None:
        return None
    from fdrender.config import parse_size
    try:
        return parse_size(value)
    except ValueError as err:
        raise click.BadParameter(str(err)) from None


def _parse_age(ctx: click.Context, param: click.Parameter, value: str | None) -> float | None:
    if value is None:
        return None
    units = {"s": 1, "m": 60, "h": 3600, "d": 86400, "w": 604800}
    text = value.strip().lower()
    try:
        number, unit = (float(text[:-1]), units[text[-1]]) if text and text[-1] in units else (float(text), 1)
    except (ValueError, KeyError):
        number, unit = -1, 1
    if not number >= 0:
        raise click.BadParameter(f"{value!r} is not an age (e.g. 30s, 12h, 7d, 2w)")
    return number * unit


cache_dir_opt = click.option(
    # no file_okay=False: a cache that cannot be used warns and the render goes on without it (as it
    # does for FDRENDER_CACHE_DIR), it does not stop the render
    "--cache-dir", type=click.Path(path_type=Path), default=None,
    help="Where spectra are cached (default: $FDRENDER_CACHE_DIR, else the user cache folder).")
no_cache_opt = click.option("--no-cache", is_flag=True, help="Neither read nor write the spectrum cache.")
memory_opt = click.option(
    "--memory-limit", metavar="SIZE", callback=_parse_memory,
    help="Memory a render may use, e.g. 4GiB (default: $FDRENDER_MEMORY_LIMIT, else what is available).")
quiet_opt = click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
verbose_opt = click.option("-v", "--verbose", is_flag=True, help="Print per-frame timing to stderr.")


@click.group("fdrender", cls=_RenderByDefault, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="fdrender")
def cli() -> None:
    """Render volumes described by TOML scene files. `fdrender SCENE` is `fdrender render SCENE`."""
    _show_warnings(quiet=False)  # every command prints fdrender's warnings the same way; render's -q silences them


def _load(scene_path: Path, overrides: tuple[str, ...], output: str | None) -> Scene:
    # -o is one more override, so its value is validated like output.path (json strings are TOML strings)
    extra = () if output is None else (f"output.path={json.dumps(output)}",)
    return load_scene(scene_path, (*overrides, *extra))


@cli.command()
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
        _show_warnings(quiet=True)
    scene = _load(scene_path, overrides, output)
    from fdrender.backend import determinism  # after the scene: its errors come fast
    from fdrender.run import frames as frames_module
    from fdrender.run.prepare import prepare
    indices = range(scene.orbit.frames)[frames or slice(None)]
    if not indices:
        raise click.BadParameter(f"selects none of the {scene.orbit.frames} frames", param_hint="--frames")
    started = time.perf_counter()
    todo, skipped = _frames_to_render(scene, indices, skip_existing, verbose)
    if not todo:
        if not quiet:
            click.echo(f"nothing to render: all {len(indices)} frames are written for this scene", err=True)
        return
    on_cluster = workers is not None or scheduler is not None
    with contextlib.ExitStack() as stack:
        if on_cluster and no_cache:  # a local cluster's workers share a cache that lives for this run
            import tempfile
            cache_dir, no_cache = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="fdrender-"))), False
        cache = None if no_cache else _cache(cache_dir)
        if deterministic:  # plans without wisdom: none is restored or kept
            stack.enter_context(determinism.deterministic())
        elif cache is not None:
            cache.restore_wisdom()
        stack.enter_context(frames_module.out_of_memory(scene))
        if on_cluster:
            summary = _render_on_cluster(scene, todo, skipped, len(indices), cache, workers, scheduler,
                                         memory_limit, quiet, verbose, deterministic)
        else:
            prepared = prepare(scene, cache=cache, memory_limit=memory_limit)
            _say(verbose, f"prepared in {time.perf_counter() - started:.2f} s")
            written = _render_frames(scene, prepared, todo, quiet, verbose, deterministic)
        if cache is not None and not deterministic and not on_cluster:
            cache.keep_wisdom()
    if on_cluster:
        summary.seconds = time.perf_counter() - started
        for message in summary.failed.values():
            click.echo(f"fdrender: error: {message}", err=True)
        if summary.stopped:
            click.echo(f"fdrender: error: {summary.stopped}", err=True)
        if summary.failed:
            raise _Failure(summary.line())
        if not quiet:
            click.echo(summary.line(), err=True)
    elif not quiet:
        what = str(written[0]) if len(written) == 1 else f"{len(written)} frames, {written[0]} .. {written[-1]}"
        extra = f" ({len(skipped)} skipped: already written for this scene)" if skipped else ""
        click.echo(f"wrote {what} in {time.perf_counter() - started:.2f} s{extra}", err=True)


def _frames_to_render(scene: Scene, indices: range, skip_existing: bool, verbose: bool) -> tuple[list[int], list[int]]:
    """(frames to render, frames skipped): with --skip-existing, a frame whose file records this scene's
    hash for it and this fdrender's version is skipped; any other file is rendered again, and -v says why."""
    from fdrender.run import frames as frames_module
    if not skip_existing:
        return list(indices), []
    todo, skipped = [], []
    for f in indices:
        why = frames_module.reason_to_render(scene, f)
        (skipped if why is None else todo).append(f)
        if why is not None and "does not exist" not in why:
            _say(verbose, why)
    _say(verbose and bool(skipped), f"skipping {len(skipped)} frames already written for this scene")
    return todo, skipped


def _render_on_cluster(scene: Scene, todo: list[int], skipped: list[int], requested: int, cache, workers: int | None,
                       scheduler: str | None, memory_limit: int | None, quiet: bool, verbose: bool,
                       deterministic: bool):
    """The frames on a local cluster of `workers` processes, or on the one at `scheduler`; the summary."""
    from fdrender.run import cluster
    from fdrender.run.frames import Summary
    worker_memory_limit = None  # the limit given, else each worker's own default
    if scheduler is not None:
        client_of = cluster.remote_client(scheduler)
    else:
        client_of = cluster.local_client(workers)
        if memory_limit is None:  # the workers' frames share this machine's memory; the spectrum, computed
            from fdrender.config import default_memory_limit  # here before they start, has all of it
            worker_memory_limit = default_memory_limit() // workers
    with client_of as client:
        count = len(client.scheduler_info().get("workers", {}))
        summary = Summary(requested=requested, skipped=skipped, workers=f"{count} worker{'s' * (count != 1)}")
        _say(verbose, f"{summary.workers} at {client.scheduler.address}")
        bar = contextlib.nullcontext()
        if not (quiet or verbose) and len(todo) > 1 and sys.stderr.isatty():
            bar = click.progressbar(length=len(todo), label=f"rendering on {summary.workers}", file=sys.stderr)
        with bar as progress:
            def on_done(frame: int, written, error: str | None) -> None:
                if progress is not None:
                    progress.update(1)
                if written is not None:
                    _say(verbose, f"frame {frame}: {written.seconds:.2f} s on {written.worker} -> {written.path}")
                elif error is not None:
                    _say(verbose, f"frame {frame}: failed")

            try:
                cluster.render_orbit(client, scene, todo, cache=cache, deterministic=deterministic,
                                     memory_limit=memory_limit, worker_memory_limit=worker_memory_limit,
                                     summary=summary, on_done=on_done)
            except FdrenderError:
                if summary.stopped is None:  # before any frame was handed out: the error says it all
                    raise
    return summary


def _render_frames(scene: Scene, prepared, indices: list[int], quiet: bool, verbose: bool,
                   deterministic: bool) -> list[Path]:
    from fdrender.run import frames as frames_module

    written = []
    show = not (quiet or verbose)
    with _progress(indices, show=show) as todo:
        for f in todo:
            t0 = time.perf_counter()
            with _slice_progress(show=show and len(indices) == 1) as progress:
                path = frames_module.render_to_file(scene, prepared, f, deterministic=deterministic, progress=progress)
            written.append(path)
            _say(verbose, f"frame {f}: {time.perf_counter() - t0:.2f} s -> {path}")
    return written


@cli.command()
@scene_arg
@output_opt
@set_opt
def validate(scene_path: Path, output: str | None, overrides: tuple[str, ...]) -> None:
    """Check SCENE (every key, and that its volume loads) without rendering."""
    scene = _load(scene_path, overrides, output)
    from fdrender.io import volume
    with _out_of_memory(scene):
        volume.load_volume(scene.volume)
    click.echo(f"ok: {scene_path}")


# --- golden images: diff, check, info ------------------------------------------------------------------

def _rule(rms: float | None, largest: float | None, pixels: float | None, threshold: float):
    """The pass rule of diff and check: the limits given, or the cross-machine default when none is."""
    from fdrender.testing import compare
    if rms is None and largest is None and pixels is None:
        return compare.Rule(threshold=threshold)
    return compare.Rule(rms=rms, max=largest, pixels=pixels, threshold=threshold)


def _rule_options(command):
    from fdrender.config import DEFAULT_THRESHOLD, MAX_TOLERANCE, RMS_TOLERANCE
    for option in reversed((
        click.option("--rms", type=click.FloatRange(min=0), default=None,
                     help=f"Pass when every channel's RMS difference is at most this (default, with --max: {RMS_TOLERANCE:g})."),
        click.option("--max", "largest", type=click.FloatRange(min=0), default=None,
                     help=f"Pass when every channel's largest difference is at most this (default, with --rms: {MAX_TOLERANCE:g})."),
        click.option("--pixels", type=click.FloatRange(0, 1), default=None,
                     help="Pass when at most this share (0-1) of each channel's pixels differ by more than --threshold."),
        click.option("--threshold", type=click.FloatRange(min=0), default=DEFAULT_THRESHOLD, show_default=True,
                     help="The difference a pixel must exceed to count in --pixels and in the share reported."),
    )):
        command = option(command)
    return command


def _print_comparison(compared) -> None:
    from fdrender.testing import compare
    warning = compared.settings_warning()
    if warning:
        import warnings

        from fdrender.errors import FdrenderWarning
        warnings.warn(warning, FdrenderWarning, stacklevel=2)
    for line in compare.summary(compared.comparison):
        click.echo(line)


@cli.command()
@click.argument("result", metavar="A", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.argument("expected", metavar="B", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@_rule_options
@click.option("--diff-image", type=click.Path(dir_okay=False, path_type=Path),
              help="Write the amplified difference here (.png or .exr).")
@click.option("--report", "report_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Write the numbers as JSON here.")
@click.pass_context
def diff(ctx: click.Context, result: Path, expected: Path, rms, largest, pixels, threshold: float,
         diff_image: Path | None, report_path: Path | None) -> None:
    """Compare image A with image B per channel: RMS, max, PSNR, share over a threshold. Exit 0: the rule
    holds; 1: it does not (or a file cannot be compared); 2: a bad command line."""
    from fdrender.testing import compare, golden
    if diff_image is not None:  # a bad extension is a usage error, before anything is read
        _image_suffix(diff_image, "--diff-image")
    compared = golden.compare_files(result, expected, _rule(rms, largest, pixels, threshold))
    _print_comparison(compared)
    gain = None
    if diff_image is not None:
        _make_parent(diff_image)
        gain = golden.write_difference(diff_image, compared)
        click.echo(f"difference image (x{gain:.3g}): {diff_image}")
    if report_path is not None:
        _make_parent(report_path)
        compare.write_report(report_path, compare.report(compared.comparison, result, expected,
                                                         settings_differ=compared.settings_differ,
                                                         diff_image=diff_image, gain=gain))
    _verdict(ctx, compared.comparison)


@cli.command()
@scene_arg
@click.option("--golden", "golden_path", required=True, metavar="IMAGE",
              type=click.Path(dir_okay=False, path_type=Path), help="The golden image (.exr or .png) to compare with.")
@set_opt
@click.option("--frame", "frame_index", type=click.IntRange(min=0), default=0, show_default=True,
              help="Which frame of the scene's [orbit] to render.")
@_rule_options
@click.option("--results", "results_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("fdrender-results"), show_default=True,
              help="Folder for NAME-result, and on failure NAME-expected and NAME-diff.png, and NAME-report.json.")
@click.option("--regenerate", is_flag=True, help="Write the render as the golden image instead of comparing.")
@click.option("--deterministic/--fast", default=True, show_default=True,
              help="Deterministic mode: FFTW estimate plans without wisdom, one BLAS thread.")
@cache_dir_opt
@no_cache_opt
@memory_opt
@click.pass_context
def check(ctx: click.Context, scene_path: Path, golden_path: Path, overrides: tuple[str, ...], frame_index: int,
          rms, largest, pixels, threshold: float, results_dir: Path, regenerate: bool, deterministic: bool,
          cache_dir: Path | None, no_cache: bool, memory_limit: int | None) -> None:
    """Render one frame of SCENE and compare it with a golden image (exit codes as `diff`)."""
    _image_suffix(golden_path, "--golden")
    if regenerate and not deterministic:
        raise click.UsageError("--regenerate writes goldens in deterministic mode only; leave out --fast")
    scene = _load(scene_path, overrides, None)
    if frame_index >= scene.orbit.frames:
        raise click.BadParameter(f"{frame_index} is not a frame of the scene's {scene.orbit.frames}",
                                 param_hint="--frame")
    from fdrender.testing import golden
    cache = None if no_cache else _cache(cache_dir)
    with _out_of_memory(scene):
        if regenerate:
            golden.regenerate(scene, frame_index, golden_path, cache=cache, memory_limit=memory_limit)
            click.echo(f"wrote golden {golden_path}")
            return
        outcome = golden.check(scene, frame_index, golden_path, results_dir, _rule(rms, largest, pixels, threshold),
                               report=True, deterministic=deterministic, cache=cache, memory_limit=memory_limit)
    if outcome.compared is None:
        raise OutputError(f"{golden_path}: golden image missing (the render is in {outcome.result}; "
                          "check it by eye, then write it as the golden with --regenerate)")
    _print_comparison(outcome.compared)
    for kind in ("result", "expected", "diff", "report"):
        if getattr(outcome, kind) is not None:
            click.echo(f"{kind}: {getattr(outcome, kind)}")
    _verdict(ctx, outcome.compared.comparison)


@cli.command()
@click.argument("path", type=click.Path(exists=True, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Images: print the recorded metadata as one JSON object.")
@click.option("--index", type=click.IntRange(min=0), default=None, help="4-D data: the volume to describe (default 0).")
def info(path: Path, as_json: bool, index: int | None) -> None:
    """Describe PATH: for an image fdrender wrote, its version, scene hash, method and settings; for a
    volume, its format, shape, dtype, spacing, value range and the memory its spectrum needs."""
    from fdrender.scene import OUTPUT_EXTENSIONS
    if path.suffix.lower() in OUTPUT_EXTENSIONS:
        from fdrender.io import image, provenance
        recorded = image.read_metadata(path)
        if as_json:
            click.echo(json.dumps(recorded, indent=2, sort_keys=True))
            return
        if not recorded:
            click.echo(f"{path}: no fdrender metadata (not written by fdrender)")
            return
        order = [k for k in ("version", "scene", "scene_hash", "frame", *provenance.SETTINGS) if k in recorded]
        for key in dict.fromkeys(order + sorted(recorded)):
            click.echo(f"{key}: {recorded[key]}")
        return
    if as_json:
        raise click.BadParameter("--json describes images only", param_hint="--json")
    from fdrender.config import format_size
    from fdrender.io import volume
    from fdrender.scene import VolumeSpec

    d = volume.describe(VolumeSpec(path=path.absolute(), index=index))
    nz, ny, nx = d.shape
    spacing = "not stated (1 unless the scene sets volume.spacing)" if d.header.spacing is None else \
        " x ".join(f"{s:g}" for s in d.header.spacing) + " (x, y, z)"
    click.echo(f"{path}: {d.header.format}")
    click.echo(f"  shape     {nx} x {ny} x {nz} (x, y, z)" + (f", one of {d.header.shape[0]} volumes "
               f"(volume.index = {index or 0})" if len(d.header.shape) == 4 else ""))
    click.echo(f"  dtype     {d.header.dtype.name}" + (", rescaled to float32" if d.header.rescaled else ""))
    click.echo(f"  spacing   {spacing}")
    click.echo(f"  axes      {d.header.orientation}")
    click.echo(f"  values    {d.value_range[0]:g} .. {d.value_range[1]:g}"
               + (f" ({d.non_finite} NaN or infinite voxels: set volume.nan)" if d.non_finite else ""))
    click.echo(f"  spectrum  {format_size(d.spectrum_bytes)} cached, about {format_size(d.peak_bytes)} to compute "
               '(boundary "zero", float32)')


def _image_suffix(path: Path, option: str) -> None:
    from fdrender.scene import OUTPUT_EXTENSIONS
    if path.suffix.lower() not in OUTPUT_EXTENSIONS:
        raise click.BadParameter(f"{path}: unknown image format (got {path.suffix or 'no extension'!r}; "
                                 f"expected one of {', '.join(OUTPUT_EXTENSIONS)})", param_hint=option)


def _verdict(ctx: click.Context, comparison) -> None:
    """The last line and the exit code: 0 when the rule holds, 1 when it does not."""
    if comparison.passed:
        click.echo("pass")
        return
    for failure in comparison.failures:
        click.echo(f"fail: {failure}")
    ctx.exit(1)


def _cache(option: Path | None):
    from fdrender.io.cache import SpectrumCache, resolve_directory
    return SpectrumCache(resolve_directory(option))


def _show_warnings(quiet: bool) -> None:
    """fdrender's warnings as `fdrender: warning: ...` lines on stderr (none with -q)."""
    import warnings

    from fdrender.errors import FdrenderWarning

    def show(message, category, filename, lineno, file=None, line=None):
        if not quiet:
            click.echo(f"fdrender: warning: {message}", err=True)

    warnings.showwarning = show
    warnings.simplefilter("always", FdrenderWarning)


@cli.group("bench")
def bench_group() -> None:
    """Measure fdrender: the paper's experiments, accuracy against speed per method, and stability where methods fail."""


out_dir_opt = click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
                           default=Path("bench/results"), show_default=True, help="Folder for CSV files and images.")


@bench_group.command("paper")
@out_dir_opt
@click.option("--quick", is_flag=True, help="Figure 7 for three methods and one view only (for tests).")
def bench_paper(out_dir: Path, quick: bool) -> None:
    """The paper's Figures 5, 6 and 7 (zoom and shift of a rho_ml slice, iso-surface normals; every method): CSV and images."""
    from fdrender.verify import paper
    for path in paper.run(out_dir, quick):
        click.echo(f"wrote {path}")


@bench_group.command("accuracy")
@out_dir_opt
@click.option("--quick", is_flag=True, help="A small grid of settings (for tests).")
def bench_accuracy(out_dir: Path, quick: bool) -> None:
    """Error against seconds per frame for every method: x-ray of Gaussian blobs, shaded composite and iso of rho_ml, against analytic references."""
    from fdrender.verify import accuracy
    for path in accuracy.run(out_dir, quick=quick):
        click.echo(f"wrote {path}")


@bench_group.command("stability")
@out_dir_opt
@click.option("--quick", is_flag=True, help="Small volumes and fewer settings (for tests).")
def bench_stability(out_dir: Path, quick: bool) -> None:
    """Every method where methods fail: ringing, wrap-around, axis switch, special views, odd shapes, extremes."""
    from fdrender.verify import stability
    paths, outcomes = stability.run(out_dir, quick=quick)
    for path in paths:
        click.echo(f"wrote {path}")
    line = stability.summary(outcomes)
    if any(o.status == "fail" for o in outcomes):
        raise _Failure(f"{line} (the failures are listed at the end of {paths[1]})")
    click.echo(line)


@cli.group("cache")
def cache_group() -> None:
    """Inspect or clear the on-disk spectrum cache."""


@cache_group.command("info")
@cache_dir_opt
def cache_info(cache_dir: Path | None) -> None:
    """List the cached spectra: size, last use and the volume each belongs to."""
    from fdrender.config import format_size

    cache = _cache(cache_dir)
    if cache.directory.exists() and not cache.directory.is_dir():
        raise OutputError(f"{cache.directory}: the cache directory is not a directory")
    entries = cache.entries()
    click.echo(f"{cache.directory}: {len(entries)} entries, {format_size(sum(e.size for e in entries))}")
    for entry in entries:
        m = entry.material or {}
        source = m.get("source") if isinstance(m.get("source"), dict) else {}
        what = source.get("file") or (f"phantom {source['phantom']}" if "phantom" in source else "unreadable header")
        shape = "x".join(str(n) for n in m["shape"]) if m.get("shape") else ""
        used = time.strftime("%Y-%m-%d %H:%M", time.localtime(entry.modified))
        boundary = m.get("boundary")
        boundary = "/".join(map(str, boundary)) if isinstance(boundary, list) else boundary
        details = ", ".join(x for x in (shape, boundary, m.get("precision")) if x)
        click.echo(f"  {entry.path.name}  {format_size(entry.size):>10}  used {used}  {what}"
                   + (f" ({details})" if details else ""))


@cache_group.command("clear")
@cache_dir_opt
@click.option("--older-than", metavar="AGE", callback=_parse_age, help="Only entries unused for AGE (e.g. 7d, 12h).")
@click.option("--max-size", metavar="SIZE", callback=_parse_memory,
              help="Remove the least recently used entries until the total is at most SIZE.")
def cache_clear(cache_dir: Path | None, older_than: float | None, max_size: int | None) -> None:
    """Remove cached spectra: all, or by age and total size."""
    from fdrender.config import format_size

    cache = _cache(cache_dir)
    if cache.directory.exists() and not cache.directory.is_dir():
        raise OutputError(f"{cache.directory}: the cache directory is not a directory")
    removed = cache.clear(older_than=older_than, max_total=max_size)
    click.echo(f"removed {len(removed)} entries, {format_size(sum(e.size for e in removed))} from {cache.directory}")


def _say(verbose: bool, message: str) -> None:
    if verbose:
        click.echo(message, err=True)


def _progress(indices, *, show: bool):
    """A progress bar on stderr when someone is watching it and there is more than one frame."""
    if show and len(indices) > 1 and sys.stderr.isatty():
        return click.progressbar(indices, label="rendering", file=sys.stderr)
    return contextlib.nullcontext(indices)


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


def main() -> None:
    """Console-script entry point (``fdrender`` in pyproject.toml)."""
    cli.main(prog_name="fdrender")
