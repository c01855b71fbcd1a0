"""A scene file (or dict) -> the Scene, with the defaults a volume file's header gives (its voxel spacing)."""

from __future__ import annotations

from collections.abc import Collection, Sequence
from pathlib import Path

from fdrender.scene import Scene, VolumeSpec, parse


def load_scene(path: Path, overrides: Sequence[str] = ()) -> Scene:
    """Read and validate the TOML scene file `path` with ``--set`` style `overrides`
    (fdrender.scene.parse.load_scene); volume.spacing defaults to what the volume file's header states."""
    return parse.load_scene(path, overrides, header_spacing=_header_spacing)


def load_scene_text(text: str, path: Path, overrides: Sequence[str] = ()) -> Scene:
    """`load_scene` of TOML text (a starter scene) standing for the scene file `path`."""
    return parse.load_scene_text(text, path, overrides, header_spacing=_header_spacing)


def parse_scene(data: dict, source: Path | None = None, *, overridden: Collection[str] = (),
                voxels_given: bool = False) -> Scene:
    """Validate a TOML-shaped dict (fdrender.scene.parse.parse_scene), with the header's spacing as default."""
    return parse.parse_scene(data, source, overridden=overridden, header_spacing=_header_spacing,
                             voxels_given=voxels_given)


def _header_spacing(spec: VolumeSpec) -> tuple[float, float, float] | None:
    from fdrender.io import volume  # noqa: PLC0415 - numpy and the file's reader: only for scenes with a volume file

    return volume.header_spacing(spec)
