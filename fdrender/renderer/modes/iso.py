"""render.mode = "iso": the first crossing of render.iso_value along each ray, shaded, with depth and normal AOVs.

The slice pass only brackets (value stream only, margins that bound what the interpolant can do between
samples and between rays); each final pixel's own ray is then solved on the method's interpolant
(renderer/refine.py): the hit and its normal come from no warp. "standard" keeps classic shear-warp's iso:
the crossing in the intermediate image, its depth and gradient images warped.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from fdrender.renderer import methods, modes, optics, refine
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
        """Only classic shear-warp finds its surface in the intermediate image; the others bracket there
        from the values alone and take the gradient on each pixel's ray, at the hit."""
        return methods.get(scene.render.method).voxel_slices

    def bracket(self, acc, prepared, scene: Scene, plan) -> None:
        """Make the slice pass bracket (accumulate without gradients): the margins of this view."""
        if self.needs_gradients(scene):
            return
        evaluator, bounds = _evaluator(prepared, scene)
        fact = plan.fact
        step = np.asarray(fact.direction) / fact.direction[fact.k]
        rounding = _ROUNDING[scene.render.precision] * evaluator.sup()
        margins = refine.Margins(bounds, step[::-1], 2 - fact.i, 2 - fact.j, rounding)
        grid_i, grid_j = plan.grids
        shape = acc.value.shape
        acc.bracket = _Bracket(
            margins=margins, dk=plan.dk * fact.front_to_back, cell=margins.cell(grid_i.delta, grid_j.delta),
            first=np.full(shape, np.nan), sure=np.full(shape, np.nan), last=np.full(shape, np.nan),
            side=np.zeros(shape, dtype=np.int8), low=np.zeros(shape), high=np.zeros(shape),
            cell_k=np.full(shape, np.nan))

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
        if gradient is None:
            _bracket(acc, values, rows, cols, k)
            return
        (_find_crossings_compiled if modes.kernels_pay(acc, values.size) else _find_crossings)(
            acc, values, gradient, rows, cols, k)

    def finished(self, acc, region) -> bool:
        """Every ray has found its surface (bracketing: a crossing that every ray near it must make too)."""
        if getattr(acc, "bracket", None) is not None:
            return bool(np.isfinite(acc.bracket.sure[region]).all())
        return bool(acc.hit[region].all())

    def finish(self, acc) -> np.ndarray:
        """(5, ...) coverage, the k of the surface and its gradient (x, y, z); bracketing: (3, ...) the k
        of the first sample interval that may hold a crossing, of the first sample past a sure crossing,
        and of the last interval that may hold one (NaN: none)."""
        if getattr(acc, "bracket", None) is not None:
            b = acc.bracket
            return np.stack([b.first, b.sure, b.last])
        surface = np.concatenate([acc.hit_k[None], acc.hit_gradient]).astype(acc.value.dtype)
        return np.concatenate([acc.hit[None].astype(acc.value.dtype), optics.fill_from_nearest(surface, acc.hit)])

    def warp(self, intermediate, rows, cols, filter) -> np.ndarray:
        """The hit mask is a step: linear, which cannot ring, antialiases its edge; depth and gradient are
        warped like values except across occlusions (warp.warp_surface)."""
        from fdrender.renderer.warp import warp, warp_surface  # noqa: PLC0415 - scipy loads with the first frame

        return np.concatenate([warp(intermediate[:1], rows, cols, "linear"),
                               warp_surface(intermediate[1:], rows, cols, filter, _OCCLUSION_JUMP, intermediate[0] > 0)])

    def on_final_rays(self, intermediate, rows, cols, filter, prepared, scene: Scene, plan) -> np.ndarray:
        """The (5, H, W) channels of finish, each pixel's from its own ray P + t f: the bracket from the
        intermediate rays around it, the crossing solved on the interpolant (docs/design.md §1)."""
        if self.needs_gradients(scene):
            return self.warp(intermediate, rows, cols, filter)
        return _refine(intermediate, rows, cols, prepared, scene, plan)

    def frame(self, channels, scene, plan, lights, coverage) -> tuple[np.ndarray, dict]:
        tf = scene.transfer_function
        iso_value = np.array([scene.render.iso_value])
        color = tuple(optics.classify(iso_value, tf)[0][:, 0]) if tf.points else (1.0, 1.0, 1.0)
        return iso_frame(channels, plan.origins[..., plan.fact.k], plan.fact.direction[plan.fact.k], lights, color)


# the slice pass's values are float32 or float64 samples of the interpolant: their rounding, relative to
# the series' l1 norm (a bound on its magnitude), widens every margin
_ROUNDING = {"float32": 2e-6, "float64": 1e-14}


@dataclass
class _Bracket:
    """The slice pass's bracketing state, per cell of four intermediate rays ([r, r + 1] x [c, c + 1], kept
    at [r, c]), and the view's margins. Every final pixel's ray lies in one cell."""

    margins: refine.Margins
    dk: float  # signed: the step from one slice to the next
    cell: float  # how far a ray inside a cell strays from the range of its four corners' values
    first: np.ndarray  # k where the first interval that may hold a crossing starts
    sure: np.ndarray  # k of the first sample past a crossing that every ray in the cell makes
    last: np.ndarray  # k where the last interval that may hold a crossing ends
    side: np.ndarray  # the side of iso every ray of the cell starts on, once sure of it (+1, -1; 0 not yet)
    low: np.ndarray  # the least and greatest of the four corners' values at the last slice (cell_k)
    high: np.ndarray
    cell_k: np.ndarray  # the k of that slice (NaN: none yet)


def _bracket(acc: modes.Accumulator, values, rows: slice, cols: slice, k: float) -> None:
    """Record, per cell, where a crossing of any ray inside may be and where one surely was (see _Bracket).

    The interval from the last slice to this one may hold a crossing when the range of the corners' values
    at both, widened by the margins along a ray and across the cell, holds iso_value. Cells on the window's
    border (a corner not sampled here: outside the box) may always hold one.
    """
    b, iso = acc.bracket, acc.iso_value
    d = values.astype(np.float64) - iso
    low = np.minimum(np.minimum(d[:-1, :-1], d[1:, :-1]), np.minimum(d[:-1, 1:], d[1:, 1:]))
    high = np.maximum(np.maximum(d[:-1, :-1], d[1:, :-1]), np.maximum(d[:-1, 1:], d[1:, 1:]))
    r0, c0 = rows.start, cols.start
    inner = (slice(r0, r0 + low.shape[0]), slice(c0, c0 + low.shape[1]))
    before_k = b.cell_k[inner]
    seen = np.isfinite(before_k)
    span = np.where(seen, k - before_k, b.dk)
    lo = np.where(seen, np.minimum(b.low[inner], low), low)
    hi = np.where(seen, np.maximum(b.high[inner], high), high)
    wide = b.margins.along(span) + b.cell
    maybe = (lo - wide <= 0) & (hi + wide >= 0)
    first, last = b.first[inner], b.last[inner]
    new = maybe & np.isnan(first)
    first[new] = (k - span)[new]
    last[maybe] = k
    side, sure = b.side[inner], b.sure[inner]
    past = ((side > 0) & (high < -b.cell)) | ((side < 0) & (low > b.cell))
    sure[past & np.isnan(sure)] = k
    side[(side == 0) & (low > b.cell)] = 1
    side[(side == 0) & (high < -b.cell)] = -1
    b.low[inner], b.high[inner], b.cell_k[inner] = low, high, k
    # the border cells: the row and column before the window, and its last row and column
    stop_r, stop_c = r0 + d.shape[0], c0 + d.shape[1]
    for border in ((slice(max(r0 - 1, 0), r0), slice(max(c0 - 1, 0), stop_c)),
                   (slice(stop_r - 1, stop_r), slice(max(c0 - 1, 0), stop_c)),
                   (slice(max(r0 - 1, 0), stop_r), slice(max(c0 - 1, 0), c0)),
                   (slice(max(r0 - 1, 0), stop_r), slice(stop_c - 1, stop_c))):
        edge = b.first[border]
        edge[np.isnan(edge)] = k - b.dk
        b.last[border] = k
        b.cell_k[border] = np.nan
    acc.value[rows, cols] = values
    acc.last_k[rows, cols] = k


_EVALUATORS: dict = {}  # one entry: the last prepared data's interpolant and its slope bounds


def _evaluator(prepared, scene: Scene):
    """(evaluator, bounds) of the prepared data, kept while that data lives (a frame's bracket and its
    refinement, and an orbit's frames, share them)."""
    data = prepared.spectrum
    key = (scene.render.method, scene.render.precision)
    cached = _EVALUATORS.get("entry")
    if cached is not None and cached[0]() is data and cached[1] == key:
        return cached[2], cached[3]
    evaluator = refine.evaluator_for(data, methods.get(scene.render.method), scene.render.precision)
    bounds = evaluator.slope_bounds()
    _EVALUATORS["entry"] = (weakref.ref(data), key, evaluator, bounds)
    return evaluator, bounds


def _refine(intermediate, rows, cols, prepared, scene: Scene, plan) -> np.ndarray:
    """Each pixel's ray from the bracket of the four intermediate rays around it to its hit (refine.py)."""
    evaluator, bounds = _evaluator(prepared, scene)
    fact = plan.fact
    step = np.asarray(fact.direction) / fact.direction[fact.k]
    grid_i, grid_j = plan.grids
    height, width = rows.shape
    r0 = np.clip(np.floor(rows).astype(np.int64), 0, grid_i.count - 2)
    c0 = np.clip(np.floor(cols).astype(np.int64), 0, grid_j.count - 2)
    sign = fact.front_to_back  # s = sign k grows along the rays
    first, sure, last = (sign * intermediate[n, r0, c0] for n in range(3))  # the pixel's cell
    shape_xyz = prepared.spectrum.shape[::-1]
    k_in, k_out = refine.box_span(plan.origins, step, fact.k, shape_xyz)
    k_in, k_out = (k_in, k_out) if sign > 0 else (-k_out, -k_in)
    candidate = np.isfinite(first) & (k_in < k_out)
    k_hi = np.where(np.isfinite(sure), sure, last) + plan.dk
    k_lo = np.maximum(np.where(candidate, first, 0.0) - plan.dk / 2, k_in)
    k_hi = np.minimum(np.where(candidate, k_hi, 0.0), k_out)
    candidate &= k_lo < k_hi
    rounding = _ROUNDING[scene.render.precision] * evaluator.sup()
    margins = refine.Margins(bounds, step[::-1], 2 - fact.i, 2 - fact.j, rounding + evaluator.eps * evaluator.sup())
    rays = refine.Rays(plan.origins.reshape(-1, 3), step, fact.k, prepared.spectrum.offset, sign)
    channels = refine.iso_channels(evaluator, rays, scene.render.iso_value, candidate.ravel(), k_lo.ravel(),
                                   k_hi.ravel(), plan.dk, margins.along, prepared.spacing)
    return channels.reshape(5, height, width)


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
