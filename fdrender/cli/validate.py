"""`fdrender validate`: the scene checked, and its volume loaded, without rendering."""

from __future__ import annotations

from pathlib import Path

import click

from fdrender.cli.helpers import load
from fdrender.cli.options import output_opt, scene_arg, set_opt


@click.command()
@scene_arg
@output_opt
@set_opt
def validate(scene_path: Path, output: str | None, overrides: tuple[str, ...]) -> None:
    """Check SCENE (every key, and that its volume loads) without rendering."""
    scene = load(scene_path, overrides, output)
    from fdrender.io import volume  # noqa: PLC0415 - numpy: after the scene, so its errors come fast
    from fdrender.run.frames import out_of_memory  # noqa: PLC0415

    with out_of_memory(scene):
        volume.load_volume(scene.volume)
    click.echo(f"ok: {scene_path}")
