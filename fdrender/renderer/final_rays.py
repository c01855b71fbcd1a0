"""Composite on each final pixel's own ray: the rule that chooses it over warping a composited intermediate image,
and the per-pixel compositing state (docs/accuracy.md, "Sharp transfer functions").

A composited intermediate image holds what the transfer function made of the slices: where the transfer function
is sharp against the data, that image has edges finer than its samples, and the final warp's resampling of it is
the frame's largest error (0.25 relative RMS on blobs under a triangular opacity peak of half-width 0.02, whatever
the sampling distance). The slices themselves are band-limited and sampled at the image's rate: interpolated at
each final pixel's ray before classification (kernels.sample_on_rays, Lagrange of degree ORDER - 1), every sample
is classified where the pixel's own ray P + t f is (docs/design.md §1), and nothing classified is resampled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fdrender.renderer import gradients as gradient_options
from fdrender.renderer import methods, modes, spectrum, view
from fdrender.scene import Scene, TransferFunction

# Samples per axis of the interpolation on the final rays (cubic Lagrange). On blobs under a peak of half-width
# 0.02 at sampling distance 0.5 (pre-integrated) the frame's error was 6.5e-3 (cubic) against 6.1e-3 (quintic) at
# 1 intermediate sample per voxel unit, 7.0e-3 against 5.6e-3 at 0.6: the slices' own error dominates, and
# cubic takes 16 taps a sample to quintic's 36.
ORDER = 4
# The rule: composite on the final rays where the transfer function's steepest opacity or premultiplied colour
# slope (per unit value), times the data's steepest gradient (value per voxel unit), over the intermediate image's
# samples per voxel unit, exceeds this: the change of classified opacity per intermediate sample past which the
# warp's error was measured to exceed pre-integrated sampling's at sampling distance 0.5 (docs/accuracy.md).
SHARP = 0.05
# ...and where the slices hold at least this many samples per voxel unit: the rays interpolate the slices' values,
# which near one sample per voxel carry data up to their Nyquist rate, where a cubic misses. Measured on rho_ml at
# 41^3 (content up to 0.94 of Nyquist), shaded, against the converged integral: warped / on the final rays 0.122 /
# 0.157 at zoom 0.8, 0.100 / 0.128 at 1, 0.086 / 0.087 at 1.5, 0.050 / 0.050 at 3 (band-limited blobs gain at
# every zoom: 0.31 / 0.005 at zoom 0.75).
MIN_RATE = 1.5
# z planes per run of sample_runs (the data gradient's differences, "auto" integration's sample rays)
RUN_PLANES = 16
# A grid planned at MIN_RATE can measure a rounding below it (1.4999999999999998 per voxel unit on anisotropic
# voxels): rates this close count as MIN_RATE.
_RATE_ROUNDING = 1e-9


def sharpness(tf: TransferFunction) -> float:
    """The steepest slope of the transfer function's opacity or premultiplied colour, per unit value (inf at a
    step: two points at one value with different opacity or colour)."""
    points = tf.points
    steepest = 0.0
    for a, b in zip(points, points[1:]):
        change = max([abs(b.opacity - a.opacity)]
                     + [abs(cb * b.opacity - ca * a.opacity) for ca, cb in zip(a.color, b.color, strict=True)])
        if change == 0:
            continue
        width = b.value - a.value
        steepest = max(steepest, change / width if width > 0 else math.inf)
    return steepest


def data_gradient(prepared) -> float:
    """The data's steepest gradient, value per voxel unit: the largest difference of neighbouring samples per axis
    (the spectrum's inverse for fourier, the spatial filters' data otherwise), per the axis's spacing, combined
    over the axes (an upper bound of the samples' gradient norm). Kept while the prepared data lives."""
    return spectrum.kept(prepared.spectrum, "data gradient", prepared.spacing, lambda: _steepest(prepared))


def sample_runs(prepared, planes: int = RUN_PLANES):
    """(start, values) per run of `planes` z planes of the samples the frames interpolate, on the padded grid: the
    spectrum's inverse for fourier (spectrum.inverse_planes: one array the spectrum's size meanwhile, not the copies
    of a whole inverse), the spatial filters' data otherwise (the original voxels at spectrum.offset)."""
    data = prepared.spectrum
    if np.iscomplexobj(data.data):
        yield from spectrum.inverse_planes(data, planes)
        return
    for start in range(0, data.data.shape[0], planes):
        yield start, data.data[start:start + planes]


def _steepest(prepared) -> float:
    """data_gradient, computed a run of z planes at a time (sample_runs; each run joined to the last plane of the run
    before, for the steps across)."""
    data = prepared.spectrum
    (z0, y0, x0), (nz, ny, nx) = data.offset, data.shape
    kernels = modes.compiled_kernels()
    steps, run = np.zeros(3), np.zeros(3)
    previous = None  # the last plane of the run before, the first step across
    for start, values in sample_runs(prepared):
        planes = values[max(0, z0 - start):max(0, z0 + nz - start), y0:y0 + ny, x0:x0 + nx]
        if not planes.shape[0]:
            continue
        # contiguous, one layout for the kernel (each layout is a compiled signature of its own)
        planes = np.ascontiguousarray(planes if previous is None else np.concatenate([previous, planes]))
        kernels.largest_steps(planes, run)
        np.maximum(steps, run, out=steps)
        previous = planes[-1:].copy()
    unit = view.voxel_unit(prepared.spacing)
    steepest = sum((float(steps[array_axis]) / float(prepared.spacing[2 - array_axis]) * unit) ** 2
                   for array_axis in range(3))
    return math.sqrt(steepest)


def image_rate(prepared, plan) -> float:
    """Intermediate samples per voxel unit, the coarser axis's (camera.zoom times render.warp_oversampling, or
    a little more: the grids are FFT-friendly lengths)."""
    unit = view.voxel_unit(prepared.spacing)
    return min(unit / (grid.delta * float(prepared.spacing[axis]))
               for grid, axis in zip(plan.grids, (plan.fact.i, plan.fact.j), strict=True))


def change_per_sample(prepared, scene: Scene, plan) -> float:
    """The rule's measure: classified opacity change per intermediate sample where the data is steepest."""
    return sharpness(scene.transfer_function) * data_gradient(prepared) / image_rate(prepared, plan)


def chosen(prepared, scene: Scene, plan) -> bool:
    """Whether this composite frame composites on its final rays (SHARP, MIN_RATE); not classic shear-warp (its own
    algorithm). A crop box or clip planes cut each final ray to its own kept interval (view.kept_span), as the
    warp path cuts the intermediate rays."""
    if not _may_composite_on_rays(scene, plan) or not _fine_enough(prepared, plan):
        return False
    return change_per_sample(prepared, scene, plan) > SHARP


def raised_rate(prepared, scene: Scene, plan) -> float | None:
    """MIN_RATE for a composite frame that the rule finds sharp (its classified opacity changes by more than SHARP
    per intermediate sample) but whose intermediate image is coarser than MIN_RATE: warped, its error would be the
    warp's, and on the final rays at its own rate the cubic would miss the slices' content near the voxels'
    Nyquist rate, so its slices are zoomed to MIN_RATE instead (docs/accuracy.md). None where the frame's own
    rate serves. At MIN_RATE the rule is applied again: on the final rays, or warped where the finer image has
    brought the change per sample down to SHARP."""
    if not _may_composite_on_rays(scene, plan) or _fine_enough(prepared, plan):
        return None
    return MIN_RATE if change_per_sample(prepared, scene, plan) > SHARP else None


def _may_composite_on_rays(scene: Scene, plan) -> bool:
    """A composite frame with slices in view, not classic shear-warp (its own algorithm)."""
    render = scene.render
    return render.mode == "composite" and not methods.get(render.method).voxel_slices and plan.grids is not None


def _fine_enough(prepared, plan) -> bool:
    """The intermediate image samples the slices at MIN_RATE or finer (_RATE_ROUNDING below it counts)."""
    return image_rate(prepared, plan) >= MIN_RATE * (1 - _RATE_ROUNDING)


def visible_range(tf: TransferFunction) -> tuple[float, float]:
    """(lo, hi): outside it the transfer function's opacity is 0 (the points beside the first and last point of
    nonzero opacity; +-inf where the end points themselves are opaque: they hold beyond)."""
    points = tf.points
    opaque = [n for n, point in enumerate(points) if point.opacity > 0]
    if not opaque:
        return math.inf, -math.inf
    first, last = opaque[0], opaque[-1]
    lo = -math.inf if first == 0 else points[first - 1].value
    hi = math.inf if last == len(points) - 1 else points[last + 1].value
    return float(lo), float(hi)


@dataclass
class FinalRays:
    """Per final pixel (flat): its intermediate-image coordinates, the k interval its ray keeps, and the final
    image being composited (`image`, an accumulator of the frame's shape)."""

    image: modes.Accumulator
    rows: np.ndarray
    cols: np.ndarray
    k_in: np.ndarray
    k_out: np.ndarray
    cells: dict  # slice position k -> its cell (k0, k1)
    dk: float
    shaded: bool  # the gradients are sampled too
    visible: tuple[float, float]  # the values whose classification may give opacity (_visible)
    first_i: np.ndarray  # each pixel's stencil (kernels.lagrange_weights of rows and cols)
    first_j: np.ndarray
    weights_i: np.ndarray
    weights_j: np.ndarray
    # per image row and per image column: the least k_in and the largest k_out of its rays that keep some of their
    # path (inf, -inf where none does), so that a slice's cell [c0, c1] is kept only by rays of the rows where
    # row_in < c1 and row_out > c0, and of the columns where col_in < c1 and col_out > c0
    row_in: np.ndarray
    row_out: np.ndarray
    col_in: np.ndarray
    col_out: np.ndarray

    def band(self, c0: float, c1: float) -> tuple[slice, slice]:
        """The image rows and columns outside which no ray keeps any of the cell [c0, c1] (empty where none does)."""
        spans = []
        for lo, hi in ((self.row_in, self.row_out), (self.col_in, self.col_out)):
            reached = np.flatnonzero((lo < c1) & (hi > c0))
            spans.append(slice(int(reached[0]), int(reached[-1]) + 1) if reached.size else slice(0, 0))
        return spans[0], spans[1]


def start(acc: modes.Accumulator, prepared, scene: Scene, plan, gradients: bool) -> FinalRays:
    """The final-ray state of a frame whose slice pass composites on its final pixels."""
    grid_i, grid_j = plan.grids
    fact = plan.fact
    shape = plan.base[0].shape
    rows = ((plan.base[0] - grid_i.start) / grid_i.delta).ravel()
    cols = ((plan.base[1] - grid_j.start) / grid_j.delta).ravel()
    step = np.asarray(fact.direction) / fact.direction[fact.k]
    region = plan.region if plan.region is not None else view.box_region(prepared.spectrum.shape[::-1])
    k_in, k_out = view.kept_span(plan.origins, step, fact.k, region)
    image = modes.new_accumulator("composite", shape, acc.transmittance.dtype, acc.sampling_distance, acc.tf,
                                  lights=acc.lights, voxel_unit=acc.voxel_unit, cut=True)
    image.compiled = acc.compiled
    cells = {float(k): (float(c[0]), float(c[1])) for k, c in zip(plan.positions, plan.cells, strict=True)}
    kernels = modes.compiled_kernels()
    stencils = []
    for positions in (rows, cols):
        first, weights = np.empty(positions.size, dtype=np.int64), np.empty((positions.size, ORDER))
        kernels.lagrange_weights(positions, ORDER, first, weights)
        stencils += [first, weights]
    keeps = k_in < k_out
    kept_in, kept_out = np.where(keeps, k_in, np.inf), np.where(keeps, k_out, -np.inf)
    return FinalRays(image=image, rows=rows, cols=cols, first_i=stencils[0], weights_i=stencils[1],
                     first_j=stencils[2], weights_j=stencils[3],
                     k_in=np.ascontiguousarray(k_in.ravel(), dtype=np.float64),
                     k_out=np.ascontiguousarray(k_out.ravel(), dtype=np.float64), cells=cells, dk=float(plan.dk),
                     shaded=gradients, visible=_visible(scene, acc), row_in=kept_in.min(axis=1),
                     row_out=kept_out.max(axis=1), col_in=kept_in.min(axis=0), col_out=kept_out.max(axis=0))


def _visible(scene: Scene, acc: modes.Accumulator) -> tuple[float, float]:
    """Where a sample's classification can give it opacity: for the point rule through its table, the table's range
    (gradients.visible_range: its linear pieces reach a little beyond the transfer function's points), else the
    transfer function's own (visible_range)."""
    tf = acc.tf
    if tf.integration == "point" and tf.gradient_weight is None:
        return gradient_options.visible_range(scene, acc.sampling_distance)
    return visible_range(tf)


# sample_on_rays' block sides where it reads none (not bounded)
_NO_SIDES = np.zeros((2, 2, 0, 0), dtype=np.int8)


def accumulate(state: FinalRays, values: np.ndarray, rows: slice, cols: slice, gradient, k: float) -> None:
    """Composite one slice window (values at intermediate [rows, cols]) on the final rays."""
    image = state.image
    top, left = rows.start or 0, cols.start or 0
    c0, c1 = state.cells[float(k)]
    height, width = image.transmittance.shape
    # the point rule composites only the rows and columns whose rays keep some of the cell: the others would add
    # nothing (on a box seen at an angle, about half of a frame's rays in each slice). The pre-integrated rule
    # composites every ray, as each sample becomes its ray's previous one, kept or not.
    band, columns = state.band(c0, c1) if image.value is None else (slice(0, height), slice(0, width))
    first, stop = band.start, band.stop
    if stop <= first or columns.stop <= columns.start:
        return
    stack = values[None] if gradient is None or not state.shaded else np.concatenate(
        [values[None], np.asarray(gradient, dtype=values.dtype)])
    stack = np.ascontiguousarray(stack)
    pixels = slice(first * width, stop * width)
    count = (stop - first) * (columns.stop - columns.start)
    out = np.empty((stack.shape[0], count), dtype=values.dtype)
    weights = np.empty(count, dtype=values.dtype)
    previous = (image.value.reshape(-1)[pixels] if image.value is not None
                else np.full((stop - first) * width, np.nan, dtype=values.dtype))
    kernels = modes.compiled_kernels()
    bounded = image.value is None
    sides = kernels.block_sides(stack[0], *state.visible) if bounded else _NO_SIDES

    def sample(lines: slice) -> float:
        return kernels.sample_on_rays(
            stack, int(top), int(left), state.rows[pixels], state.cols[pixels], state.first_i[pixels],
            state.first_j[pixels], state.weights_i[pixels], state.weights_j[pixels], state.k_in[pixels],
            state.k_out[pixels], c0, c1, state.dk, image.transmittance.reshape(-1)[pixels], previous, *state.visible,
            bounded, sides, out, weights, width, columns.start, columns.stop, lines.start, lines.stop)

    # the band's rows in pieces, shared with the frame's thread where it waits (each ray's bits are the same)
    largest = modes.largest_in_row_halves(stop - first, sample)
    shape = (stop - first, columns.stop - columns.start)
    sampled_gradient = out[1:].reshape((3,) + shape) if stack.shape[0] > 1 else None
    modes.accumulate(image, out[0].reshape(shape), band, columns, weights.reshape(shape), sampled_gradient, k,
                     largest if sampled_gradient is not None else None)


def finished(state: FinalRays, opaque: float) -> bool:
    return float(state.image.transmittance.max()) < opaque


def finish(state: FinalRays) -> np.ndarray:
    """The final image's premultiplied RGBA (4, H, W), as the warp would have given it."""
    return np.concatenate([state.image.color, (1 - state.image.transmittance)[None]])
