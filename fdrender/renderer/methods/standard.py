"""render.method = "standard": classic shear-warp (Lacroute & Levoy 1994), the method the paper improves on."""

from __future__ import annotations

import numpy as np

from fdrender.renderer import spatial
from fdrender.renderer.methods import register
from fdrender.renderer.methods.spatial import SpatialFilter

# Classic shear-warp interpolates bilinearly in the slices and in the final warp, and its gradients are
# central differences at the voxels (as VolPack's), interpolated like the values. Catmull-Rom's derivative
# at a sample is exactly that difference, (v[n+1] - v[n-1]) / 2.
_FILTER = "linear"
_CENTRAL_DIFFERENCE = "catmull-rom"


class Standard(SpatialFilter):
    """One sample per voxel slice, opacity corrected for the ray's slope, bilinear in the slices at voxel
    resolution; the zoom is done by the bilinear warp."""

    summary = "classic shear-warp: one bilinear sample per voxel slice, central differences, a bilinear warp"
    ignores = ("render.sampling_distance", "render.warp", "render.warp_oversampling", "render.gradients")
    ignores_because = "it samples each voxel slice once, warps bilinearly and takes central differences at the voxels"
    voxel_slices = True

    def __init__(self):
        # the samples themselves, as the linear filter takes them; listed after the spatial filters
        self.filter, self.name, self.position = _FILTER, "standard", 100

    def warp_filter(self, render) -> str:
        return _FILTER

    def resample_along_k(self, spec, k_array, ks, n_j, grid, derivative, keep_lines=None):
        """The voxel slices (ks are whole voxels), or their central differences."""
        return spatial.spatial_resample_axis(spec.data, k_array, ks, _CENTRAL_DIFFERENCE if derivative else _FILTER,
                                             derivative)

    def zoom_shift(self, slices, n, out_shape, shifts, derivative=None) -> np.ndarray:
        """Bilinear; a derivative: the central differences at the voxels, bilinear."""
        if derivative is not None:
            axis, at_voxels = 1 + derivative, np.arange(slices.shape[1 + derivative])
            slices = np.moveaxis(spatial.spatial_resample_axis(slices, axis, at_voxels, _CENTRAL_DIFFERENCE,
                                                               derivative=True), 0, axis)
        return spatial.spatial_zoom_shift(slices, out_shape, shifts, _FILTER)


register(Standard())
