"""What of a composite frame is provably invisible: bounds of the band-limited interpolant per brick, and the rows
of each zoomed slice that must be computed (docs/speed.md, "Skipping what is provably invisible").

The rule (docs/speed.md states it, tests/test_skip.py checks it). The fourier method's samples are the
trigonometric interpolant p of the preprocessed volume's n samples per axis (its band |f| <= n/2). Its samples y
on the grid twice as fine (the spectrum zero-padded: exact) are oversampled by 2, so p = sum_m y_m K(x - m) for
any fine-grid kernel K whose spectrum is 1 on that band; K's spectrum falls smoothly to 0 beyond it (fine_kernel),
so that the sum of |K| over the shifts, L (1.68 per axis), stays small and its tails decay fast. (The original
grid's own kernel, the Dirichlet kernel, would weigh the samples by its Lebesgue constant, ~ (2/pi) ln n per
axis, and its tails as 1/distance.) For a brick B (b voxels a side, b a divisor of the axis), with c and h the
middle and half range of the fine samples within one brick of B, and G_r the largest |y - c| within r bricks
(r = 2, 4, 8) and over the whole grid:

    |p(x) - c| <= h L^3 + T(1) G_2 + T(2) G_4 + T(4) G_8 + T(8) G + 1e-4 max|y|      for every x in B,

where T(r) = sum over the axes a of tau_a(r) L^2 bounds the |K^3| mass beyond r bricks along some axis (tau: the
1D mass beyond 2 r b - 1 fine samples, so positions half a voxel outside B are covered too), and the last term
covers the float32 rounding of the frame's resampling against the exact interpolant. L and tau are evaluated at
256 phases per fine sample and taken 5 % larger. A brick whose bound misses the transfer function's visible
range (optics.ClassificationTable.visible_lo, visible_hi) holds no sample that adds anything.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass

import numpy as np

from fdrender.renderer.spectrum import inverse_planes, kept

# Voxels per brick edge; the bound looks BRICK voxels beyond a brick on every side (R = 2 BRICK fine samples).
BRICK = 4
# Phases per fine sample at which the kernel's mass is evaluated, and the margin on the largest.
_PHASES = 256
_MARGIN = 1.05
# Relative slack for the frame's float32 arithmetic (k-resampling, zoom FFTs) against the exact interpolant.
_ROUNDING = 1e-4


@dataclass(frozen=True)
class BrickBounds:
    """lo, hi : (bricks z, y, x) bounds of the interpolant over each brick [q b, (q + 1) b) of the preprocessed
    (periodic) grid; brick : b per array axis (z, y, x), in voxels, a divisor of the axis's length."""

    lo: np.ndarray
    hi: np.ndarray
    brick: tuple[int, int, int]


def brick_size(n: int, target: int = BRICK) -> int:
    """The divisor of n nearest `target` from 4 to 2 target (padded lengths are 2-3-5-7-smooth: one is
    there); n itself (one brick along the axis) where none is."""
    divisors = [d for d in range(4, 2 * target + 1) if n % d == 0]
    return min(divisors, key=lambda d: (abs(d - target), d)) if divisors else n


def _taper(nu: np.ndarray) -> np.ndarray:
    """1 for |nu| <= 1/4 (cycles per fine sample), 0 from 1/2, the quintic smoothstep between: of the tapers
    tried (linear, cosine, quintic, C-infinity) the one with the least bound (L = 1.60, mass beyond 16 fine
    samples 1.1e-3, beyond 48 3.3e-5)."""
    u = np.clip((np.abs(nu) - 0.25) / 0.25, 0.0, 1.0)
    return 1 - u**3 * (10 - 15 * u + 6 * u**2)


def fine_kernel(n: int, phases: np.ndarray) -> np.ndarray:
    """K(t - m), (len(phases), 2n): the fine-grid kernel of an axis of n samples (2n fine samples m, t = phases in
    fine samples): its spectrum 1 on the interpolant's band |f| <= n/2 (an even n's Nyquist pair included),
    _taper's fall beyond it, so that sum_m y_m K(t - m) is the interpolant at t for the fine samples y."""
    fine = 2 * n
    f = np.fft.rfftfreq(fine, d=1.0 / fine)
    gains = _taper(f / fine)
    gains[f <= n / 2] = 1.0
    ramp = np.exp(-2j * np.pi * f[None, :] * np.asarray(phases, dtype=np.float64)[:, None] / fine)  # K(m - t)
    return np.fft.irfft(gains[None, :] * ramp, fine, axis=1)


@functools.lru_cache(maxsize=64)
def kernel_constants(n: int, reach: int) -> tuple[float, float]:
    """(L, tau) of fine_kernel(n): the largest sum of |K(t - m)| over the fine samples m, and the largest over
    those further than reach - 1 fine samples from t, over 0 <= t < 1 (_PHASES phases, the largest times
    _MARGIN)."""
    fine = 2 * n
    phases = np.arange(_PHASES) / _PHASES
    values = np.abs(fine_kernel(n, phases))
    distance = np.abs(phases[:, None] - np.arange(fine)[None, :])
    distance = np.minimum(distance, fine - distance)  # periodic
    total = values.sum(axis=1).max()
    tail = np.where(distance > reach - 1, values, 0.0).sum(axis=1).max()
    return float(total * _MARGIN), float(tail * _MARGIN)


def _cells(array: np.ndarray, axis: int, width: int, function) -> np.ndarray:
    """function (np.min or np.max) over consecutive runs of `width` samples along `axis` (width divides it)."""
    shape = array.shape[:axis] + (array.shape[axis] // width, width) + array.shape[axis + 1:]
    return function(array.reshape(shape), axis=axis + 1)


def _dilate(cells: np.ndarray, radius: int, function) -> np.ndarray:
    """function over the (2 radius + 1)^3 cells around each cell, periodic."""
    out = cells
    for axis in range(3):
        radius_here = min(radius, (cells.shape[axis] - 1) // 2)
        rolled = [np.roll(out, shift, axis=axis) for shift in range(-radius_here, radius_here + 1)]
        out = function(np.stack(rolled), axis=0) if len(rolled) > 1 else out
        if radius_here < radius and cells.shape[axis] > 1:  # the rings wrap around the whole axis
            out = np.broadcast_to(function(out, axis=axis, keepdims=True), out.shape)
    return np.ascontiguousarray(out)


def _brick_cells(spec, brick: tuple[int, int, int], fine: bool) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) per brick of the interpolant's samples on the grid (fine False) or the grid twice as fine: the
    even planes and then the odd ones (fine), whole bricks of planes at a time."""
    bz, by, bx = brick
    lo = np.empty(tuple(n // b for n, b in zip(spec.padded_shape, brick, strict=True)))
    hi = np.empty_like(lo)
    step = 2 if fine else 1  # samples per grid sample along y and x
    for odd in ((False, True) if fine else (False,)):
        # a brick of planes at a time where fine (each plane is 4x the grid's), else about 16
        for start, values in inverse_planes(spec, bz if fine else max(bz, 16 // bz * bz), odd, fine):
            rows = slice(start // bz, (start + values.shape[0]) // bz)
            cells = [_cells(_cells(_cells(values, 0, bz, function), 1, step * by, function), 2, step * bx, function)
                     for function in (np.min, np.max)]
            if odd:
                np.minimum(lo[rows], cells[0], out=lo[rows])
                np.maximum(hi[rows], cells[1], out=hi[rows])
            else:
                lo[rows], hi[rows] = cells
    return lo, hi


def fine_samples_cells(spec, brick: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) of the fine samples (the interpolant at half-voxel steps) in each brick, (bricks z, y, x); from
    the spectrum, a few planes at a time."""
    return _brick_cells(spec, brick, fine=True)


# The rings (in bricks) beyond the near one whose own ranges bound the kernel's tails there; beyond the last,
# the whole grid's range.
RINGS = (1, 2, 4, 8)


def interpolant_bounds(spec, target: int = BRICK) -> BrickBounds:
    """Conservative (lo, hi) of the band-limited interpolant over each brick of the spectrum's grid (the rule
    in the module's docstring, with a ring of bricks per entry of RINGS)."""
    brick = tuple(brick_size(n, target) for n in spec.padded_shape)
    cell_lo, cell_hi = fine_samples_cells(spec, brick)
    low, high = float(cell_lo.min()), float(cell_hi.max())
    totals = [kernel_constants(n, 1)[0] for n in spec.padded_shape]
    lebesgue = float(np.prod(totals))

    def tail(radius: int) -> float:
        """sup over a brick's points of the |K^3| mass beyond `radius` bricks in some axis."""
        return sum(kernel_constants(n, 2 * radius * b)[1] * lebesgue / totals[a]
                   for a, (n, b) in enumerate(zip(spec.padded_shape, brick, strict=True)))

    near_lo, near_hi = _dilate(cell_lo, RINGS[0], np.min), _dilate(cell_hi, RINGS[0], np.max)
    c, h = (near_lo + near_hi) / 2, (near_hi - near_lo) / 2
    extent = h * lebesgue + _ROUNDING * max(abs(low), abs(high))
    for inner, outer in itertools.pairwise(RINGS):
        ring_lo, ring_hi = _dilate(cell_lo, outer, np.min), _dilate(cell_hi, outer, np.max)
        extent += tail(inner) * np.maximum(ring_hi - c, c - ring_lo)
    extent += tail(RINGS[-1]) * np.maximum(high - c, c - low)
    return BrickBounds(lo=c - extent, hi=c + extent, brick=brick)


def sample_ranges(spec, target: int = BRICK) -> BrickBounds:
    """A forecast of interpolant_bounds from the samples themselves (the padded grid's, one inverse FFT: an eighth
    of the bounds' cost), the near term of the rule on them: c +- h L^3 over one brick around each brick. No bound
    (the rings' terms are left out, and the samples are not the fine samples): a frame asks it first, and the
    bounds only where pruning may pay by it."""
    brick = tuple(brick_size(n, target) for n in spec.padded_shape)
    ranges = [_dilate(cells, RINGS[0], function)
              for cells, function in zip(_brick_cells(spec, brick, fine=False), (np.min, np.max), strict=True)]
    lebesgue = float(np.prod([kernel_constants(n, 1)[0] for n in spec.padded_shape]))
    c, h = (ranges[0] + ranges[1]) / 2, (ranges[1] - ranges[0]) / 2
    return BrickBounds(lo=c - h * lebesgue, hi=c + h * lebesgue, brick=brick)


def bounds_of(spec, kind: str = "bounds") -> BrickBounds:
    """interpolant_bounds ("bounds") or sample_ranges ("samples") of a prepared spectrum, computed once while it lives
    (an orbit's frames share them)."""
    compute = interpolant_bounds if kind == "bounds" else sample_ranges
    return kept(spec, f"skip {kind}", None, lambda: compute(spec))


# "prune": the zoomed slices' rows that are provably invisible or whose rays are opaque are not computed, where
# the rule says it pays (PAYS_BELOW); "rows": the same pruned transforms with every row of each slice's window (the
# reference pruning is held to); "off": fourier_zoom_shift's whole slices. Frames use "off": since the compositing
# thread works through queued batches and the passes ramp up, the 2D transforms are not what a frame waits for,
# and pruning paid nowhere measured (docs/speed.md, "Where it pays"). On the 2-core machine, "prune" against
# "off" (warm frames; the first frame of a spectrum also makes the bounds): 12 blobs of 256^3 at 256^2, 64 % of
# the rows computed, 1.12 against 1.06 s (first frame 2.52 against 1.60 s); one blob, 8 % of the rows, 0.81
# against 0.75 s at zoom 1 and 1.11 against 1.17 s at zoom 2, 512^2 (first frames 2.6 and 2.9 against 0.7 and
# 1.2 s); the 12 blobs at 512^3, 45 %, 28.0 against 25.3 s (first frame 38.0 against 27.5 s). No scene of
# scenes/ prunes: the shaded ones take difference gradients, and rho_ml's 95 % forecast keeps whole slices.
# Tests and bench/speed.py --skip switch it.
MODE = "off"
# rows computed, rows in the slices' windows, rows of the whole zoomed slices (the FFT's); summed over frames
COUNTS = {"computed": 0, "window": 0, "zoomed": 0, "invisible": 0, "opaque": 0}


def pruning(prepared, scene, plan, windows) -> Pruning | None:
    """The frame's Pruning, or None where it does not apply: only the composite mode's point rule with the
    value's table (the pre-integrated rule reads each ray's previous sample, the gradient weight the
    gradient), through the fourier method (whose samples the bounds are of)."""
    tf, render = scene.transfer_function, scene.render
    if (MODE == "off" or render.mode != "composite" or render.method != "fourier" or tf.integration != "point"
            or tf.gradient_weight is not None):
        return None
    if MODE == "prune":  # where the forecast from the samples leaves too much to compute, the bounds are not made
        best = Pruning(prepared, scene, plan, windows, "samples")
        if best.visible is not None and best.predicted_share() > PAYS_BELOW:
            return None
    pruning = Pruning(prepared, scene, plan, windows)
    if MODE == "prune" and pruning.predicted_share() > PAYS_BELOW:
        return None
    return pruning


# The pruned transforms and their bookkeeping pay for themselves where a frame's bounds prove at least this share
# of its zoomed rows unneeded (every 8th slice's rows predicted from the bricks alone): on the 2-core machine, S1
# (95 % of the rows needed) and the CT head (96 %) rendered 10 % slower in process CPU time with them, S2 (63 %)
# 10 % faster. Below it, the frame's transforms are the whole slices', as without skipping (the same bits).
PAYS_BELOW = 0.8


# A ray whose transmittance is below this adds less than float32 resolves next to 1 (the composite mode's
# `finished` rule): its samples are not computed. What it would have added is below its transmittance.
OPAQUE = 2.0**-24
# Opacity is read every SNAPSHOT slices; slice s is pruned with the transmittance after slices
# [0, SNAPSHOT floor(s / SNAPSHOT) - 2 SNAPSHOT), which the compositing thread has surely finished (it is at most
# one batch of SLICES_PER_CALL behind), whatever the slabs and the threads' timing.
SNAPSHOT = 8


class Pruning:
    """Which rows of each zoomed slice a composite frame needs: those of its window (intermediate pixels its
    rays reach) that cross, in some brick column, both a brick whose bound meets the transfer function's visible
    range and a ray not yet opaque (transmittance >= OPAQUE, from the snapshot SNAPSHOT describes)."""

    def __init__(self, prepared, scene, plan, windows, ranges: str = "bounds"):
        """ranges: which brick ranges decide visibility: "bounds" (interpolant_bounds, the rule) or "samples"
        (sample_ranges: only to forecast the share the bounds would leave)."""
        from fdrender.renderer import optics  # noqa: PLC0415

        spec, fact = prepared.spectrum, plan.fact
        self.windows, self.plan = windows, plan
        self.grids = plan.grids
        self.offsets = [spec.offset[2 - axis] for axis in (fact.k, fact.i, fact.j)]
        table = optics.classification_table(scene.transfer_function,
                                            np.dtype(scene.render.precision).type(plan.sampling_distance))
        lo, hi = table.visible_lo, table.visible_hi
        # a value every sample of a skipped row could stand for: alpha 0 for every path (below or above the
        # visible range); any finite value where rows are skipped only for opaque rays
        self.fill = (lo - (1 + abs(lo)) if np.isfinite(lo) else hi + (1 + abs(hi)) if np.isfinite(hi) else 0.0)
        magnifying = all(grid.m >= spec.padded_shape[2 - axis] for grid, axis in zip(self.grids, (fact.i, fact.j)))
        self.visible, self.brick = None, (max(spec.padded_shape),) * 3  # (k, i, j)
        if MODE == "prune" and lo > hi:  # nothing is visible
            self.visible = np.zeros((1, 1, 1), dtype=bool)
        elif MODE == "prune" and magnifying and (np.isfinite(lo) or np.isfinite(hi)):
            bounds = bounds_of(spec, ranges)
            visible = ~((bounds.hi < lo) | (bounds.lo > hi))
            self.visible = visible.transpose(2 - fact.k, 2 - fact.i, 2 - fact.j)
            self.brick = tuple(bounds.brick[2 - axis] for axis in (fact.k, fact.i, fact.j))
        self._open: dict[int, np.ndarray] = {}  # B -> prefix sums along j of (T >= OPAQUE) after slices [0, B)
        self._rows: dict[tuple[int, int], list[np.ndarray]] = {}

    def predicted_share(self) -> float:
        """The share of the zoomed rows (M_i per slice) that every 8th slice needs by the bricks alone."""
        sampled = range(0, len(self.windows), 8)
        if not sampled:
            return 1.0
        needed = sum(len(self._slice_rows(index, count=False)) for index in sampled)
        return needed / (len(sampled) * self.grids[0].m)

    def composited(self, count: int, acc) -> None:
        """Called by the compositing thread once slices [0, count) are composited (or skipped)."""
        if MODE == "prune" and count % SNAPSHOT == 0:
            open_rays = ~(acc.transmittance < OPAQUE)  # NaN stays open
            prefix = np.zeros((open_rays.shape[0], open_rays.shape[1] + 1), dtype=np.int32)
            np.cumsum(open_rays, axis=1, out=prefix[:, 1:])
            self._open[count] = prefix

    def rows(self, first_index: int, count: int) -> list[np.ndarray]:
        """The zoomed rows to compute of slices first_index .. first_index + count - 1."""
        key = (first_index, count)
        if key not in self._rows:
            oldest = SNAPSHOT * (first_index // SNAPSHOT) - 2 * SNAPSHOT
            for old in [b for b in self._open if b < oldest]:
                del self._open[old]
            self._rows = {key: [self._slice_rows(index) for index in range(first_index, first_index + count)]}
        return self._rows[key]

    def _slice_rows(self, index: int, count: bool = True) -> np.ndarray:
        """Slice index's rows to compute; count: add them to COUNTS (not for predicted_share)."""
        wi, wj = self.windows[index]
        grid_i, grid_j = self.grids
        counts = COUNTS if count else dict.fromkeys(COUNTS, 0)
        counts["zoomed"] += grid_i.m
        counts["window"] += wi.stop - wi.first
        if wi.stop <= wi.first or wj.stop <= wj.first:
            return wi.rows[:0]
        prefix = self._open.get(SNAPSHOT * (index // SNAPSHOT) - 2 * SNAPSHOT) if count else None
        if self.visible is None and prefix is None:
            counts["computed"] += wi.stop - wi.first
            return wi.rows
        plan, fact, (b_k, b_i, b_j) = self.plan, self.plan.fact, self.brick
        offset_k, offset_i, offset_j = self.offsets
        at = plan.positions[index] - plan.k_ref
        # the window's columns in runs of one brick column each (padded-grid positions, increasing)
        columns = np.arange(wj.first, wj.stop)
        column_j = grid_j.start + columns * grid_j.delta + fact.slope[1] * at + offset_j
        brick_j = np.floor(column_j / b_j).astype(np.intp)
        starts = np.concatenate([[0], np.flatnonzero(np.diff(brick_j)) + 1])
        ends = np.append(starts[1:], len(columns))
        candidate = np.ones((wi.stop - wi.first, len(starts)), dtype=bool)
        if self.visible is not None:
            nk, ni, nj = self.visible.shape
            brick_k = int(np.floor((plan.positions[index] + offset_k) / b_k)) % nk
            row_i = grid_i.start + np.arange(wi.first, wi.stop) * grid_i.delta + fact.slope[0] * at + offset_i
            brick_i = np.floor(row_i / b_i).astype(np.intp) % ni
            candidate = self.visible[brick_k][brick_i][:, brick_j[starts] % nj]
            invisible = ~candidate.any(axis=1)
            counts["invisible"] += int(invisible.sum())
        if prefix is not None:
            window = prefix[wi.first:wi.stop]
            open_runs = window[:, wj.first + ends] > window[:, wj.first + starts]
            before = candidate.any(axis=1)
            candidate = candidate & open_runs
            counts["opaque"] += int((before & ~candidate.any(axis=1)).sum())
        keep = candidate.any(axis=1)
        counts["computed"] += int(keep.sum())
        return wi.rows[keep]

    def zoom(self, first_index: int, count: int, fill: float | None = None):
        """A zoom_shift for the batch of slices first_index .. + count: fourier_zoom_shift_rows at its rows,
        the others `fill` (the value's fill by default; 0 for the gradient streams)."""
        from fdrender.renderer import fourier  # noqa: PLC0415

        chosen = self.rows(first_index, count)
        fill = self.fill if fill is None else fill

        def zoom_shift(slices, n, out_shape, shifts, derivative=None):
            return fourier.fourier_zoom_shift_rows(slices, n, out_shape, shifts, chosen, fill, derivative)

        return zoom_shift
