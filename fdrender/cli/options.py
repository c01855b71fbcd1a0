"""The options and arguments several commands share, defined once and reused by name (as rasterio's rio does).

Their parsers turn a bad value into a usage error (exit 2) before any command runs. Nothing here, nor in
the command modules, imports the scene model or the run at import: `fdrender --help` needs neither.
"""

from __future__ import annotations

from pathlib import Path

import click

from fdrender.config import DEFAULT_THRESHOLD, MAX_TOLERANCE, RMS_TOLERANCE


def check_set(ctx: click.Context, param: click.Parameter, values: tuple[str, ...]) -> tuple[str, ...]:
    # The syntax is the scene's (split_override); checking it here makes a bad --set a usage error (exit 2).
    from fdrender.scene import split_override  # noqa: PLC0415

    for item in values:
        try:
            split_override(item)
        except ValueError as err:
            raise click.BadParameter(f"{item!r} is {err}") from None
    return values


def parse_frames(ctx: click.Context, param: click.Parameter, value: str | None) -> slice | None:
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


def parse_size(ctx: click.Context, param: click.Parameter, value: str | None) -> int | None:
    if value is None:
        return None
    from fdrender.config import parse_size as parse  # noqa: PLC0415

    try:
        return parse(value)
    except ValueError as err:
        raise click.BadParameter(str(err)) from None


def parse_age(ctx: click.Context, param: click.Parameter, value: str | None) -> float | None:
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


scene_arg = click.argument("scene_path", metavar="SCENE", type=click.Path(dir_okay=True, path_type=Path))
output_opt = click.option("-o", "--output", metavar="PATH", help="Output file (overrides output.path).")
set_opt = click.option(
    "--set", "overrides", multiple=True, metavar="KEY=VALUE", callback=check_set,
    help="Override a scene key with a TOML value, e.g. --set camera.azimuth=30 (repeatable).",
)
frames_opt = click.option(
    "--frames", metavar="START:STOP[:STEP]", callback=parse_frames,
    help="Render only this Python-slice subset of the orbit's frames.",
)
cache_dir_opt = click.option(
    # no file_okay=False: a cache that cannot be used warns and the render goes on without it (as it
    # does for FDRENDER_CACHE_DIR), it does not stop the render
    "--cache-dir", type=click.Path(path_type=Path), default=None,
    help="Where spectra are cached (default: $FDRENDER_CACHE_DIR, else the user cache folder).")
no_cache_opt = click.option("--no-cache", is_flag=True, help="Neither read nor write the spectrum cache.")
memory_opt = click.option(
    "--memory-limit", metavar="SIZE", callback=parse_size,
    help="Memory a render may use, e.g. 4GiB (default: $FDRENDER_MEMORY_LIMIT, else what is available).")
quiet_opt = click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
verbose_opt = click.option("-v", "--verbose", is_flag=True, help="Print per-frame timing to stderr.")


def rule_options(command):
    """The pass rule of `diff` and `check`: --rms, --max, --pixels, --threshold (see golden.rule)."""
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
