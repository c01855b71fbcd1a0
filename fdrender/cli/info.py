"""`fdrender info`: what an image fdrender wrote records, or what a volume file holds."""

from __future__ import annotations

import json
from pathlib import Path

import click


@click.command()
@click.argument("path", type=click.Path(exists=True, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Images: print the recorded metadata as one JSON object.")
@click.option("--index", type=click.IntRange(min=0), default=None, help="4-D data: the volume to describe (default 0).")
def info(path: Path, as_json: bool, index: int | None) -> None:
    """Describe PATH: for an image fdrender wrote, its version, scene hash, method and settings; for a
    volume, its format, shape, dtype, spacing, value range and the memory its spectrum needs."""
    from fdrender.scene import OUTPUT_EXTENSIONS  # noqa: PLC0415
    if path.suffix.lower() in OUTPUT_EXTENSIONS:
        _image(path, as_json)
    elif as_json:
        raise click.BadParameter("--json describes images only", param_hint="--json")
    else:
        _volume(path, index)


def _image(path: Path, as_json: bool) -> None:
    from fdrender.io import image, provenance  # noqa: PLC0415 - OpenImageIO
    recorded = image.read_metadata(path)
    if as_json:
        click.echo(json.dumps(recorded, indent=2, sort_keys=True))
        return
    if not recorded:
        click.echo(f"{path}: no fdrender metadata (not written by fdrender)")
        return
    order = [k for k in ("version", "scene", "scene_hash", "frame", *provenance.SETTINGS, "range", "range_rule")
             if k in recorded]
    for key in dict.fromkeys(order + sorted(recorded)):
        click.echo(f"{key}: {recorded[key]}")


def _volume(path: Path, index: int | None) -> None:
    from fdrender.config import format_size  # noqa: PLC0415
    from fdrender.io import volume  # noqa: PLC0415 - numpy and the format's reader
    from fdrender.scene import VolumeSpec  # noqa: PLC0415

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
    four_d = len(d.header.shape) == 4
    click.echo(f"  band      {_band(VolumeSpec(path=path.absolute(), index=(index or 0) if four_d else index))}")


def _band(spec) -> str:
    """Whether the volume is band-limited, from its spectrum's top octaves (fdrender.renderer.bandlimit)."""
    from fdrender.io import volume  # noqa: PLC0415
    from fdrender.renderer import bandlimit, spectrum  # noqa: PLC0415

    data = volume.load_volume(spec)
    computed = spectrum.compute_spectrum(data, "zero", "float32")
    energies = bandlimit.octave_energies(computed.data, computed.padded_shape)
    ratios = ", ".join(f"{axis} {ratio:.2f}" for axis, (_, ratio) in zip("xyz", energies, strict=True))
    axes = bandlimit.ringing_axes(energies)
    verdict = (f'not band-limited along {", ".join(axes)}: sinc will ring (set volume.window = "hann")' if axes
               else "band-limited enough for sinc")
    return f"top octave / octave below {ratios} ({verdict})"
