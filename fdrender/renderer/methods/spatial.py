"""render.method = one of the spatial filters (fdrender.renderer.spatial.FILTERS): the baselines sinc is measured against."""

from __future__ import annotations

import numpy as np

from fdrender.renderer import spatial
from fdrender.renderer.methods import Method, register

SUMMARIES = {
    "linear": "trilinear interpolation (D0 C0), in the same pipeline as fourier",
    "catmull-rom": "Catmull-Rom cubic interpolation (D0 C1 3EF)",
    "bspline": "the approximating cubic B-spline (C2, smoothing: it does not interpolate)",
    "cubic": "the interpolating cubic B-spline (prefiltered coefficients)",
    "d0c3-4ef": "Moller et al.'s D0 C3 4EF filter, derived from its definition (the paper's warp filter)",
}


class SpatialFilter(Method):
    """One of spatial.kernel_taps' filters, sampling the extended volume (or its B-spline coefficients)."""

    def __init__(self, filter: str, position: float, name: str | None = None):
        self.filter, self.position = filter, position
        self.name, self.summary = name or filter, SUMMARIES[filter]

    def prepare(self, volume, spec, precision):
        from fdrender.backend import fft  # noqa: PLC0415
        from fdrender.renderer import spectrum  # noqa: PLC0415

        with fft.ONE_AT_A_TIME:  # a window is applied through the FFTs' plans and buffers, the process's
            extended, offset = spectrum.preprocess(np.asarray(volume, dtype=precision), spec.boundary,
                                                   spec.pad_value, window=spec.window, window_alpha=spec.window_alpha)
        return spatial.Coefficients(data=spatial.prefilter(np.ascontiguousarray(extended), self.filter),
                                    padded_shape=extended.shape, offset=offset, shape=volume.shape)

    def resample_along_k(self, spec, k_array, ks, n_j, grid, derivative, keep_lines=None):
        return spatial.spatial_resample_axis(spec.data, k_array, ks, self.filter, derivative)

    def zoom_shift(self, slices, n, out_shape, shifts, derivative=None) -> np.ndarray:
        return spatial.spatial_zoom_shift(slices, out_shape, shifts, self.filter, derivative)

    def sample_slice(self, slice_, n, rows, cols, derivative=None, spacing=(1.0, 1.0)) -> np.ndarray:
        return spatial.spatial_sample_slice(slice_, rows, cols, self.filter, derivative)


for _position, _name in enumerate(spatial.FILTERS, start=2):
    register(SpatialFilter(_name, _position))
