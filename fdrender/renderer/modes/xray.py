"""render.mode = "xray": the line integral of the value along each ray, t in voxel units."""

from __future__ import annotations

import numpy as np

from fdrender.renderer import modes


@modes.register
class Xray(modes.Mode):
    name = "xray"
    summary = "the line integral of the value along each ray (t in voxel units), raw value in R, G and B"
    position = 3

    def start(self, acc, shape, dtype) -> None:
        acc.value = np.zeros(shape, dtype=dtype)

    def accumulate(self, acc, values, rows, cols, path, gradient, k) -> None:
        acc.value[rows, cols] += values * path
