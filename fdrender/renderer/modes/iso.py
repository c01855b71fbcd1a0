"""render.mode = "iso": the first crossing of render.iso_value along each ray, shaded, with depth and normal AOVs.

The slice pass only brackets (value stream only, margins that bound what the interpolant can do between
samples and between rays); each final pixel's own ray is then solved on the method's interpolant
(renderer/refine.py): the hit and its normal come from no warp. "standard" keeps classic shear-warp's iso:
the crossing in the intermediate image, its depth and gradient images warped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fdrender.backend import fft
from fdrender.renderer import methods, modes, optics, refine, spectrum, view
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

    def bracket_rates(self, scene: Scene, camera) -> tuple[float, float] | None:
        """(samples per voxel unit across the rays, sampling distance along them) of the bracketing slice
        pass, or None where the slice pass finds the surface itself ("standard"). The bracket only has to
        find where each pixel's crossing may be, so it samples at the data's rate, not the image's:
        _BRACKET_SAMPLING along the rays and, across them, the image's rate held between 1 (no slice is
        low-passed below its own voxels) and 2 samples per voxel unit."""
        if self.needs_gradients(scene):
            return None
        rate = min(max(camera.zoom * scene.render.warp_oversampling, 1.0), _BRACKET_RATE)
        return rate, _BRACKET_SAMPLING

    def bracket(self, acc, prepared, scene: Scene, plan) -> None:
        """Make the slice pass bracket each final pixel's crossing (accumulate without gradients)."""
        if self.needs_gradients(scene):
            return
        grid_i, grid_j = plan.grids
        rows = ((plan.base[0] - grid_i.start) / grid_i.delta).ravel()
        cols = ((plan.base[1] - grid_j.start) / grid_j.delta).ravel()
        acc.bracket = new_bracket(plan.dk * plan.fact.front_to_back, plan.base[0].shape, rows, cols,
                                  _span(plan, prepared), prepared, scene)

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
        if acc.bracket is not None:
            _bracket(acc, values, rows, cols, k)
            return
        (_find_crossings_compiled if modes.kernels_pay(acc, values.size) else _find_crossings)(
            acc, values, gradient, rows, cols, k)

    def finished(self, acc, region) -> bool:
        """Every ray has found its surface (bracketing: every pixel's ray in the region has surely crossed)."""
        if acc.bracket is not None:
            b, (r, c) = acc.bracket, region
            _flush(b, acc.iso_value)
            # the search starts at the pixel the last call stopped at, which is likely still open
            b.unfinished = modes.compiled_kernels().open_ray(b.sure, b.rows, b.cols, r.start - 1, r.stop,
                                                            c.start - 1, c.stop, max(b.unfinished, 0))
            return b.unfinished < 0
        return bool(acc.hit[region].all())

    def finish(self, acc) -> np.ndarray:
        """(5, ...) coverage, the k of the surface and its gradient (x, y, z); bracketing: per final pixel
        (2 + 2 _RUNS, H, W), the k of the first sample past a sure crossing (NaN: none), the curvature bound
        along k where it may cross, and the start and end k of each run of intervals where it may (NaN: none;
        see _Bracket)."""
        if acc.bracket is not None:
            b = acc.bracket
            _flush(b, acc.iso_value)
            # each channel put in the final image's order once (by_pixel's scatter), into one array
            out = np.empty((2 + 2 * _RUNS, b.order.size))
            out[0, b.order], out[1, b.order] = b.sure, b.bend
            out[2:2 + _RUNS, b.order] = b.runs[:, :, 0].T  # the runs' starts, then their ends
            out[2 + _RUNS:, b.order] = b.runs[:, :, 1].T
            return out.reshape((2 + 2 * _RUNS,) + b.shape)
        surface = np.concatenate([acc.hit_k[None], acc.hit_gradient]).astype(acc.value.dtype)
        return np.concatenate([acc.hit[None].astype(acc.value.dtype), optics.fill_from_nearest(surface, acc.hit)])

    def warp(self, intermediate, rows, cols, filter) -> np.ndarray:
        """The hit mask is a step: linear, which cannot ring, antialiases its edge; depth and gradient are
        warped like values except across occlusions (warp.warp_surface)."""
        from fdrender.renderer.warp import warp, warp_surface  # noqa: PLC0415 - scipy loads with the first frame

        kernels = modes.loaded_kernels()
        return np.concatenate([warp(intermediate[:1], rows, cols, "linear", kernels),
                               warp_surface(intermediate[1:], rows, cols, filter, _OCCLUSION_JUMP, intermediate[0] > 0,
                                            kernels)])

    def on_final_rays(self, intermediate, rows, cols, filter, prepared, scene: Scene, plan) -> np.ndarray:
        """The (5, H, W) channels of finish, each pixel's from its own ray P + t f: the bracket from the
        intermediate rays around it, the crossing solved on the interpolant (docs/design.md §1)."""
        if self.needs_gradients(scene):
            return self.warp(intermediate, rows, cols, filter)
        return _refine(intermediate, prepared, scene, plan)

    def frame(self, channels, scene, plan, lights, coverage) -> tuple[np.ndarray, dict]:
        tf = scene.transfer_function
        iso_value = np.array([scene.render.iso_value])
        color = tuple(optics.classify(iso_value, tf)[0][:, 0]) if tf.points else (1.0, 1.0, 1.0)
        return iso_frame(channels, plan.origins[..., plan.fact.k], plan.fact.direction[plan.fact.k], lights, color)


# the slice pass's values are float32 or float64 samples of the interpolant: their rounding, relative to
# the series' l1 norm (a bound on its magnitude), widens every margin
_ROUNDING = {"float32": 2e-6, "float64": 1e-14}
# The bracketing pass: its sampling distance (voxel units) and its most samples per voxel unit across rays,
# steps at which second differences bound the interpolant between samples (refine.SAFETY). Measured: no
# crossing missed that a dense march of each pixel's ray finds (tests/test_iso_exact.py).
_BRACKET_SAMPLING = 0.5
_BRACKET_RATE = 2.0
# Runs of intervals where a ray may cross kept apart (the refinement samples none of the gaps between them).
_RUNS = 4


@dataclass
class _Bracket:
    """The slice pass's bracketing state, per final pixel (flat, grouped by cell: see kernels.iso_bracket), and
    the pixels' coordinates in the intermediate image (fixed along each ray)."""

    dk: float  # signed: the step from one slice to the next
    shape: tuple[int, int]  # of the final image
    order: np.ndarray  # the pixels' flat index in the final image, in the order of the arrays below
    rows: np.ndarray
    cols: np.ndarray
    rounding: float  # of the samples, in value units
    runs: np.ndarray  # (pixels, _RUNS, 2): the k where runs of intervals that may hold a crossing start, end
    run_count: np.ndarray
    gap: np.ndarray  # an interval that cannot hold one since the last run
    sure: np.ndarray  # k of the first sample past a sure crossing
    side: np.ndarray  # the side of iso the ray starts on, once sure of it (+1, -1; 0 not yet)
    bend: np.ndarray  # the largest |d2 f / dk2| (times refine.SAFETY) where the ray may cross
    # the estimate of value - iso at the last slice and the one before (NaN: none; out of date while the
    # pixel's cell is settled as one, kernels.iso_bracket)
    previous: np.ndarray
    before_previous: np.ndarray
    span: tuple[np.ndarray, np.ndarray]  # the k interval each ray keeps (volume.crop, render.clip; else all)
    cells: tuple  # the pixels' cells as kernels.iso_bracket takes them (_cells)
    parts: list  # cell indices that split the pixels evenly over the bracket's threads: walked at once (_flush)
    pending: list = field(default_factory=list)  # slices not bracketed yet: (values flat, top, left, shape, k)
    context: list = field(default_factory=list)  # the last two slices bracketed (the kernel's cell tests need them)
    scratch: np.ndarray = field(default_factory=lambda: np.empty(0))  # the kernel's, per cell of a batch's slices
    quiet: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int8))
    unfinished: int = -1  # the pixel finished() last found in its region and not surely crossed (-1: none)

    def by_pixel(self, values: np.ndarray) -> np.ndarray:
        """Per-pixel values (leading axis in this state's order) in the final image's flat order."""
        out = np.empty_like(values)
        out[self.order] = values
        return out


def new_bracket(dk: float, shape: tuple[int, int], rows: np.ndarray, cols: np.ndarray,
                span: tuple[np.ndarray, np.ndarray], prepared, scene: Scene) -> _Bracket:
    """The bracketing state before the first slice: no runs, no sure crossing, no estimates yet (the orthographic
    frame's and the perspective frame's, which differ only in their pixels' rows, cols and spans)."""
    rounding = _ROUNDING[scene.render.precision] * _evaluator(prepared, scene).sup()
    return _new_state(dk, shape, rows, cols, span, rounding)


def _new_state(dk: float, shape: tuple[int, int], rows: np.ndarray, cols: np.ndarray,
               span: tuple[np.ndarray, np.ndarray], rounding: float) -> _Bracket:
    """new_bracket's state, its pixels in the order of their cells (_cells)."""
    order, cells = _cells(rows, cols, span)
    count = rows.size
    return _Bracket(
        dk=dk, shape=shape, order=order, rows=rows[order], cols=cols[order], rounding=rounding,
        runs=np.full((count, _RUNS, 2), np.nan), run_count=np.zeros(count, dtype=np.int64),
        gap=np.zeros(count, dtype=np.bool_), sure=np.full(count, np.nan), side=np.zeros(count, dtype=np.int8),
        bend=np.zeros(count), previous=np.full(count, np.nan), before_previous=np.full(count, np.nan),
        span=(span[0][order], span[1][order]), cells=cells, parts=_parts(cells[0]))


# Walks per thread, taken as threads come free: the work is where the surface is, not where the pixels are. S3's
# frame waited for the bracket 0.81 s with one walk, 0.68 s with 2 on 2 threads, 0.63 s with 8, 0.74 s with 32
_PARTS_PER_THREAD = 4


def _parts(offsets: np.ndarray) -> list[int]:
    """Cell indices 0 = g_0 < g_1 < ... = cells that split the pixels (offsets: each cell's first, then the end)
    into _PARTS_PER_THREAD walks of equal pixel counts per thread (kernels.iso_bracket: a cell's pixels are its
    own, so the split changes no bit). The bracket runs beside the slice pass's transforms, which on S3 mostly
    wait for it."""
    cells = len(offsets) - 1
    shares = np.linspace(0, offsets[-1], _PARTS_PER_THREAD * fft.THREADS + 1)
    return sorted({0, cells, *(int(g) for g in np.clip(np.searchsorted(offsets, shares[1:-1]), 0, cells))})


def _cells(rows: np.ndarray, cols: np.ndarray, span: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, tuple]:
    """The pixels grouped by their cell of four intermediate rays (floor of rows and cols), so that
    kernels.iso_bracket can settle a whole cell at once: (the pixels' order, the cells as the kernel takes them:
    each one's first pixel and the end, its row and col, the largest k_in and smallest k_out of its pixels'
    spans, its mode). Pixels off the grid (not finite) form cells that it takes pixel by pixel."""
    count = rows.size
    on_grid = np.isfinite(rows) & np.isfinite(cols) & (np.abs(rows) < 2.0**40) & (np.abs(cols) < 2.0**40)
    cell_row = np.floor(np.where(on_grid, rows, 0)).astype(np.int64)
    cell_col = np.floor(np.where(on_grid, cols, 0)).astype(np.int64)
    order = np.lexsort((cell_col, cell_row, ~on_grid))
    on_grid, cell_row, cell_col = on_grid[order], cell_row[order], cell_col[order]
    new = np.ones(count, dtype=bool)
    new[1:] = (cell_row[1:] != cell_row[:-1]) | (cell_col[1:] != cell_col[:-1]) | (on_grid[1:] != on_grid[:-1])
    firsts = np.flatnonzero(new)
    span_lo, span_hi = np.zeros(firsts.size), np.zeros(firsts.size)
    if count:
        span_lo, span_hi = np.maximum.reduceat(span[0][order], firsts), np.minimum.reduceat(span[1][order], firsts)
        span_lo[~on_grid[firsts]] = np.inf  # never settled a cell at a time
    return order, (np.append(firsts, count).astype(np.int64), cell_row[firsts], cell_col[firsts], span_lo, span_hi,
                   np.zeros(firsts.size, dtype=np.int8))


def _single_cells(rows: np.ndarray, cols: np.ndarray, span: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, tuple]:
    """_cells' form in which kernels.iso_bracket takes every pixel on its own, slice by slice (a cell each, never
    settled as one): the plain bracket its cells must equal (tests)."""
    count = rows.size
    return np.arange(count), (np.arange(count + 1, dtype=np.int64), np.zeros(count, dtype=np.int64),
                              np.zeros(count, dtype=np.int64), np.full(count, np.inf), np.full(count, -np.inf),
                              np.zeros(count, dtype=np.int8))


def _span(plan, prepared) -> tuple[np.ndarray, np.ndarray]:
    """(k_in, k_out) per final pixel (flat) of what the crop and clip planes keep of its ray; +-inf without them
    (the box's edge is the windows')."""
    count = plan.base[0].size
    if plan.region is None or not plan.region.cut:
        return np.full(count, -np.inf), np.full(count, np.inf)
    step = np.asarray(plan.fact.direction) / plan.fact.direction[plan.fact.k]
    k_in, k_out = view.kept_span(plan.origins, step, plan.fact.k, plan.region)
    return k_in.ravel(), k_out.ravel()


def _bracket(acc: modes.Accumulator, values, rows: slice, cols: slice, k: float) -> None:
    """Record, per pixel, where its ray's crossing may be and where one surely was (see _Bracket): a copy of the
    slice's window waits until _BATCH have, then they are bracketed in one call."""
    b = acc.bracket
    top, left = rows.indices(acc.value.shape[0])[0], cols.indices(acc.value.shape[1])[0]
    b.pending.append((np.array(values, copy=True).ravel(), top, left, values.shape, float(k)))
    if len(b.pending) >= _BATCH:
        _flush(b, acc.iso_value)


# Slices bracketed per kernel call: each pixel's state (~70 bytes) is read once for them all
_BATCH = 8


def _flush(b: _Bracket, iso_value: float) -> None:
    """Bracket the pending slices, in order (kernels.iso_bracket), after the last two bracketed before them."""
    if not b.pending:
        return
    batch = b.context + b.pending
    first = len(b.context)
    b.context, b.pending = batch[-2:], []
    flats, tops, lefts, shapes, ks = zip(*batch, strict=True)
    starts = np.cumsum([0] + [f.size for f in flats[:-1]]).astype(np.int64)
    cells = sum(max(shape[0] - 1, 1) * max(shape[1] - 1, 1) for shape in shapes)
    if b.quiet.size < cells:  # the kernel's scratch, kept from batch to batch (fresh, its pages fault)
        b.scratch, b.quiet = np.empty(cells), np.empty(cells, dtype=np.int8)
    kernels = modes.compiled_kernels()
    tops, lefts = np.array(tops, dtype=np.int64), np.array(lefts, dtype=np.int64)
    heights = np.array([shape[0] for shape in shapes], dtype=np.int64)
    widths = np.array([shape[1] for shape in shapes], dtype=np.int64)
    flat, ks = np.concatenate(flats), np.array(ks)
    scale = kernels.largest_offset(flat, starts[max(first - 2, 0)], float(iso_value))
    bounds = []

    def bound(slice_first: int, slice_last: int) -> None:
        bounds.append(kernels.iso_bracket_bounds(heights, widths, tops, lefts, starts, flat, slice_first, slice_last,
                                                 float(iso_value), scale, refine.SAFETY, b.rounding, b.scratch,
                                                 b.quiet))

    # the slices' cells on the threads (each slice's are its own), then the pixels' cells: the same arrays either way
    refine.on_threads(bound, np.linspace(first, len(batch), fft.THREADS + 1).astype(np.int64), fft.THREADS)
    bounds = bounds[0]

    def walk(cell_first: int, cell_last: int) -> None:
        kernels.iso_bracket(*bounds, cell_first, cell_last, *b.cells, b.rows, b.cols, b.runs, b.run_count, b.gap,
                            b.sure, b.side, b.bend, b.previous, b.before_previous, *b.span, tops, lefts, heights,
                            widths, starts, flat, ks, first, float(b.dk), float(iso_value), refine.SAFETY)

    refine.on_threads(walk, b.parts, fft.THREADS)


def _evaluator(prepared, scene: Scene):
    """The prepared data's interpolant, kept while that data lives (a frame's bracket and its refinement,
    and an orbit's frames, share it)."""
    method, precision = scene.render.method, scene.render.precision
    return spectrum.kept(prepared.spectrum, "iso interpolant", (method, precision),
                         lambda: refine.evaluator_for(prepared.spectrum, methods.get(method), precision))


def _refine(intermediate, prepared, scene: Scene, plan) -> np.ndarray:
    """Each pixel's ray from its bracket (finish) to its hit (refine.py)."""
    evaluator = _evaluator(prepared, scene)
    fact = plan.fact
    step = np.asarray(fact.direction) / fact.direction[fact.k]
    height, width = plan.base[0].shape
    sign = fact.front_to_back  # s = sign k grows along the rays
    region = plan.region or view.box_region(prepared.spectrum.shape[::-1])
    k_in, k_out = view.kept_span(plan.origins, step, fact.k, region)  # the box, cut to the crop and clip planes
    rays = refine.Rays(plan.origins.reshape(-1, 3), step, fact.k, prepared.spectrum.offset, sign)
    return solve_rays(intermediate, evaluator, scene, rays, plan.dk, k_in.ravel(), k_out.ravel(),
                      prepared.spacing).reshape(5, height, width)


def solve_rays(intermediate, evaluator, scene: Scene, rays, dk: float, k_in: np.ndarray, k_out: np.ndarray,
               spacing) -> np.ndarray:
    """refine.iso_channels (5, pixels) of the pixels' rays (refine.Rays, s = rays.sign k) from the bracket's
    channels (finish; flat pixels in the rays' order): each pixel's runs, from half a slice before each start to
    a slice past its end or its sure crossing, kept to the ray's span [k_in, k_out] in k (the box, cut to the
    crop and clip planes), the margins widened by the samples' rounding and the evaluator's error. The
    orthographic frame's and the perspective frame's (which differ in their rays)."""
    sign = rays.sign
    sure, bend = sign * intermediate[0].ravel(), intermediate[1].ravel()
    start, end = intermediate[2:].reshape(2, _RUNS, -1).transpose(0, 2, 1)  # (pixels, runs), in k
    k_in, k_out = (k_in, k_out) if sign > 0 else (-k_out, -k_in)
    # in s, each pixel's runs side by side as the refinement reads them (written so: no transposed copies)
    k_lo, k_hi = np.empty(start.shape), np.empty(end.shape)
    np.multiply(start, sign, out=k_lo)
    k_lo -= dk / 2
    np.maximum(k_lo, k_in.reshape(-1, 1), out=k_lo)
    np.multiply(end, sign, out=k_hi)
    np.fmin(k_hi, sure[:, None], out=k_hi)
    k_hi += dk
    np.minimum(k_hi, k_out.reshape(-1, 1), out=k_hi)
    k_lo[~(k_lo < k_hi)] = np.nan  # no run, or none inside the box and before the sure crossing
    rounding = (_ROUNDING[scene.render.precision] + evaluator.eps) * evaluator.sup()
    return refine.iso_channels(evaluator, rays, scene.render.iso_value, k_lo, k_hi, dk, bend, rounding, spacing)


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
