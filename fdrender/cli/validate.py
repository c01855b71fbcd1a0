"""`fdrender validate`: the scene checked, and its volume loaded, without rendering."""

from __future__ import annotations

from pathlib import Path

import click

from fdrender.cli.helpers import load
from fdrender.cli.options import memory_opt, output_opt, scene_arg, set_opt


@click.command()
@scene_arg
@output_opt
@set_opt
@memory_opt
def validate(scene_path: Path, output: str | None, overrides: tuple[str, ...], memory_limit: int | None) -> None:
    """Check SCENE without rendering: every key, that its volume loads, that the spectrum and every frame fit the
    memory limit as render checks them, and whether the volume is band-limited (a warning where sinc will ring)."""
    scene = load(scene_path, overrides, output)
    from fdrender.io import volume  # noqa: PLC0415 - numpy: after the scene, so its errors come fast
    from fdrender.run.frames import out_of_memory  # noqa: PLC0415

    from fdrender.run import prepare  # noqa: PLC0415

    shape = volume.volume_shape(scene.volume)
    if shape is not None:  # the spectrum's and every frame's memory, refused here as render refuses it
        prepare.check_scene_memory(scene, shape, memory_limit)
        prepare.check_frames_memory(scene, shape, memory_limit)
    with out_of_memory(scene):
        voxels = volume.load_volume(scene.volume)
    if shape is None:  # .npz: the shape is known once loaded
        prepare.check_scene_memory(scene, voxels.shape, memory_limit)
        prepare.check_frames_memory(scene, voxels.shape, memory_limit)
    if scene.render.method == "fourier" and scene.volume.window == "none":
        _warn_if_ringing(scene, voxels)
    click.echo(f"ok: {scene_path}")


def _warn_if_ringing(scene, voxels) -> None:
    """The warning a render gives where the volume is not band-limited, from its spectrum (computed here)."""
    from fdrender.renderer import spectrum  # noqa: PLC0415
    from fdrender.run import prepare  # noqa: PLC0415
    from fdrender.run.frames import out_of_memory  # noqa: PLC0415

    with out_of_memory(scene):
        computed = spectrum.compute_spectrum(voxels, scene.volume.boundary, scene.render.precision,
                                             scene.volume.pad_value)
    prepare.warn_if_ringing(scene, prepare.Prepared(spectrum=computed, spacing=scene.volume.spacing, memory_limit=0))
