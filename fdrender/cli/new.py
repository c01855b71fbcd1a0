"""`fdrender new VOLUME`: a commented starter scene for a volume file (fdrender.run.starter), written to edit."""

from __future__ import annotations

from pathlib import Path

import click

from fdrender.errors import OutputError


@click.command("new")
@click.argument("volume_path", metavar="VOLUME", type=click.Path(exists=True, path_type=Path))
@click.option("-o", "--output", "scene_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="The scene file to write (default: VOLUME's name with .toml, in the current folder).")
@click.option("--force", is_flag=True, help="Overwrite an existing scene file.")
def new(volume_path: Path, scene_path: Path | None, force: bool) -> None:
    """Write a starter scene for VOLUME: its spacing and value range from the file, a transfer function from its
    histogram, a view that frames it. `fdrender VOLUME` renders the same scene without writing it."""
    from fdrender.run import starter  # noqa: PLC0415 - numpy and the volume's reader

    if not starter.is_volume(volume_path):
        raise click.BadParameter(f"{volume_path}: not a volume file fdrender reads (see docs/formats.md)",
                                 param_hint="VOLUME")
    scene_path = scene_path or Path(volume_path.name.split(".")[0] + ".toml")
    if scene_path.exists() and not force:
        raise OutputError(f"{scene_path}: already exists (expected a new file name, or --force to overwrite it)")
    text = starter.starter_text(volume_path, scene_path.absolute().parent)
    from fdrender.run.frames import make_parent  # noqa: PLC0415

    make_parent(scene_path)
    tmp = scene_path.with_name(f".{scene_path.name}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(scene_path)
    except OSError as err:
        raise OutputError(f"{scene_path}: cannot write ({err.strerror or err})") from err
    click.echo(f"wrote {scene_path}: render it with `fdrender {scene_path}`")
