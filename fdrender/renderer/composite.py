"""Transfer functions, shading and compositing of slices into the intermediate image (all modes)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import ndimage

from fdrender.scene import LightingSpec, TransferFunction

# Transmittance below this is flushed to zero: float32 denormals make compositing ~10x slower.
_TRANSMITTANCE_FLOOR = 1e-30
# Below this transmittance (2^-24, float32's resolution next to 1) a ray is opaque.
_OPAQUE = 2.0**-24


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


@dataclass
class Accumulator:
    """The intermediate image being composited, front to back, one slice after another.

    composite: `color` (3, G_i, G_j) premultiplied and `transmittance` (G_i, G_j).
    mip: `value` holds the maximum (-inf where no sample fell). xray: `value` holds the line integral.
    iso: the last sample of each ray (`value`, `gradient`, its k in `last_k`, NaN before the first) and
    the first crossing found (`hit`, its k in `hit_k`, the gradient there in `hit_gradient`).
    compiled: composite and iso through fdrender.render.kernels (True), numpy's formulas (False), or numpy
    until the kernels pay for their start-up (None; see accumulate).
    """

    mode: str
    sampling_distance: float
    tf: TransferFunction | None
    lights: Lights | None = None
    voxel_unit: float = 1.0
    iso_value: float = 0.0
    step: np.ndarray | None = None  # world displacement along a ray per unit of k
    value: np.ndarray | None = None
    color: np.ndarray | None = None
    transmittance: np.ndarray | None = None
    gradient: np.ndarray | None = None
    last_k: np.ndarray | None = None
    hit: np.ndarray | None = None
    hit_k: np.ndarray | None = None
    hit_gradient: np.ndarray | None = None
    compiled: bool | None = None


def new_accumulator(mode: str, shape: tuple[int, int], dtype, sampling_distance: float,
                    tf: TransferFunction | None = None, compiled: bool | None = None, **shading) -> Accumulator:
    """An empty intermediate image for `mode` in {'composite', 'mip', 'xray', 'iso'}.

    compiled : {None, True, False} composite and iso with the compiled kernels once they pay for their
    start-up in this process (None), always (True), or never (False); see accumulate.
    shading : lights, voxel_unit, iso_value, step (see Accumulator) where the mode uses them.
    """
    acc = Accumulator(mode=mode, sampling_distance=sampling_distance, tf=tf, compiled=compiled, **shading)
    if mode == "composite":
        acc.color = np.zeros((3,) + shape, dtype=dtype)
        acc.transmittance = np.ones(shape, dtype=dtype)
    elif mode == "mip":
        acc.value = np.full(shape, -np.inf, dtype=dtype)
    elif mode == "xray":
        acc.value = np.zeros(shape, dtype=dtype)
    elif mode == "iso":
        acc.value = np.zeros(shape, dtype=dtype)
        acc.gradient = np.zeros((3,) + shape, dtype=dtype)
        acc.last_k = np.full(shape, np.nan)
        acc.hit = np.zeros(shape, dtype=bool)
        acc.hit_k = np.zeros(shape)
        acc.hit_gradient = np.zeros((3,) + shape, dtype=dtype)
    else:
        raise ValueError(f"unknown mode {mode!r}")
    return acc


def classify(values: np.ndarray, tf: TransferFunction) -> tuple[np.ndarray, np.ndarray]:
    """(colour (3, ...), opacity per voxel unit (...)) of the piecewise-linear transfer function.

    Values beyond the first or last point take that point's colour and opacity.
    """
    xs, table, _ = _tf_tables(tf)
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


def accumulate(acc: Accumulator, values: np.ndarray, rows: slice, cols: slice, weights,
               gradient: np.ndarray | None = None, k: float = 0.0) -> None:
    """Add one slice's samples `values` at intermediate pixels [rows, cols].

    weights : the share of a sample's interval each ray spends in the box (1 inside; less where the
    ray enters or leaves), a scalar or an array of the values' shape.
    gradient : (3, ...) world gradient of the samples, where shading, gradient-weighted opacity or the
    iso mode need it. k : the slice's position along k (iso).

    Composite and iso go through fdrender.render.kernels, which repeat the numpy formulas below (their
    reference) sample by sample: 3-6x faster unshaded, 8-9x shaded, 2-3x iso (measured on S1's and S2's
    slices), with the same bits (tests/test_composite.py; shaded and iso are held to rounding, since
    numpy's dot products go through BLAS, but measured identical too). Unless
    acc.compiled says otherwise, numpy composites until the kernels pay for their start-up (_kernels_pay).
    """
    path = np.asarray(weights, dtype=values.dtype) * values.dtype.type(acc.sampling_distance)
    if acc.mode == "xray":
        acc.value[rows, cols] += values * path
    elif acc.mode == "mip":
        np.maximum(acc.value[rows, cols], values, out=acc.value[rows, cols])
    elif acc.mode == "iso":
        (_find_crossings_compiled if _kernels_pay(acc, values.size) else _find_crossings)(
            acc, values, gradient, rows, cols, k)
    elif _kernels_pay(acc, values.size):
        _composite_compiled(acc, values, gradient, rows, cols, path)
    else:
        color, opacity = classify(values, acc.tf)
        if acc.tf.gradient_weight is not None:
            lo, hi = acc.tf.gradient_weight
            magnitude = np.sqrt(np.sum(gradient**2, axis=0)) * acc.voxel_unit  # value per voxel unit
            opacity = opacity * np.clip((magnitude - lo) / (hi - lo), 0, 1).astype(opacity.dtype)
        if acc.lights is not None:
            color = shade(color, gradient, acc.lights)
        alpha = corrected_opacity(opacity, path)
        transmittance = acc.transmittance[rows, cols]
        acc.color[:, rows, cols] += color * (transmittance * alpha)
        transmittance *= 1 - alpha
        transmittance[transmittance < _TRANSMITTANCE_FLOOR] = 0


# numba's import and first dispatch cost a process ~0.6 s (with its cache warm; measured on the 2-core
# machine), more than a small frame spends compositing: the default scene's frame composites 11M samples,
# 0.35 s with numpy. So a process composites with numpy until it has done that much numpy work, then loads
# the kernels and keeps them (ski rental: never more than the start-up lost against the better choice).
# The work is estimated from sample counts, so where the switch falls is deterministic.
_KERNELS_START_UP = 0.6  # seconds
_NUMPY_SECONDS_PER_SAMPLE = {"composite": 35e-9, "shaded": 150e-9, "iso": 10e-9}  # measured, rounded
_numpy_seconds = 0.0  # numpy compositing done by this process before the kernels were loaded
_compiled_kernels = None


def _kernels_pay(acc: Accumulator, samples: int) -> bool:
    """Whether these samples go through the kernels (see _KERNELS_START_UP); False counts them as numpy work."""
    global _numpy_seconds
    if acc.compiled is not None:
        return acc.compiled
    if _compiled_kernels is not None or _numpy_seconds >= _KERNELS_START_UP:
        return True
    kind = "shaded" if acc.mode == "composite" and acc.lights is not None else acc.mode
    _numpy_seconds += samples * _NUMPY_SECONDS_PER_SAMPLE[kind]
    return False


def _kernels():
    """fdrender.render.kernels, imported on first use: numba takes ~0.2 s to import (and ~0.3 s more to start on
    the first call), and only frames that composite or find surfaces need it."""
    global _compiled_kernels
    if _compiled_kernels is None:
        from fdrender.render import kernels  # noqa: PLC0415

        _compiled_kernels = kernels
    return _compiled_kernels


def _tf_tables(tf: TransferFunction) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


def _composite_compiled(acc: Accumulator, values, gradient, rows: slice, cols: slice, path) -> None:
    """The composite mode in three passes over the window: the opacity (compiled), its correction (numpy's
    SIMD log1p and expm1, ~15x faster than scalar ones) and the blend (compiled; shaded where lit)."""
    kernels, dtype = _kernels(), values.dtype.type
    values = np.ascontiguousarray(values)
    tables = _tf_tables(acc.tf)
    weighted, lights = acc.tf.gradient_weight is not None, acc.lights
    # the gradient keeps its type (float64 beside float32 values, where the spacing is a numpy float64),
    # and the weight is computed in it, as numpy's promotion has it
    gradient = np.ascontiguousarray(gradient) if weighted or lights is not None else values[None]
    lo, hi = acc.tf.gradient_weight if weighted else (0.0, 1.0)
    in_gradient = gradient.dtype.type
    opacity = np.empty_like(values)
    kernels.opacity(values, *tables, gradient, weighted, in_gradient(lo), in_gradient(hi - lo),
                    in_gradient(acc.voxel_unit), opacity)
    alpha = corrected_opacity(opacity, path)
    top, left = rows.indices(acc.transmittance.shape[0])[0], cols.indices(acc.transmittance.shape[1])[0]
    if lights is None:
        kernels.blend(acc.color, acc.transmittance, top, left, values, alpha, *tables, dtype(_TRANSMITTANCE_FLOOR))
        return
    flat_below = 1e-12 * max(float(kernels.largest_gradient(gradient)), 1e-300)  # as shade decides flatness
    shininess = float(lights.shininess)
    with np.errstate(divide="ignore"):
        zero_glint = np.power(0.0, shininess)  # a surface facing away from the halfway vector, as numpy has it
    kernels.blend_shaded(acc.color, acc.transmittance, top, left, values, alpha, *tables,
                         dtype(_TRANSMITTANCE_FLOOR), gradient, flat_below, lights.eye, lights.directions,
                         lights.colors, lights.halfway, float(lights.ambient), float(lights.diffuse),
                         float(lights.specular), shininess, shininess.is_integer() and 0 <= shininess <= 2**16,
                         float(zero_glint))


def _find_crossings_compiled(acc: Accumulator, values, gradient, rows: slice, cols: slice, k: float) -> None:
    """_find_crossings with the search compiled; the copies that make this sample the last stay numpy's."""
    values = np.ascontiguousarray(values)
    _kernels().find_crossings(
        acc.value, acc.gradient, acc.last_k, acc.hit, acc.hit_k, acc.hit_gradient,
        rows.indices(acc.value.shape[0])[0], cols.indices(acc.value.shape[1])[0], values,
        np.ascontiguousarray(gradient), float(k), float(acc.iso_value),
        values.dtype.type(acc.iso_value), np.asarray(acc.step, dtype=np.float64))
    acc.value[rows, cols] = values
    acc.gradient[:, rows, cols] = gradient
    acc.last_k[rows, cols] = k


def _find_crossings(acc: Accumulator, values, gradient, rows, cols, k: float) -> None:
    """Record where rays first cross the iso value between their last sample and this one.

    The crossing is located on the cubic Hermite interpolant of the two samples (values and their
    derivatives along the ray, from the gradient): error O(dk^4), well below the sampling distance.
    The gradient there is interpolated linearly.
    """
    last_k, before = acc.last_k[rows, cols], acc.value[rows, cols]
    before_gradient = acc.gradient[:, rows, cols]
    iso = acc.iso_value
    crossing = np.isfinite(last_k) & ~acc.hit[rows, cols] & ((before <= iso) != (values <= iso))
    if crossing.any():
        span = k - last_k[crossing]
        v0, v1 = before[crossing].astype(np.float64), values[crossing].astype(np.float64)
        g0, g1 = before_gradient[:, crossing], gradient[:, crossing]
        m0 = np.tensordot(acc.step, g0, axes=1) * span  # derivative along the ray, per span
        m1 = np.tensordot(acc.step, g1, axes=1) * span
        u = _hermite_root(v0 - iso, v1 - iso, m0, m1)
        hit = acc.hit[rows, cols]
        hit_k, hit_gradient = acc.hit_k[rows, cols], acc.hit_gradient[:, rows, cols]
        hit_k[crossing] = last_k[crossing] + u * span
        hit_gradient[:, crossing] = g0 + u * (g1 - g0)
        hit[crossing] = True
    acc.value[rows, cols] = values
    acc.gradient[:, rows, cols] = gradient
    acc.last_k[rows, cols] = k


def _hermite_root(d0, d1, m0, m1):
    """u in [0, 1] where the cubic Hermite curve from d0 (slope m0) to d1 (slope m1) crosses zero.

    Starts at the linear estimate (the curve changes sign in between) and takes Newton steps, kept
    inside the bracket.
    """
    u = np.clip(d0 / np.where(d0 == d1, 1.0, d0 - d1), 0.0, 1.0)
    lo, hi = np.zeros_like(u), np.ones_like(u)
    rising = d1 > d0
    for _ in range(6):
        u2, u3 = u * u, u * u * u
        p = (2 * u3 - 3 * u2 + 1) * d0 + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * d1 + (u3 - u2) * m1
        dp = (6 * u2 - 6 * u) * d0 + (3 * u2 - 4 * u + 1) * m0 + (-6 * u2 + 6 * u) * d1 + (3 * u2 - 2 * u) * m1
        below = (p < 0) == rising  # the root is above u
        lo, hi = np.where(below, u, lo), np.where(below, hi, u)
        step = u - p / np.where(np.abs(dp) > 1e-300, dp, 1e-300)
        # the bracket's ends count: a root found exactly (p = 0, so step = u, an end) stays, not bisected away
        u = np.where((step >= lo) & (step <= hi), step, (lo + hi) / 2)
    return u


def finished(acc: Accumulator, region: tuple[slice, slice]) -> bool:
    """Whether nothing later slices add in the region can change the image: composite, every ray is
    opaque (what lies behind adds less than float32 resolves); iso, every ray has found its surface."""
    if acc.mode == "composite":
        transmittance = acc.transmittance[region]
        return transmittance.size == 0 or float(transmittance.max()) < _OPAQUE
    if acc.mode == "iso":
        return bool(acc.hit[region].all())
    return False


def finish(acc: Accumulator) -> np.ndarray:
    """The intermediate image's channels: composite (4, ...) premultiplied RGBA; mip, xray (1, ...);
    iso (5, ...) coverage, the k of the surface and its gradient (x, y, z)."""
    if acc.mode == "composite":
        return np.concatenate([acc.color, (1 - acc.transmittance)[None]])
    if acc.mode == "iso":
        surface = np.concatenate([acc.hit_k[None], acc.hit_gradient]).astype(acc.value.dtype)
        return np.concatenate([acc.hit[None].astype(acc.value.dtype), _fill_from_nearest(surface, acc.hit)])
    value = acc.value
    if acc.mode == "mip":
        value = _fill_from_nearest(value[None], np.isfinite(value))[0]
    return value[None]


def _fill_from_nearest(channels: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Channels (C, ...) with the unknown pixels taken from the nearest known one (zeros if none).

    Where no ray had a sample (mip) or a surface (iso) the value is undefined; the nearest defined one
    keeps the warp filter from blending a made-up value into the edge.
    """
    if not known.any():
        return np.zeros_like(channels)
    if known.all():
        return channels
    nearest = ndimage.distance_transform_edt(~known, return_distances=False, return_indices=True)
    return channels[(slice(None),) + tuple(nearest)]


def iso_frame(channels: np.ndarray, origins_k: np.ndarray, direction_k: float, lights: Lights,
              color: tuple[float, float, float]) -> tuple[np.ndarray, dict]:
    """The final iso frame from the warped channels (see finish): shaded premultiplied RGBA with A = 0
    where no surface is hit, and the AOVs Z (hit = P + Z f, world units; +inf where no surface) and
    N.X, N.Y, N.Z (-gradient / |gradient|, world axes; 0 where no surface)."""
    coverage = np.clip(channels[0], 0, 1)
    gradient = channels[2:5]
    norm = np.sqrt(np.sum(gradient.astype(np.float64) ** 2, axis=0))
    normal = np.where(norm > 0, -gradient / np.where(norm > 0, norm, 1), 0).astype(np.float32)
    base = np.broadcast_to(np.asarray(color, dtype=np.float32)[:, None, None], gradient.shape)
    shaded = np.clip(shade(base, gradient, lights), 0, 1)
    rgba = np.zeros(coverage.shape + (4,), dtype=np.float32)
    rgba[..., :3] = np.moveaxis(shaded, 0, -1) * coverage[..., None]
    rgba[..., 3] = coverage
    surface = coverage > 0
    depth = np.where(surface, (channels[1] - origins_k) / direction_k, np.inf).astype(np.float32)
    aovs = {"Z": depth}
    for name, component in zip(("N.X", "N.Y", "N.Z"), normal, strict=True):
        aovs[name] = np.where(surface, component, 0).astype(np.float32)
    return rgba, aovs


def frame_rgba(channels: np.ndarray, mode: str, coverage: np.ndarray,
               background: tuple[float, float, float, float]) -> np.ndarray:
    """The final (H, W, 4) float32 frame from the warped channels.

    composite: premultiplied RGBA (alpha in [0, 1], colour in [0, alpha], as the warp filter may
    overshoot) over the premultiplied background. mip, xray: the value in R, G, B and the box
    coverage in A, the value 0 where no ray crosses the box.
    """
    rgba = np.zeros(channels.shape[1:] + (4,), dtype=np.float32)
    if mode == "composite":
        alpha = np.clip(channels[3], 0, 1)
        rgba[..., 3] = alpha
        rgba[..., :3] = np.clip(np.moveaxis(channels[:3], 0, -1), 0, alpha[..., None])
        back = np.asarray(background, dtype=np.float32)
        rgba += (1 - rgba[..., 3:4]) * np.append(back[:3] * back[3], back[3])
    else:
        rgba[..., :3] = np.where(coverage, channels[0], 0)[..., None]
        rgba[..., 3] = coverage
    return rgba
