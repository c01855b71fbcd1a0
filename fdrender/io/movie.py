"""Movies of an orbit's frames (.mp4, .webm, .gif), written atomically: the only imageio_ffmpeg importer.

imageio-ffmpeg's wheel carries its own ffmpeg, so nothing outside the package registries is needed; it is an
optional dependency (`pip install 'fdrender[movie]'`), imported only when a movie is written or read.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fdrender.errors import OutputError
from fdrender.scene import MOVIE_EXTENSIONS

# ffmpeg's encoder per container, and how quality 1..10 reaches it: x264 and VP9 by their constant rate
# factor (lower is better; 10 -> 10, 8 -> 15, 1 -> 32), a GIF by nothing (its palette is ffmpeg's rgb8)
_CODECS = {".mp4": "libx264", ".webm": "libvpx-vp9", ".gif": "gif"}


def _ffmpeg():
    try:
        import imageio_ffmpeg  # noqa: PLC0415 - optional: only movies need it
    except ImportError:
        raise OutputError("a movie needs imageio-ffmpeg, which is not installed (got no module imageio_ffmpeg; "
                          "expected `pip install 'fdrender[movie]'` or `pip install imageio-ffmpeg`)") from None
    return imageio_ffmpeg


def write_movie(path: Path, frames: Sequence[np.ndarray], *, fps: float = 24.0, quality: int = 8,
                loop: bool = True) -> Path:
    """Encode `frames` ((H, W, 3) uint8 sRGB each, all one size) as the movie `path`, atomically.

    Sizes are padded to even numbers (H.264 and VP9 store colour at half resolution) by repeating the last
    row and column. The movie is written to a hidden temporary file beside `path` and renamed onto it.

    Raises OutputError for an unknown extension, no frames, frames of several sizes, a missing folder, no
    imageio-ffmpeg, or ffmpeg failing (its message).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MOVIE_EXTENSIONS:
        raise OutputError(f"{path}: unknown movie format (got extension {path.suffix or '(none)'!r}; "
                          f"expected one of {', '.join(MOVIE_EXTENSIONS)})")
    if not frames:
        raise OutputError(f"{path}: no frames to put in the movie (expected at least one)")
    shapes = {np.shape(f) for f in frames}
    if len(shapes) > 1:
        raise OutputError(f"{path}: the frames differ in size (got {sorted(shapes)}; expected one size)")
    if not path.parent.is_dir():
        raise OutputError(f"{path}: cannot write: folder {path.parent} does not exist (expected an existing folder)")
    ffmpeg = _ffmpeg()
    height, width = frames[0].shape[:2]
    even = (height + height % 2, width + width % 2)
    params = ["-loop", "0" if loop else "-1"] if suffix == ".gif" else ["-crf", str(round(35 - 2.5 * quality))]
    if suffix == ".webm":
        params += ["-b:v", "0"]  # constant quality: VP9 caps the bitrate otherwise
    tmp = path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp{path.suffix}"
    try:
        writer = ffmpeg.write_frames(str(tmp), (even[1], even[0]), fps=fps, codec=_CODECS[suffix], macro_block_size=1,
                                     pix_fmt_out="rgb8" if suffix == ".gif" else "yuv420p", output_params=params,
                                     ffmpeg_log_level="error")
        writer.send(None)
        for frame in frames:
            pixels = np.asarray(frame, dtype=np.uint8)[..., :3]
            pixels = np.pad(pixels, ((0, even[0] - height), (0, even[1] - width), (0, 0)), mode="edge")
            writer.send(np.ascontiguousarray(pixels))
        writer.close()
        os.replace(tmp, path)
    except (OSError, RuntimeError) as err:
        raise OutputError(f"{path}: cannot write the movie ({err})") from err
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def read_movie(path: Path) -> list[np.ndarray]:
    """The frames of a movie as (H, W, 3) uint8 arrays (for checking what write_movie wrote)."""
    ffmpeg = _ffmpeg()
    reader = ffmpeg.read_frames(str(path))
    meta = next(reader)
    width, height = meta["size"]
    return [np.frombuffer(raw, np.uint8).reshape(height, width, 3).copy() for raw in reader]


def png_frames(paths: Sequence[Path]) -> list[np.ndarray]:
    """The PNG files as (H, W, 3) uint8 sRGB, each over black where it is not opaque."""
    from fdrender.io import image  # noqa: PLC0415 - OpenImageIO

    out = []
    for path in paths:
        pixels, channels, _ = image.read_image(Path(path))
        rgb = pixels[..., :3] if pixels.shape[2] >= 3 else np.repeat(pixels[..., :1], 3, axis=2)
        if "A" in channels:  # straight alpha over black, in linear light
            from fdrender.renderer import colormap  # noqa: PLC0415

            alpha = pixels[..., channels.index("A"), None]
            rgb = colormap.srgb_encode(colormap.srgb_decode(rgb) * alpha)
        out.append(np.rint(np.clip(rgb, 0, 1) * 255).astype(np.uint8))
    return out
