"""render.mode = "iso": the first crossing of render.iso_value along each ray, shaded, with depth and normal AOVs."""

from __future__ import annotations

import numpy as np

from fdrender.renderer import modes, optics
from fdrender.scene import Scene

# A jump in the surface's depth (voxels along k) between neighbouring intermediate samples that is an
# occlusion, not a steep surface: a smooth surface's depth changes by its slope times a sample (<= 1 voxel)
_OCCLUSION_JUMP = 2.0


@modes.register
class Iso(modes.Mode):
    name = "iso"
    summary = "the first crossing of render.iso_value along each ray, shaded; EXR adds depth Z and normal N.X/Y/Z"
    position = 4
    channels = 5
    premultiplied = True

    def needs_gradients(self, scene: Scene) -> bool:
        return True

    def needs_lights(self, scene: Scene) -> bool:
        return True

    def start(self, acc, shape, dtype) -> None:
        acc.value = np.zeros(shape, dtype=dtype)
        acc.gradient = np.zeros((3,) + shape, dtype=dtype)
        acc.last_k = np.full(shape, np.nan)
        acc.hit = np.zeros(shape, dtype=bool)
        acc.hit_k = np.zeros(shape)
        acc.hit_gradient = np.zeros((3,) + shape, dtype=dtype)

    def accumulate(self, acc, values, rows, cols, path, gradient, k) -> None:
        (_find_crossings_compiled if modes.kernels_pay(acc, values.size) else _find_crossings)(
            acc, values, gradient, rows, cols, k)

    def finished(self, acc, region) -> bool:
        """Every ray has found its surface."""
        return bool(acc.hit[region].all())

    def finish(self, acc) -> np.ndarray:
        """(5, ...) coverage, the k of the surface and its gradient (x, y, z)."""
        surface = np.concatenate([acc.hit_k[None], acc.hit_gradient]).astype(acc.value.dtype)
        return np.concatenate([acc.hit[None].astype(acc.value.dtype), optics.fill_from_nearest(surface, acc.hit)])

    def warp(self, intermediate, rows, cols, filter) -> np.ndarray:
        """The hit mask is a step: linear, which cannot ring, antialiases its edge; depth and gradient are
        warped like values except across occlusions (warp.warp_surface)."""
        from fdrender.renderer.warp import warp, warp_surface  # noqa: PLC0415 - scipy loads with the first frame

        return np.concatenate([warp(intermediate[:1], rows, cols, "linear"),
                               warp_surface(intermediate[1:], rows, cols, filter, _OCCLUSION_JUMP, intermediate[0] > 0)])

    def frame(self, channels, scene, plan, lights, coverage) -> tuple[np.ndarray, dict]:
        tf = scene.transfer_function
        iso_value = np.array([scene.render.iso_value])
        color = tuple(optics.classify(iso_value, tf)[0][:, 0]) if tf.points else (1.0, 1.0, 1.0)
        return iso_frame(channels, plan.origins[..., plan.fact.k], plan.fact.direction[plan.fact.k], lights, color)


def _find_crossings_compiled(acc: modes.Accumulator, values, gradient, rows: slice, cols: slice, k: float) -> None:
    """_find_crossings with the search compiled; the copies that make this sample the last stay numpy's."""
    values = np.ascontiguousarray(values)
    modes.compiled_kernels().find_crossings(
        acc.value, acc.gradient, acc.last_k, acc.hit, acc.hit_k, acc.hit_gradient,
        rows.indices(acc.value.shape[0])[0], cols.indices(acc.value.shape[1])[0], values,
        np.ascontiguousarray(gradient), float(k), float(acc.iso_value),
        values.dtype.type(acc.iso_value), np.asarray(acc.step, dtype=np.float64))
    acc.value[rows, cols] = values
    acc.gradient[:, rows, cols] = gradient
    acc.last_k[rows, cols] = k


def _find_crossings(acc: modes.Accumulator, values, gradient, rows, cols, k: float) -> None:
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


def iso_frame(channels: np.ndarray, origins_k: np.ndarray, direction_k: float, lights: optics.Lights,
              color: tuple[float, float, float]) -> tuple[np.ndarray, dict]:
    """The final iso frame from the warped channels (see finish): shaded premultiplied RGBA with A = 0
    where no surface is hit, and the AOVs Z (hit = P + Z f, world units; +inf where no surface) and
    N.X, N.Y, N.Z (-gradient / |gradient|, world axes; 0 where no surface)."""
    coverage = np.clip(channels[0], 0, 1)
    gradient = channels[2:5]
    norm = np.sqrt(np.sum(gradient.astype(np.float64) ** 2, axis=0))
    normal = np.where(norm > 0, -gradient / np.where(norm > 0, norm, 1), 0).astype(np.float32)
    base = np.broadcast_to(np.asarray(color, dtype=np.float32)[:, None, None], gradient.shape)
    shaded = np.clip(optics.shade(base, gradient, lights), 0, 1)
    rgba = np.zeros(coverage.shape + (4,), dtype=np.float32)
    rgba[..., :3] = np.moveaxis(shaded, 0, -1) * coverage[..., None]
    rgba[..., 3] = coverage
    surface = coverage > 0
    depth = np.where(surface, (channels[1] - origins_k) / direction_k, np.inf).astype(np.float32)
    aovs = {"Z": depth}
    for name, component in zip(("N.X", "N.Y", "N.Z"), normal, strict=True):
        aovs[name] = np.where(surface, component, 0).astype(np.float32)
    return rgba, aovs
