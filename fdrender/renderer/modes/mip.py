"""render.mode = "mip": the maximum of the samples along each ray."""

from __future__ import annotations

import numpy as np

from fdrender.renderer import modes, optics


@modes.register
class Mip(modes.Mode):
    name = "mip"
    summary = "maximum intensity projection: the largest sample along each ray, raw value in R, G and B"
    position = 2

    def start(self, acc, shape, dtype) -> None:
        acc.value = np.full(shape, -np.inf, dtype=dtype)

    def accumulate(self, acc, values, rows, cols, path, gradient, k) -> None:
        if acc.cut and np.ndim(path):  # a sample whose ray keeps none of its interval (a crop, a clip) is not on it
            values = np.where(path > 0, values, values.dtype.type(-np.inf))
        np.maximum(acc.value[rows, cols], values, out=acc.value[rows, cols])

    def finish(self, acc) -> np.ndarray:
        # where no ray had a sample the maximum is undefined: the nearest defined one keeps the warp
        # filter from blending a made-up value into the edge
        return optics.fill_from_nearest(acc.value[None], np.isfinite(acc.value))
