"""EXR and PNG frames in and out, written atomically: the only OpenImageIO importer."""

from __future__ import annotations

import os
import secrets
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import OpenImageIO as oiio

from fdrender.errors import FdrenderError, OutputError
from fdrender.renderer import colormap
from fdrender.renderer import modes
from fdrender.scene import OUTPUT_EXTENSIONS, PNG_BIT_DEPTHS

if TYPE_CHECKING:  # pipeline imports the stages; image only needs the type
    from fdrender.renderer.pipeline import Frame

# The extensions and PNG bit depths allowed are scene.OUTPUT_EXTENSIONS and scene.PNG_BIT_DEPTHS, one
# list for the scene check and for write_frame's own. OIIO picks a writer from the file name's
# extension, or from a bare format name; we always pass the format name (this table, one entry per
# OUTPUT_EXTENSIONS entry), so the temporary file's name ('.x.png.<hex>.tmp.png') cannot change what
# gets written.
_OIIO_FORMATS = {".exr": "openexr", ".png": "png"}
METADATA_PREFIX = "fdrender:"
_NAME_MAX = 255  # bytes in a file name (Linux, macOS)
# what a PNG is composited over where the scene names no background: opaque black (docs/scene.md, [render])
DEFAULT_PNG_BACKGROUND = (0.0, 0.0, 0.0, 1.0)
# OIIO's PNG writer tags "sRGB" with the sRGB, gAMA 1/2.2 and cHRM chunks and "linear" with gAMA 1.0 alone
_PNG_COLOR_SPACES = {"srgb": "sRGB", "linear": "linear"}
_RGBA = ("R", "G", "B", "A")


def write_frame(
    path: Path,
    frame: Frame,
    *,
    bit_depth: int = 8,
    value_range: tuple[float, float] | None = None,
    metadata: Mapping[str, object] | None = None,
    temporary_tag: str | None = None,
    background: tuple[float, float, float, float] | None = DEFAULT_PNG_BACKGROUND,
    encoding: str = "srgb",
    colormap: str = "gray",
    colorbar: str | None = None,
) -> None:
    """Write a frame to an EXR or PNG file, atomically.

    The file is written to a hidden temporary file in the destination's folder, flushed to disk and
    renamed onto `path`, so `path` holds either its old content or the whole new image, never a part.

    Parameters
    ----------
    path : Path
        Destination; the extension picks the format: one of `scene.OUTPUT_EXTENSIONS`
        {'.exr', '.png'} (any case).
    frame : Frame
        `rgba` (H, W, 4) float32 and `aovs` name -> (H, W) float32.
    bit_depth : {8, 16}
        PNG only (EXR is always 32-bit float): one of `scene.PNG_BIT_DEPTHS`.
    value_range : (lo, hi), optional
        PNG of a 'mip' or 'xray' frame: the value written as 0 and as 1 (clipped outside). None: the
        frame's own minimum and maximum over the pixels with A > 0 (a constant image becomes 0).
    metadata : mapping, optional
        Written as string attributes named 'fdrender:<key>' (EXR header attributes, PNG tEXt chunks).
    temporary_tag : str, optional
        Put in the temporary file's name ('.<name>.<tag>-<hex>.tmp<ext>'), so the run that owns the frames
        can remove what its own killed writers left, and nobody else's (fdrender.run.frames.remove_temporaries).
    background : (r, g, b, a) or None
        PNG only: straight linear RGBA the frame is composited over (None: none, the frame's A is kept).
        Default opaque black.
    encoding : {'srgb', 'linear'}
        PNG only: 'srgb' writes sRGB-encoded code values and tags the file sRGB (sRGB, gAMA, cHRM chunks);
        'linear' writes the linear values as they are, tagged gAMA 1.0.
    colormap : str
        PNG of a 'mip' or 'xray' frame: the colour map of fdrender.renderer.colormap the range maps onto.
    colorbar : str, optional
        PNG of a 'mip' or 'xray' frame: draw the colour map's legend, its range and this unit label in a
        strip right of the frame (the file is wider than the frame by `colorbar_width(height)`).

    Notes
    -----
    EXR: linear, premultiplied 32-bit float RGBA as the frame holds it, then one channel per AOV under
    its own name (e.g. 'Z', 'N.X'); zip compression. No background: A is the coverage.
    PNG: the frame's linear premultiplied colour (a 'mip' or 'xray' value: its colour-map colour, decoded to
    linear, times A) over `background`, in linear light, then straight alpha, then `encoding`, rounded to
    nearest. AOVs are not written to PNG.

    Raises
    ------
    OutputError
        Unknown extension, missing or unwritable folder, bad frame or options, or a failed write;
        the message names the path and the reason. No temporary file is left behind.
    """
    path = Path(path)
    fmt = _format_for(path)
    _check_frame(path, frame)
    attributes = _metadata_attributes(path, metadata)
    if fmt == "openexr":
        pixels, spec = _exr_pixels(frame)
    else:
        pixels, spec = _png_pixels(path, frame, bit_depth, value_range, background, encoding, colormap, colorbar)
    for name, value in attributes.items():
        spec.attribute(name, value)
    _write_atomic(path, fmt, spec, pixels, temporary_tag)


def read_image(path: Path) -> tuple[np.ndarray, list[str], dict]:
    """Read an image file (any format OIIO reads) as float32.

    Returns
    -------
    pixels : ndarray, (H, W, C) float32. Integer formats are normalised to [0, 1]; PNG alpha comes back
        straight (as stored), not premultiplied.
    channels : list of str, the channel names in the order of the last axis of `pixels`.
    metadata : dict, every attribute of the file (metadata from `write_frame` under 'fdrender:<key>').

    Raises
    ------
    FdrenderError
        The file is missing or not a readable image.
    """
    path = Path(path)
    config = oiio.ImageSpec()
    # Without this OIIO premultiplies PNG colour on read, and we would not see the stored values.
    config.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(path), config)
    if inp is None:
        raise FdrenderError(f"{path}: cannot read image ({_first_line(_global_error())})")
    try:
        spec = inp.spec()
        pixels = inp.read_image(oiio.FLOAT)
        if pixels is None or inp.has_error:
            raise FdrenderError(f"{path}: cannot read image ({_first_line(inp.geterror()) or 'unknown error'})")
        channels = list(spec.channelnames)
        metadata = {attr.name: attr.value for attr in spec.extra_attribs}
    except MemoryError as err:
        raise FdrenderError(f"{path}: cannot read image (out of memory for {spec.width}x{spec.height})") from err
    finally:
        inp.close()
    pixels = np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels)
    return pixels, channels, metadata


def read_metadata(path: Path) -> dict[str, str]:
    """The metadata `write_frame` recorded in an image file: 'fdrender:<key>' attributes as {key: value}.

    Reads the header only. A file fdrender did not write gives an empty dict.

    Raises
    ------
    FdrenderError
        The file is missing or not a readable image.
    """
    path = Path(path)
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise FdrenderError(f"{path}: cannot read image ({_global_error()})")
    try:
        attributes = inp.spec().extra_attribs
        return {a.name[len(METADATA_PREFIX):]: str(a.value) for a in attributes if a.name.startswith(METADATA_PREFIX)}
    finally:
        inp.close()


def incomplete(path: Path, shape: tuple[int, int, int] | None = None) -> str | None:
    """Why the image file at `path` does not decode completely (of `shape` (H, W, C) when given), or None.

    Reads every pixel: a PNG cut short by a full disk has a header and metadata that read fine.
    """
    try:
        pixels, _, _ = read_image(path)
    except FdrenderError as err:
        return " ".join(str(err).split())
    if shape is not None and pixels.shape != tuple(shape):
        return f"got {pixels.shape[1]}x{pixels.shape[0]} with {pixels.shape[2]} channels; expected {shape[1]}x{shape[0]} with {shape[2]}"
    return None


# --- pixels per format ---------------------------------------------------------------------------


def _exr_pixels(frame: Frame) -> tuple[np.ndarray, oiio.ImageSpec]:
    height, width = frame.rgba.shape[:2]
    names = list(_RGBA) + list(frame.aovs)
    planes = [np.asarray(frame.rgba, dtype=np.float32)]
    planes += [np.asarray(a, dtype=np.float32)[:, :, None] for a in frame.aovs.values()]
    pixels = np.ascontiguousarray(np.concatenate(planes, axis=2))
    spec = oiio.ImageSpec(width, height, len(names), oiio.FLOAT)  # half would lose depth and values
    spec.channelnames = tuple(names)
    spec.alpha_channel = 3
    spec.z_channel = names.index("Z") if "Z" in names else -1
    spec.attribute("compression", "zip")
    # OIIO stamps EXR headers with the time of writing unless DateTime is set; empty writes none, so
    # the same frame gives the same bytes (golden files, deterministic mode)
    spec.attribute("DateTime", "")
    return pixels, spec


def _png_pixels(path: Path, frame: Frame, bit_depth: int, value_range, background, encoding: str, colormap_name: str,
                colorbar: str | None) -> tuple[np.ndarray, oiio.ImageSpec]:
    if bit_depth not in PNG_BIT_DEPTHS:
        raise OutputError(
            f"{path}: invalid PNG bit depth (got {bit_depth!r}; expected {' or '.join(map(str, PNG_BIT_DEPTHS))})"
        )
    if encoding not in _PNG_COLOR_SPACES:
        raise OutputError(f"{path}: invalid PNG encoding (got {encoding!r}; expected one of {', '.join(_PNG_COLOR_SPACES)})")
    if frame.mode not in modes.MODES:
        raise OutputError(
            f"{path}: cannot map mode {frame.mode!r} to PNG (got {frame.mode!r}; "
            f"expected one of {', '.join(modes.MODES)})"
        )
    straight, value_range = display_rgba(path, frame, value_range, background, colormap_name)
    if colorbar is not None and not modes.get(frame.mode).premultiplied:
        straight = _with_colorbar(straight, value_range, colormap_name, colorbar, background)
    if encoding == "srgb":
        straight[..., :3] = colormap.srgb_encode(straight[..., :3])
    straight = np.clip(np.nan_to_num(straight, nan=0.0), 0.0, 1.0)
    top = (1 << bit_depth) - 1
    dtype, typedesc = (np.uint8, oiio.UINT8) if bit_depth == 8 else (np.uint16, oiio.UINT16)
    # Quantise here rather than in OIIO, so the rounding is ours and documented: round to nearest.
    pixels = np.ascontiguousarray(np.rint(straight * top).astype(dtype))
    height, width = pixels.shape[:2]
    spec = oiio.ImageSpec(width, height, 4, typedesc)
    spec.channelnames = _RGBA
    spec.alpha_channel = 3
    # OIIO assumes premultiplied data and would divide by alpha again; ours is already straight.
    spec.attribute("oiio:UnassociatedAlpha", 1)
    spec.attribute("oiio:ColorSpace", _PNG_COLOR_SPACES[encoding])
    return pixels, spec


def display_rgba(path: Path, frame: Frame, value_range=None, background=DEFAULT_PNG_BACKGROUND,
                 colormap_name: str = "gray") -> tuple[np.ndarray, tuple[float, float] | None]:
    """(straight linear RGBA (H, W, 4) float64 of what a PNG shows, the value range used or None).

    composite and iso frames: their premultiplied colour; mip and xray: the colour map's colour at
    (value - lo) / (hi - lo), clipped to [0, 1], decoded to linear and premultiplied by A. Then over the
    straight linear `background` (None: none), and divided by the resulting alpha.
    """
    rgba = np.asarray(frame.rgba, dtype=np.float64)
    alpha = np.clip(np.nan_to_num(rgba[..., 3], nan=0.0), 0.0, 1.0)
    used = None
    if modes.get(frame.mode).premultiplied:
        premultiplied = np.nan_to_num(rgba[..., :3], nan=0.0)
    else:  # a raw value: the range maps to [0, 1], then the colour map
        lo, hi = used = _value_range(path, rgba, value_range)
        t = (rgba[..., 0] - lo) / (hi - lo) if hi > lo else np.zeros_like(rgba[..., 0])
        premultiplied = colormap.srgb_decode(colormap.lookup(colormap_name, t)) * alpha[..., None]
    if background is not None:
        back = np.asarray(background, dtype=np.float64)
        premultiplied = premultiplied + (1 - alpha[..., None]) * back[:3] * back[3]
        alpha = alpha + (1 - alpha) * back[3]
    with np.errstate(divide="ignore", invalid="ignore"):
        rgb = np.where(alpha[..., None] > 0, premultiplied / alpha[..., None], 0.0)
    return np.concatenate([rgb, alpha[..., None]], axis=2), used


def frame_range(frame: Frame) -> tuple[float, float]:
    """A mip or xray frame's own (min, max) over the pixels with A > 0 ((0, 0) where there is none)."""
    return _value_range(Path("<frame>"), np.asarray(frame.rgba, dtype=np.float64), None)


def colorbar_width(height: int) -> int:
    """The width of the colour-bar strip beside a frame `height` pixels high."""
    margin, bar, text = _colorbar_layout(height)
    return 3 * margin + bar + int(text * 0.62 * 9)


def _colorbar_layout(height: int) -> tuple[int, int, int]:
    """(margin, bar width, font size) in pixels, from the frame's height."""
    return max(2, height // 16), max(4, height // 20), max(8, min(16, height // 12))


def _with_colorbar(straight: np.ndarray, value_range, colormap_name: str, units: str, background) -> np.ndarray:
    """The frame with a strip on its right: the colour map from lo (bottom) to hi (top), the two values and
    the units, over the frame's background; the text is white on a dark background and black on a light one."""
    height = straight.shape[0]
    margin, bar, size = _colorbar_layout(height)
    width = colorbar_width(height)
    back = np.asarray(background if background is not None else (0.0, 0.0, 0.0, 0.0), dtype=np.float64)
    strip = np.empty((height, width, 4))
    strip[...] = back
    top, bottom = margin, height - margin
    t = np.linspace(1.0, 0.0, max(bottom - top, 1))
    strip[top:bottom, margin:margin + bar, :3] = colormap.srgb_decode(colormap.lookup(colormap_name, t))[:, None, :]
    strip[top:bottom, margin:margin + bar, 3] = 1.0
    lo, hi = value_range
    luminance = float(back[:3] @ (0.2126, 0.7152, 0.0722)) * back[3]
    ink = (0.0, 0.0, 0.0, 1.0) if luminance > 0.18 else (1.0, 1.0, 1.0, 1.0)  # 0.18: middle grey in linear light
    buf = oiio.ImageBuf(np.ascontiguousarray(strip, dtype=np.float32))
    x = 2 * margin + bar
    labels = [(f"{hi:.4g}", top + size), (f"{lo:.4g}", bottom)]
    if units:
        labels.append((units, (top + bottom + size) // 2))
    for text, y in labels:
        if not oiio.ImageBufAlgo.render_text(buf, x, int(y), text, size, "", ink):
            _global_error()  # no font: the bar without its labels is still right
    drawn = np.asarray(buf.get_pixels(oiio.FLOAT), dtype=np.float64).reshape(height, width, 4)
    return np.concatenate([straight, drawn], axis=1)


def _value_range(path: Path, rgba: np.ndarray, value_range) -> tuple[float, float]:
    """The (lo, hi) written as 0 and 1. A scene's output.range was checked by the scene already; the
    check here is for callers of write_frame that pass their own, with the same rule (finite lo < hi)."""
    if value_range is not None:
        try:
            lo, hi = (float(v) for v in value_range)
        except (TypeError, ValueError):
            raise OutputError(f"{path}: invalid value range (got {value_range!r}; expected two numbers lo < hi)") from None
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise OutputError(f"{path}: invalid value range (got {value_range!r}; expected finite lo < hi)")
        return lo, hi
    covered = rgba[..., :3][rgba[..., 3] > 0]
    covered = covered[np.isfinite(covered)]
    if covered.size == 0:
        return 0.0, 0.0
    return float(covered.min()), float(covered.max())


# --- validation ----------------------------------------------------------------------------------


def _format_for(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in OUTPUT_EXTENSIONS:
        raise OutputError(
            f"{path}: unknown image format (got extension {path.suffix or '(none)'!r}; "
            f"expected one of {', '.join(OUTPUT_EXTENSIONS)})"
        )
    return _OIIO_FORMATS[suffix]


def _check_frame(path: Path, frame: Frame) -> None:
    rgba = np.asarray(frame.rgba)
    if rgba.ndim != 3 or rgba.shape[2] != 4 or rgba.shape[0] == 0 or rgba.shape[1] == 0:
        raise OutputError(f"{path}: frame is not an RGBA image (got rgba of shape {rgba.shape}; expected (H, W, 4))")
    for name, aov in frame.aovs.items():
        if not isinstance(name, str) or not name or name in _RGBA:
            raise OutputError(
                f"{path}: invalid AOV name (got {name!r}; expected a non-empty name other than R, G, B, A)"
            )
        if np.shape(aov) != rgba.shape[:2]:
            raise OutputError(
                f"{path}: AOV {name!r} does not match the image (got shape {np.shape(aov)}; "
                f"expected {rgba.shape[:2]})"
            )


def _metadata_attributes(path: Path, metadata: Mapping[str, object] | None) -> dict[str, str]:
    out: dict[str, str] = {}
    for key, value in (metadata or {}).items():
        if not isinstance(key, str) or not key:
            raise OutputError(f"{path}: invalid metadata key (got {key!r}; expected a non-empty string)")
        name = key if key.startswith(METADATA_PREFIX) else METADATA_PREFIX + key
        out[name] = str(value)
    return out


# --- atomic write --------------------------------------------------------------------------------


def _write_atomic(path: Path, fmt: str, spec: oiio.ImageSpec, pixels: np.ndarray, tag: str | None = None) -> None:
    folder = path.parent
    try:
        os.stat(folder)
        if len(os.fsencode(path.name)) > _NAME_MAX - 32:  # the temporary name adds '.', a tag and '.tmp<ext>'
            raise OSError(36, "File name too long")
    except FileNotFoundError:
        pass  # said below
    except OSError as err:  # a name longer than the file system takes, a loop of links, ...
        raise OutputError(f"{path}: cannot write: {err.strerror or err}") from err
    if not folder.exists():
        raise OutputError(f"{path}: cannot write: folder {folder} does not exist (expected an existing folder)")
    if not folder.is_dir():
        raise OutputError(f"{path}: cannot write: {folder} is not a folder (expected an existing folder)")
    if path.is_dir():
        raise OutputError(f"{path}: cannot write: it is a folder (expected a file name)")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{path}: cannot write: folder {folder} is not writable (got permission denied)")

    # Hidden, unique, in the same folder (so os.replace is an atomic rename on one file system), and
    # ending in the real extension so even a tool that sniffs the name sees the right format.
    unique = f"{tag}-{secrets.token_hex(6)}" if tag else secrets.token_hex(6)
    tmp = folder / f".{path.name}.{unique}.tmp{path.suffix}"
    done = False
    try:
        failure = _oiio_write(tmp, fmt, spec, pixels)
        if failure:
            raise OutputError(f"{path}: cannot write: {failure}")
        _fsync_file(tmp)
        # OIIO's PNG writer does not report a short write (a full disk leaves 8 KiB and a success), so
        # the file is read back whole before it may replace the old one
        failure = incomplete(tmp, (spec.height, spec.width, spec.nchannels))
        if failure:
            raise OutputError(f"{path}: cannot write: the written file does not read back whole ({failure}; "
                              "is the disk full?)")
        os.replace(tmp, path)
        done = True
        _fsync_dir(folder)
    except OSError as err:
        raise OutputError(f"{path}: cannot write: {err.strerror or err}") from err
    finally:
        if not done:
            try:
                tmp.unlink()
            except FileNotFoundError:
                pass
            except OSError:  # pragma: no cover - nothing more we can do; the real error is raised
                pass


def _oiio_write(tmp: Path, fmt: str, spec: oiio.ImageSpec, pixels: np.ndarray) -> str | None:
    """Write with OIIO; the reason it failed, or None. (OIIO reports errors by return value.)"""
    out = oiio.ImageOutput.create(fmt)
    if out is None:
        return f"no OpenImageIO writer for {fmt!r} ({_global_error()})"
    ok = out.open(str(tmp), spec)
    if ok:
        ok = out.write_image(pixels)
        ok = out.close() and ok  # always close, so the file handle is released before cleanup
    if not ok:
        return out.geterror() or _global_error() or "unknown OpenImageIO error"
    return None


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(folder: Path) -> None:
    # Makes the rename itself durable. Some file systems refuse fsync on a folder; the data is safe anyway.
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _first_line(text: str) -> str:
    return text.strip().splitlines()[0] if text and text.strip() else ""


def _global_error() -> str:
    # Always retrieve OIIO's pending error text: unretrieved errors are printed to stderr at exit.
    return oiio.geterror() or ""
