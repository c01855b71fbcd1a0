"""`fdrender diff` and `fdrender check`: images compared by fdrender.testing's rule; exit 0 when it holds, 1 when not."""

from __future__ import annotations

from pathlib import Path

import click

from fdrender.cli.helpers import cache_from, load
from fdrender.cli.options import (
    cache_dir_opt,
    memory_opt,
    no_cache_opt,
    rule_options,
    scene_arg,
    set_opt,
)
from fdrender.errors import OutputError


@click.command()
@click.argument("result", metavar="A", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.argument("expected", metavar="B", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@rule_options
@click.option("--diff-image", type=click.Path(dir_okay=False, path_type=Path),
              help="Write the amplified difference here (.png or .exr).")
@click.option("--report", "report_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Write the numbers as JSON here.")
@click.pass_context
def diff(ctx: click.Context, result: Path, expected: Path, rms, largest, pixels, threshold: float,
         diff_image: Path | None, report_path: Path | None) -> None:
    """Compare image A with image B per channel: RMS, max, PSNR, share over a threshold. Exit 0: the rule
    holds; 1: it does not (or a file cannot be compared); 2: a bad command line."""
    from fdrender.run.frames import make_parent  # noqa: PLC0415
    from fdrender.testing import compare, golden  # noqa: PLC0415 - numpy
    if diff_image is not None:  # a bad extension is a usage error, before anything is read
        _image_suffix(diff_image, "--diff-image")
    compared = golden.compare_files(result, expected, _rule(rms, largest, pixels, threshold))
    _print_comparison(compared)
    gain = None
    if diff_image is not None:
        make_parent(diff_image)
        gain = golden.write_difference(diff_image, compared)
        click.echo(f"difference image (x{gain:.3g}): {diff_image}")
    if report_path is not None:
        make_parent(report_path)
        compare.write_report(report_path, compare.report(compared.comparison, result, expected,
                                                         settings_differ=compared.settings_differ,
                                                         diff_image=diff_image, gain=gain))
    _verdict(ctx, compared.comparison)


@click.command()
@scene_arg
@click.option("--golden", "golden_path", required=True, metavar="IMAGE",
              type=click.Path(dir_okay=False, path_type=Path), help="The golden image (.exr or .png) to compare with.")
@set_opt
@click.option("--frame", "frame_index", type=click.IntRange(min=0), default=0, show_default=True,
              help="Which frame of the scene's [orbit] to render.")
@rule_options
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
    scene = load(scene_path, overrides, None)
    if frame_index >= scene.orbit.frames:
        raise click.BadParameter(f"{frame_index} is not a frame of the scene's {scene.orbit.frames}",
                                 param_hint="--frame")
    from fdrender.run.frames import out_of_memory  # noqa: PLC0415
    from fdrender.testing import golden  # noqa: PLC0415 - numpy and the renderer
    cache = None if no_cache else cache_from(cache_dir)
    with out_of_memory(scene):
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


def _rule(rms: float | None, largest: float | None, pixels: float | None, threshold: float):
    """The pass rule of diff and check: the limits given, or the cross-machine default when none is."""
    from fdrender.testing import compare  # noqa: PLC0415
    if rms is None and largest is None and pixels is None:
        return compare.Rule(threshold=threshold)
    return compare.Rule(rms=rms, max=largest, pixels=pixels, threshold=threshold)


def _print_comparison(compared) -> None:
    from fdrender.testing import compare  # noqa: PLC0415
    warning = compared.settings_warning()
    if warning:
        import warnings  # noqa: PLC0415

        from fdrender.errors import FdrenderWarning  # noqa: PLC0415
        warnings.warn(warning, FdrenderWarning, stacklevel=2)
    for line in compare.summary(compared.comparison):
        click.echo(line)


def _image_suffix(path: Path, option: str) -> None:
    from fdrender.scene import OUTPUT_EXTENSIONS  # noqa: PLC0415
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
