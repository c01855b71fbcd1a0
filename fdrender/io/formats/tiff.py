"""TIFF stacks (pages are z) through tifffile, with ImageJ's slice spacing; axes as stored."""

from __future__ import annotations

import math

import numpy as np

from fdrender.io.formats import Format, Header, Notes, Probe, register
from fdrender.io.formats._checks import _fail

_SPATIAL = {"Z", "Q", "I", "Y", "X"}  # Q and I: tifffile's names for pages of unknown meaning


def _series(path):
    import tifffile

    try:
        tif = tifffile.TiffFile(str(path))
    except Exception as err:
        raise _fail(path, "not a readable TIFF file", err, "a TIFF stack tifffile can read") from err
    return tif


def header(path) -> Header:
    with _series(path) as tif:
        series = tif.series[0]
        shape, axes = tuple(int(n) for n in series.shape), series.axes
        keep = [i for i, n in enumerate(shape) if n > 1 or axes[i] in "YX"]
        shape, axes = tuple(shape[i] for i in keep), "".join(axes[i] for i in keep)
        extra = [a for a in axes if a not in _SPATIAL]
        if len(shape) - len(extra) == 2:  # one page, perhaps of RGB samples
            raise _fail(path, "a single 2-D image, not a stack", f"axes {axes}, shape {shape}",
                        "a multi-page TIFF stack")
        if len(shape) not in (3, 4) or len(extra) > 1 or (len(shape) == 4 and not extra):
            raise _fail(path, "not a 3-D stack", f"axes {axes}, shape {shape}",
                        "pages of Y x X images, with at most one channel or time axis (volume.index)")
        spacing = _spacing(tif)
        if extra:
            at = axes.index(extra[0])
            shape = (shape[at], *shape[:at], *shape[at + 1:])
        return Header("TIFF", shape, np.dtype(series.dtype), spacing, f"pages are z, stored axes {axes}")


def _spacing(tif) -> tuple[float, float, float] | None:
    page = tif.pages[0]
    tags = page.tags
    if "XResolution" not in tags or "YResolution" not in tags:
        return None
    xr, yr = tags["XResolution"].value, tags["YResolution"].value
    if not (xr[0] and xr[1] and yr[0] and yr[1]):  # a resolution of 0 (or 0 units) states no spacing
        return None
    sx, sy = xr[1] / xr[0], yr[1] / yr[0]  # resolution is pixels per unit
    meta = tif.imagej_metadata or {}
    sz = float(meta.get("spacing", sx))
    if not all(math.isfinite(s) and s > 0 for s in (sx, sy, sz)):
        return None
    return (float(sx), float(sy), sz)


def read(path, header: Header, index: int | None) -> np.ndarray:
    with _series(path) as tif:
        try:
            data = tif.series[0].asarray()
        except Exception as err:
            raise _fail(path, "damaged TIFF data", err, "complete pages") from err
        axes = tif.series[0].axes
    keep = [i for i, n in enumerate(data.shape) if n > 1 or axes[i] in "YX"]
    data = data.reshape([data.shape[i] for i in keep])
    axes = "".join(axes[i] for i in keep)
    extra = [a for a in axes if a not in _SPATIAL]
    if extra:  # header made it the first of four axes, which volume.index picks from
        data = np.moveaxis(data, axes.index(extra[0]), 0)
        data = data[index] if index is not None else data
    return data


def magic(probe: Probe) -> int | None:
    return 0 if probe.head[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+") else None


FORMAT = register(Format(
    "TIFF", "multi-page TIFF stacks (microscopy, ImageJ hyperstacks), one page per z slice", (".tif", ".tiff"),
    40, header, read,
    Notes(signature="`II*`, `MM*` (or BigTIFF's `II+`, `MM+`) at byte 0",
          layout="the first series' shape, axes and type",
          spacing="XResolution, YResolution; z from ImageJ's spacing, else x's",
          stacks="one channel or time axis (C, T, S, ...)",
          compression="what tifffile decodes (LZW, deflate, ...)",
          data_files="",
          library="tifffile"),
    magic=magic))
