"""The optical model every mode shares: transfer functions, opacity correction, Blinn-Phong lighting."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from fdrender.scene import LightingSpec, TransferFunction

# Transmittance below this is flushed to zero: float32 denormals make compositing ~10x slower.
TRANSMITTANCE_FLOOR = 1e-30


@dataclass(frozen=True)
class Lights:
    """Blinn-Phong lighting of one frame: unit directions towards the lights, their colours, halfway
    vectors with the view direction, and the material's coefficients."""

    eye: np.ndarray  # (3,) world, towards the eye
    directions: np.ndarray  # (L, 3) world
    colors: np.ndarray  # (L, 3) colour times intensity
    halfway: np.ndarray  # (L, 3)
    ambient: float
    diffuse: float
    specular: float
    shininess: float


def frame_lights(lighting: LightingSpec, forward: np.ndarray) -> Lights:
    """The lights of a frame looking along `forward`; no lights means one white headlight."""
    eye = -np.asarray(forward, dtype=np.float64)
    if lighting.lights:
        directions = np.array([light.direction for light in lighting.lights], dtype=np.float64)
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        colors = np.array([np.multiply(light.color, light.intensity) for light in lighting.lights])
    else:
        directions, colors = eye[None, :], np.ones((1, 3))
    halfway = directions + eye
    norms = np.linalg.norm(halfway, axis=1, keepdims=True)
    halfway = np.where(norms > 1e-12, halfway / np.maximum(norms, 1e-12), eye)
    return Lights(eye=eye, directions=directions, colors=colors, halfway=halfway, ambient=lighting.ambient,
                  diffuse=lighting.diffuse, specular=lighting.specular, shininess=lighting.shininess)


def shade(color: np.ndarray, gradient: np.ndarray, lights: Lights) -> np.ndarray:
    """Blinn-Phong shading of colours (3, ...) with normals -gradient/|gradient| (3, ...).

    A volume's surfaces have no outside, so each normal is first turned towards the eye: the side we
    see is lit by the lights on its side (max(0, N.L)), not by those behind it. Where the gradient
    vanishes there is no surface to light; those samples keep their colour.
    """
    norm = np.sqrt(np.sum(gradient.astype(np.float64) ** 2, axis=0))
    flat = norm <= 1e-12 * max(float(norm.max(initial=0.0)), 1e-300)
    normal = -gradient / np.where(flat, 1.0, norm)
    normal = normal * np.where(np.tensordot(lights.eye, normal, axes=1) < 0, -1.0, 1.0)
    lit = np.full(color.shape, lights.ambient, dtype=np.float64)
    highlight = np.zeros(color.shape, dtype=np.float64)
    for direction, light, half in zip(lights.directions, lights.colors, lights.halfway, strict=True):
        facing = np.maximum(np.tensordot(direction, normal, axes=1), 0)
        lit += lights.diffuse * facing * light.reshape((3,) + (1,) * facing.ndim)
        glint = np.maximum(np.tensordot(half, normal, axes=1), 0) ** lights.shininess
        highlight += lights.specular * glint * light.reshape((3,) + (1,) * glint.ndim)
    shaded = color * lit + highlight
    return np.where(flat, color, shaded).astype(color.dtype)


def classify(values: np.ndarray, tf: TransferFunction) -> tuple[np.ndarray, np.ndarray]:
    """(colour (3, ...), opacity per voxel unit (...)) of the piecewise-linear transfer function.

    Values beyond the first or last point take that point's colour and opacity.
    """
    xs, table, _ = tf_tables(tf)
    color = np.stack([np.interp(values, xs, table[c]) for c in range(3)]).astype(values.dtype)
    return color, np.interp(values, xs, table[3]).astype(values.dtype)


def corrected_opacity(opacity: np.ndarray, path_length: float) -> np.ndarray:
    """alpha = 1 - (1 - alpha_tf)^s for a sample covering s voxel units (opacity correction); 0 where s = 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha = -np.expm1(np.log1p(-opacity) * path_length)
    # an opaque sample (alpha_tf = 1) on no path, outside the box: log1p gives -inf and -inf x 0 is NaN,
    # which the warp's prefilter would spread over the whole image; no path covers nothing
    if np.ndim(path_length) == 0:
        return np.zeros_like(alpha) if path_length == 0 else alpha
    alpha[np.broadcast_to(path_length == 0, alpha.shape)] = 0
    return alpha


def tf_tables(tf: TransferFunction) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The transfer function as np.interp sees it: values, (r, g, b, opacity) rows, and numpy's slopes
    (a last zero slope keeps the kernels' lookups in bounds)."""
    return _tables(tuple((float(p.value), *map(float, p.color), float(p.opacity)) for p in tf.points))


@lru_cache(maxsize=16)
def _tables(points: tuple[tuple[float, float, float, float, float], ...]):
    xs = np.array([p[0] for p in points])
    table = np.array([p[1:] for p in points]).T.copy()
    slopes = np.zeros_like(table)
    slopes[:, :-1] = (table[:, 1:] - table[:, :-1]) / (xs[1:] - xs[:-1])
    return xs, table, slopes


def fill_from_nearest(channels: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Channels (C, ...) with the unknown pixels taken from the nearest known one (zeros if none).

    Where no ray had a sample (mip) or a surface (iso) the value is undefined; the nearest defined one
    keeps the warp filter from blending a made-up value into the edge.
    """
    if not known.any():
        return np.zeros_like(channels)
    if known.all():
        return channels
    from scipy import ndimage  # noqa: PLC0415 - only frames with rays that saw nothing need it

    nearest = ndimage.distance_transform_edt(~known, return_distances=False, return_indices=True)
    return channels[(slice(None),) + tuple(nearest)]
