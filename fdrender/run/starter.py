"""A starter scene for a volume file: `fdrender new VOLUME` writes it, `fdrender VOLUME` renders it unwritten.

It takes what `fdrender info` knows (the header's spacing, the value range) and the voxels' histogram: a
transfer function that hides the most common value (the background: air, zero) and shows what lies above
Otsu's threshold, a zoom that makes the picture about 512 pixels wide, and the window a mask or label volume
needs (docs/scene.md, "Windows against ringing").
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from fdrender.io import volume as volume_module
from fdrender.scene import VolumeSpec

_TARGET_PIXELS = 512  # the default image's side the zoom aims at
_FEW_VALUES = 16  # integer volumes with at most this many distinct values are masks or labels


def is_volume(path: Path) -> bool:
    """Whether `path` is a volume file (or DICOM folder) fdrender reads, rather than a scene."""
    path = Path(path)
    return path.suffix.lower() != ".toml" and path.exists() and volume_module.volume_format(path.absolute()) is not None


def starter_text(volume_path: Path, scene_folder: Path) -> str:
    """The starter scene's TOML, commented, for the volume file `volume_path` (its volume.path relative to
    `scene_folder`, where the scene file is or stands)."""
    volume_path = Path(volume_path).absolute()
    spec = VolumeSpec(path=volume_path)
    header = volume_module.read_header(spec)
    stated = volume_module.header_spacing(spec)
    data = volume_module.load_volume(spec if header is None or len(header.shape) == 3 else VolumeSpec(path=volume_path,
                                                                                                      index=0))
    spacing = stated or (1.0, 1.0, 1.0)
    nz, ny, nx = data.shape
    lo, hi = float(data.min()), float(data.max())
    relative = Path(os.path.relpath(volume_path, Path(scene_folder).absolute())).as_posix()
    diagonal = math.sqrt(sum((n * s) ** 2 for n, s in zip((nx, ny, nz), spacing, strict=True))) / min(spacing)
    zoom = float(f"{min(max(_TARGET_PIXELS / diagonal, 0.25), 8.0):.2g}")
    values = np.unique(data) if bool(np.all(data == np.round(data))) else None  # integers: maybe labels
    few = values is not None and 2 <= len(values) <= _FEW_VALUES
    lines = [
        f"# A starter scene for {volume_path.name} ({nx} x {ny} x {nz} voxels, values {lo:.6g} .. {hi:.6g}),",
        "# made by `fdrender new`: edit it, then `fdrender THIS.toml`. Every key: docs/scene.md.",
        "",
        "[volume]",
        f'path = "{relative}"',
    ]
    if header is not None and len(header.shape) == 4:
        lines.append(f"index = 0  # which of the {header.shape[0]} volumes of this 4-D file")
    lines.append("# spacing = [1, 1, 1]  # the header's: " + (" x ".join(f"{s:g}" for s in stated) if stated
                                                               else "none stated, so 1"))
    background = _most_common(data, lo, hi)
    if few:
        # a mask or labels: the surface half way up from the background, windowed against the sinc's ringing
        level = 0.5 * (float(values[0]) + float(values[1]))
        lines += [
            'window = "hann"  # a mask or label volume is not band-limited: without it the sinc interpolant rings',
            "",
            "[render]",
            'mode = "iso"',
            f"iso_value = {level:.6g}  # half way from {float(values[0]):g} to {float(values[1]):g}",
        ]
    else:
        threshold = _otsu(data, lo, hi)
        top = float(np.percentile(data, 99.5))
        top = top if top > threshold else hi
        middle = threshold + 0.5 * (top - threshold)
        if background != 0.0:
            lines.append(f"pad_value = {background:.6g}  # the most common value (the background) pads the box")
        lines += [
            "",
            "[render]",
            'mode = "composite"  # or "mip", "xray", or "iso" with iso_value',
            "# shading = true  # Blinn-Phong lighting of every sample (slower: gradients)",
            "",
            "[transfer_function]",
            f"# from the histogram: hidden up to Otsu's threshold {threshold:.6g}, opaque towards the 99.5th "
            f"percentile {top:.6g}",
            "points = [",
            f"    {{ value = {threshold:.6g}, color = [0.3, 0.45, 0.9], opacity = 0.0 }},",
            f"    {{ value = {middle:.6g}, color = [0.9, 0.6, 0.35], opacity = 0.02 }},",
            f"    {{ value = {top:.6g}, color = [1.0, 0.95, 0.85], opacity = 0.3 }},",
            "]",
        ]
    lines += [
        "",
        "[camera]",
        f"zoom = {zoom:g}  # pixels per voxel: the whole box in about {_TARGET_PIXELS} pixels",
        "azimuth = 30",
        "elevation = 20",
        "",
        "[output]",
        f'path = "{volume_path.name.split(".")[0]}.png"',
        "",
        "# [orbit]",
        "# frames = 36  # then output.path needs {frame}, e.g. \"orbit/f_{frame:03d}.png\"; output.movie = \"orbit.mp4\"",
        "",
    ]
    return "\n".join(lines)


def _most_common(data: np.ndarray, lo: float, hi: float) -> float:
    if hi <= lo:
        return lo
    counts, edges = np.histogram(data, bins=256, range=(lo, hi))
    i = int(np.argmax(counts))
    inside = data[(data >= edges[i]) & (data <= edges[i + 1])]
    return float(np.median(inside)) if inside.size else float(edges[i])


def _otsu(data: np.ndarray, lo: float, hi: float) -> float:
    """Otsu's threshold on a 256-bin histogram: the split that maximises the variance between the two classes."""
    if hi <= lo:
        return lo
    counts, edges = np.histogram(data, bins=256, range=(lo, hi))
    centres = 0.5 * (edges[:-1] + edges[1:])
    weight = np.cumsum(counts).astype(np.float64)
    mean = np.cumsum(counts * centres)
    total, grand = weight[-1], mean[-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (grand * weight - mean * total) ** 2 / (weight * (total - weight))
    between = np.nan_to_num(between[:-1], nan=0.0, posinf=0.0)
    return float(edges[int(np.argmax(between)) + 1])
