"""A spatial-domain ray caster (tricubic, every ray marched in world space): the independent check of the shear-warp geometry."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from fdrender.renderer import modes, optics, spectrum, view
from fdrender.renderer.pipeline import Frame
from fdrender.scene import CameraSpec, Scene
from fdrender.verify import reference

# map_coordinates' names for the scene's boundary modes: 'mirror' is the whole-sample symmetric
# extension spectrum.preprocess builds; 'zero' pads with the background value.
_MODES = {"periodic": "grid-wrap", "mirror": "mirror", "zero": "grid-constant"}
# What scipy pads a 'grid-constant' volume with before its spline prefilter (as map_coordinates does
# when it prefilters itself): the coefficients then decay to the background, not to a cut.
_PAD = 12


def raycast(volume: np.ndarray, scene: Scene, camera: CameraSpec) -> Frame:
    """Render one view of the (z, y, x) volume by marching every pixel's ray (docs/design.md §1).

    mode : {'composite', 'mip', 'xray'}; no shading or gradient-weighted opacity. Samples lie at
    t = m * sampling_distance (voxel units) from the image plane through the target (perspective: from the eye,
    along each pixel's own ray); each stands for the
    interval of the ray around it, cut to the volume's box. Slow (a tricubic lookup per sample), float64.
    """
    render, tf = scene.render, scene.transfer_function
    if render.mode not in ("composite", "mip", "xray"):
        raise ValueError(f"raycast: mode {render.mode!r} is not supported (expected composite, mip or xray)")
    if render.mode == "composite" and (render.shading or tf.gradient_weight is not None):
        raise ValueError("raycast: shading and gradient-weighted opacity are not supported")
    spacing = np.asarray(scene.volume.spacing, dtype=np.float64)
    shape_xyz = volume.shape[::-1]
    size = camera.size or view.default_size(shape_xyz, tuple(spacing), camera.zoom)
    # The camera and pixel conventions are shared with the pipeline on purpose (that is what the
    # comparison checks); everything after the ray origins is independent of the shear-warp code.
    origins, directions, t_near, t_far = reference.pixel_rays(camera, size, shape_xyz, tuple(spacing))
    origins = origins.reshape(-1, 3)
    directions = np.broadcast_to(directions, origins.shape) if np.ndim(directions) == 1 else directions.reshape(-1, 3)
    t_near, t_far = t_near.reshape(-1), t_far.reshape(-1)
    cval = float(scene.volume.pad_value)
    coefficients, offset, mode = _coefficients(volume, scene.volume.boundary, cval)

    h = view.voxel_unit(tuple(spacing))
    ds = render.sampling_distance * h  # world length between samples
    hit = t_near < t_far
    steps = np.arange(np.floor(t_near[hit].min() / ds), np.ceil(t_far[hit].max() / ds) + 1) if hit.any() else []
    rays = len(origins)
    value = np.zeros(rays) if render.mode == "xray" else np.full(rays, -np.inf)
    color, transmittance = np.zeros((3, rays)), np.ones(rays)
    for m in steps:  # all rays in lockstep, front to back
        t = m * ds
        share = np.clip(np.minimum(t + ds / 2, t_far) - np.maximum(t - ds / 2, t_near), 0, None) / ds
        live = share > 0
        if render.mode == "composite":
            live &= transmittance > 0
        if not live.any():
            continue
        index = view.world_to_index(origins[live] + t * directions[live], shape_xyz, tuple(spacing))
        samples = ndimage.map_coordinates(coefficients, index[:, ::-1].T + offset, order=3, mode=mode,
                                          cval=cval, prefilter=False)
        if render.mode == "xray":
            value[live] += samples * share[live] * render.sampling_distance
        elif render.mode == "mip":
            value[live] = np.maximum(value[live], samples)
        else:
            rgb, opacity = optics.classify(samples, tf)
            alpha = optics.corrected_opacity(opacity, share[live] * render.sampling_distance)
            color[:, live] += rgb * (transmittance[live] * alpha)
            transmittance[live] *= 1 - alpha
    width, height = size
    if render.mode == "composite":
        channels = np.concatenate([color, (1 - transmittance)[None]])
    else:
        channels = np.where(np.isfinite(value), value, 0)[None]
    channels = channels.reshape(-1, height, width)
    return Frame(rgba=modes.get(render.mode).rgba(channels, hit.reshape(height, width), render.background),
                 mode=render.mode)


def _coefficients(volume: np.ndarray, boundary, pad_value: float) -> tuple[np.ndarray, np.ndarray | float, str]:
    """(cubic B-spline coefficients, index offset of voxel 0, map_coordinates mode) for the boundary.

    A boundary per axis (x, y, z) is the extension spectrum.preprocess builds, taken as one period.
    """
    data = np.asarray(volume, dtype=np.float64)
    if not isinstance(boundary, str):
        extended, offset = spectrum.preprocess(data, boundary, pad_value)
        return (ndimage.spline_filter(extended, order=3, mode="grid-wrap"),
                np.asarray(offset, dtype=np.float64)[:, None], "grid-wrap")
    mode = _MODES[boundary]
    if mode != "grid-constant":
        return ndimage.spline_filter(data, order=3, mode=mode), 0.0, mode
    # a constant's coefficients are the constant: filter the difference from the background, which the
    # padding lets fall to zero before the filter's own boundary is reached
    data = np.pad(data - pad_value, _PAD, mode="constant", constant_values=0.0)
    return ndimage.spline_filter(data, order=3, mode=mode) + pad_value, float(_PAD), mode
