"""The final 2D warp: resample the intermediate image at the final pixels' positions.

The warp filter bounds the accuracy of the whole pipeline (docs/design.md §2): on features 3 pixels wide a
Catmull-Rom warp costs ~1e-3 relative error, the paper's D0 C3 4EF ~4e-4, the quintic B-spline ~1e-6, so
'bspline5' is the default.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fdrender.renderer.spatial import kernel_taps
from fdrender.scene import WARP_FILTERS as NAMES
from fdrender.scene.vocabulary import Entry

# Samples of margin the intermediate image keeps around what the final image needs: the quintic
# spline's prefilter is recursive and its boundary effect decays as 0.43^n (1e-6 at 16 samples). The
# local filters need their reach (WarpFilter.reach, at most 3), well inside it.
MARGIN = 16


@dataclass(frozen=True)
class WarpFilter:
    """One render.warp filter: how it samples a 2D image at fractional (rows, cols), zero outside, and how far
    it carries a jump, in samples either side (its kernel's support; see warp_surface)."""

    name: str
    summary: str
    reach: int
    sample: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
    spline_order: int | None = None  # the B-splines': what kernels.spline_sample computes with scipy's bits


FILTERS: dict[str, WarpFilter] = {}


def register(name: str, summary: str, reach: int, position: float, spline_order: int | None = None):
    """Decorator: the function sample(image, rows, cols) is the warp filter `name`, a value render.warp accepts."""

    def add(sample):
        FILTERS[name] = WarpFilter(name, summary, reach, sample, spline_order)
        NAMES.add(Entry(name, summary, position))
        return sample

    return add


def _spline(order: int):
    def sample(image: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        from scipy import ndimage  # noqa: PLC0415 - loads with the first frame, not when a scene is read

        return ndimage.map_coordinates(image.astype(np.float64), [rows, cols], order=order, mode="constant",
                                       cval=0.0, prefilter=order > 1)

    return sample


def _coefficients(image: np.ndarray, order: int) -> np.ndarray:
    """The B-spline coefficients _spline(order) samples, made as map_coordinates makes them (mode "constant" pads
    nothing first), in float64."""
    from scipy import ndimage  # noqa: PLC0415

    image = image.astype(np.float64)
    return ndimage.spline_filter(image, order, output=np.float64, mode="constant") if order > 1 else image


# The splines' prefilter rings further than their reach (0.43^n for the quintic), but a wider reach measured
# worse: near a silhouette the surface is steep enough to count as a jump, and the nearest sample's depth is
# then up to half a sample's slope off (0.09 against 0.04 voxel units on a Gaussian sphere; rho_ml gained 1 degree).
register("bspline5", "the interpolating quintic B-spline (prefiltered): ~1e-6 on features 3 pixels wide; the default",
         reach=3, position=1, spline_order=5)(_spline(5))
register("bspline3", "the interpolating cubic B-spline (prefiltered)", reach=2, position=2, spline_order=3)(_spline(3))
register("linear", "bilinear (cannot ring; classic shear-warp's warp)", reach=1, position=5,
         spline_order=1)(_spline(1))


def _separable(filter: str, image: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Separable interpolation of a 2D image by one of spatial.kernel_taps' filters (4x4 Catmull-Rom, 6x6
    D0 C3 4EF); zero outside the image."""
    r0, c0 = np.floor(rows), np.floor(cols)
    offsets, wr = kernel_taps(filter, rows - r0)
    _, wc = kernel_taps(filter, cols - c0)
    # zeros wide enough for every tap: clipped indices then land in them for positions far outside
    pad = max(-offsets[0], offsets[-1])
    padded = np.pad(image, pad)
    out = np.zeros(rows.shape, dtype=np.float64)
    for a, weight_r in zip(offsets, wr, strict=True):
        rr = np.clip(r0.astype(np.int64) + a + pad, 0, padded.shape[0] - 1)
        for b, weight_c in zip(offsets, wc, strict=True):
            cc = np.clip(c0.astype(np.int64) + b + pad, 0, padded.shape[1] - 1)
            out += weight_r * weight_c * padded[rr, cc]
    return out


register("catmull-rom", "Catmull-Rom, 4x4 taps: ~1e-3 on features 3 pixels wide", reach=2,
         position=3)(lambda image, rows, cols: _separable("catmull-rom", image, rows, cols))
register("d0c3-4ef", "Moller et al.'s D0 C3 4EF, 6x6 taps (the paper's warp filter): ~4e-4", reach=3,
         position=4)(lambda image, rows, cols: _separable("d0c3-4ef", image, rows, cols))


def warp(channels: np.ndarray, rows: np.ndarray, cols: np.ndarray, filter: str = "bspline5",
         kernels=None) -> np.ndarray:
    """Sample (C, G_i, G_j) intermediate channels at fractional (rows, cols) of shape (H, W).

    filter : a name in FILTERS (render.warp's vocabulary)
    kernels : fdrender.renderer.kernels where the caller has them loaded (modes.loaded_kernels): the B-splines then
        sample through kernels.spline_sample, with scipy's bits; None: scipy's map_coordinates

    Returns (C, H, W) in the channels' dtype.
    """
    from fdrender.backend import fft, parallel  # noqa: PLC0415 - with the first frame, not when a scene is read

    out = np.empty((channels.shape[0],) + rows.shape, dtype=channels.dtype)
    chosen = FILTERS[filter]
    if chosen.spline_order is not None and kernels is not None and rows.size:
        # scipy's prefilter a channel per thread, then its sampling,
        # compiled, every channel of a point at once, by rows per thread (the same bits: kernels.spline_sample)
        order = chosen.spline_order
        coefficients = np.empty(channels.shape, dtype=np.float64)

        def prefilter(part: slice) -> None:
            for c in range(part.start, part.stop):
                coefficients[c] = _coefficients(channels[c], order)

        parallel.split(prefilter, channels.shape[0], fft.THREADS)
        at_rows = np.ascontiguousarray(rows, dtype=np.float64).reshape(rows.shape[0], -1)
        at_cols = np.ascontiguousarray(cols, dtype=np.float64).reshape(at_rows.shape)
        lines = out.reshape(out.shape[0], *at_rows.shape)
        parallel.split(lambda part: kernels.spline_sample(coefficients, at_rows, at_cols, order, lines, part.start,
                                                          part.stop), at_rows.shape[0], fft.THREADS)
        return out
    sample = chosen.sample

    def channels_of(part: slice) -> None:
        for c in range(part.start, part.stop):
            out[c] = sample(channels[c], rows, cols)

    # a channel per thread (scipy.ndimage releases the GIL; S2's four channels took 0.22 s alone, 0.14 s on two):
    # the warp comes once compositing is done, so every core is free
    parallel.split(channels_of, channels.shape[0], fft.THREADS)
    return out


def warp_surface(channels: np.ndarray, rows: np.ndarray, cols: np.ndarray, filter: str, jump: float,
                 on_surface: np.ndarray, kernels=None) -> np.ndarray:
    """Warp a surface's channels (C, G_i, G_j), depth first, like `warp`, except across occlusions.

    Where one surface hides another the depth jumps between neighbouring samples, and any filter would
    blend the two into a depth and a normal of neither. Final pixels whose filter footprint holds a jump
    of more than `jump` (in the depth's units) between two samples `on_surface` take the nearest sample
    instead: one surface's exact values at most half a sample away. (Samples off the surface are fill,
    whose jumps mean nothing.)
    """
    smooth = warp(channels, rows, cols, filter, kernels)
    depth = channels[0]
    steps = np.zeros(depth.shape, dtype=bool)
    down = (np.abs(np.diff(depth, axis=0)) > jump) & on_surface[:-1] & on_surface[1:]
    across = (np.abs(np.diff(depth, axis=1)) > jump) & on_surface[:, :-1] & on_surface[:, 1:]
    steps[:-1] |= down
    steps[1:] |= down
    steps[:, :-1] |= across
    steps[:, 1:] |= across
    if not steps.any():
        return smooth
    from scipy import ndimage  # noqa: PLC0415

    reach = FILTERS[filter].reach
    edges = ndimage.binary_dilation(steps, structure=np.ones((2 * reach + 1, 2 * reach + 1), dtype=bool))
    r = np.clip(np.rint(rows).astype(np.int64), 0, depth.shape[0] - 1)
    c = np.clip(np.rint(cols).astype(np.int64), 0, depth.shape[1] - 1)
    return np.where(edges[r, c], channels[:, r, c], smooth).astype(channels.dtype)
