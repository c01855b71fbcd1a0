"""Iso-surfaces on each final pixel's own ray: the method's interpolant at scattered points, the bracket's
margins, and the safeguarded Newton solve of value(P + t f) = iso (docs/design.md §1: the pixel ray P + t f).

Rays are parametrized by k, the principal axis (index space): point(k) = origin + (k - origin_k) * step,
step = direction / direction_k. Points handed to an evaluator are preprocessed (z, y, x) indices, so the
interpolant is the one the slice pass samples: the extended, windowed volume's Fourier series (the spectrum,
Nyquist bins split half to +n/2 and half to -n/2 as fourier.py splits them), or a spatial filter's tensor
product on the same extended volume (or its B-spline coefficients).
"""

from __future__ import annotations

import numpy as np

from fdrender.renderer import spatial

# The exact march samples each ray's runs this many times in its first round (one transform per round).
_PER_ROUND = 4
# An interval whose margin admits a crossing without a sign change is cut in this many pieces, and so on
# _DEPTH levels down (the margin shrinks with the square of the length): a grazing dip is found unless it is
# shallower than margin / 4^(2 _DEPTH) (or the rounding), a tangency. Four pieces cost 3 samples a level
# against 8's 7, and the levels take one transform each for all rays.
_SUBDIVIDE = 4
_DEPTH = 7
_NEWTON_STEPS = 40
# Second differences of samples h apart stand for h^2 |f''| to within a factor 0.57 for any single frequency
# below the band limit at h <= half a voxel (the sampled peak of 4 sin^2(wh/2) cos(wh/2) against (wh)^2,
# wh <= pi/2); margins take them SAFETY times, which covers that twice over (modes/iso.py's bracket too).
SAFETY = 4.0
# Newton on value and slope stops when its step is below this (k units; a k unit is at most a few voxels of
# path): that step lands within ~1e-5 (quadratic convergence), where the full gradient is then taken (the
# normal's error: ~1e-5 rad over a radius of curvature of 1 voxel), and the last step with it lands within
# ~1e-10, below the float32 samples' limit.
_POLISH = 3e-3


class FourierSeries:
    """The band-limited interpolant of a spectrum.Spectrum at arbitrary (z, y, x) preprocessed indices.

    The half spectrum along x is kept (a real signal: the value is Re of the sum over kx >= 0, interior kx
    counted twice), shifted to centred modes for the transform; z and y hold every frequency, an even n's
    Nyquist bin twice at half weight, so the transform's modes run -n/2 .. n/2.
    """

    def __init__(self, spec, precision: str):
        from fdrender.backend import nufft  # noqa: PLC0415 - finufft loads with the first iso frame

        self._nufft, self._precision = nufft, precision
        self.eps = nufft.EPS[precision]
        nz, ny, nx = spec.padded_shape
        data = np.asarray(spec.data).astype(np.complex128) / (nz * ny * nx)
        data = _centred(_centred(data, 0, nz), 1, ny)
        kx = np.arange(nx // 2 + 1)
        weight = np.where((kx == 0) | (2 * kx == nx), 1.0, 2.0)
        self.coefficients = data * weight
        self.modes = self.coefficients.shape
        self._shift_x = self.modes[2] // 2  # the transform's mode 0 is kx = shift_x
        # angular frequency of each mode, radians per preprocessed voxel, per axis
        self.omega = (2 * np.pi * (np.arange(self.modes[0]) - self.modes[0] // 2) / nz,
                      2 * np.pi * (np.arange(self.modes[1]) - self.modes[1] // 2) / ny,
                      2 * np.pi * kx / nx)
        self.periods = np.array([nz, ny, nx], dtype=np.float64)
        self._derivatives = {}
        self._series = None  # the transform's plan, made on first use

    def _set(self, which) -> np.ndarray:
        """The coefficients of the value (None), of d/d(axis) (0, 1, 2), or of the derivative along a
        direction (a (z, y, x) tuple)."""
        if which is None:
            return self.coefficients
        if which not in self._derivatives:
            if isinstance(which, int):
                factor = self.omega[which].reshape([-1 if a == which else 1 for a in range(3)])
            else:
                factor = sum(d * w.reshape([-1 if a == axis else 1 for a in range(3)])
                             for axis, (d, w) in enumerate(zip(which, self.omega, strict=True)))
            self._derivatives[which] = 1j * factor * self.coefficients
        return self._derivatives[which]

    def evaluate(self, points: np.ndarray, sets) -> list[np.ndarray]:
        """Each requested set (see _set) at the (M, 3) points, real."""
        if len(points) == 0:
            return [np.zeros(0) for _ in sets]
        if self._series is None:
            self._series = self._nufft.Series(self.modes, self._precision)
        x = 2 * np.pi * points / self.periods
        phase = np.exp(1j * self._shift_x * x[:, 2])
        return [np.real(v * phase) for v in self._series.evaluate(x, [self._set(which) for which in sets])]

    def sup(self) -> float:
        return float(np.sum(np.abs(self.coefficients)))


def _centred(data: np.ndarray, axis: int, n: int) -> np.ndarray:
    """A full axis in numpy order to modes -n/2 .. n/2 (even n: the Nyquist bin at both ends, halved)."""
    shifted = np.fft.fftshift(data, axes=axis)
    if n % 2:
        return shifted
    nyquist = np.take(shifted, [0], axis=axis) / 2
    return np.concatenate([nyquist, np.take(shifted, np.arange(1, n), axis=axis), nyquist], axis=axis)


class TensorFilter:
    """A spatial filter's interpolant (spatial.kernel_taps, periodic) at arbitrary (z, y, x) preprocessed
    indices: the tensor product the slice pass samples one axis at a time."""

    def __init__(self, coefficients, filter: str):
        self.data, self.filter = np.asarray(coefficients.data), filter
        self.eps = 0.0

    def evaluate(self, points: np.ndarray, sets) -> list[np.ndarray]:
        value, gradient = self._value_and_gradient(points, gradient=any(s is not None for s in sets))
        out = []
        for which in sets:
            if which is None:
                out.append(value)
            elif isinstance(which, int):
                out.append(gradient[which])
            else:
                out.append(sum(d * g for d, g in zip(which, gradient, strict=True)))
        return out

    def _value_and_gradient(self, points, gradient: bool):
        shape = self.data.shape
        flat = self.data.reshape(-1)
        taps, weights, slopes = [], [], []
        for axis in range(3):
            base = np.floor(points[:, axis])
            offsets, w = spatial.kernel_taps(self.filter, points[:, axis] - base)
            _, dw = spatial.kernel_taps(self.filter, points[:, axis] - base, derivative=True)
            taps.append([(base.astype(np.int64) + o) % shape[axis] for o in offsets])
            weights.append(w)
            slopes.append(dw)
        value = np.zeros(len(points))
        grads = np.zeros((3, len(points))) if gradient else None
        for a, (tz, wz, dz) in enumerate(zip(taps[0], weights[0], slopes[0], strict=True)):
            for b, (ty, wy, dy) in enumerate(zip(taps[1], weights[1], slopes[1], strict=True)):
                row = (tz * shape[1] + ty) * shape[2]
                for tx, wx, dx in zip(taps[2], weights[2], slopes[2], strict=True):
                    c = flat[row + tx].astype(np.float64)
                    value += wz * wy * wx * c
                    if gradient:
                        grads[0] += dz * wy * wx * c
                        grads[1] += wz * dy * wx * c
                        grads[2] += wz * wy * dx * c
        return value, grads

    def sup(self) -> float:
        return float(np.max(np.abs(self.data)))


def evaluator_for(data, method, precision: str):
    """The interpolant a method's slice pass samples: a spectrum's Fourier series, or a spatial filter's."""
    from fdrender.renderer.spectrum import Spectrum  # noqa: PLC0415

    if isinstance(data, Spectrum):
        return FourierSeries(data, precision)
    return TensorFilter(data, method.filter)


def box_span(origins: np.ndarray, step: np.ndarray, k_axis: int, shape_xyz) -> tuple[np.ndarray, np.ndarray]:
    """(k_in, k_out) of each ray origin + (k - origin_k) step inside the box [-0.5, n - 0.5)^3 (empty: in > out)."""
    k_in = np.full(origins.shape[:-1], -np.inf)
    k_out = np.full(origins.shape[:-1], np.inf)
    for axis in range(3):
        lo, hi = -0.5, shape_xyz[axis] - 0.5
        o = origins[..., axis] - origins[..., k_axis] * step[axis]  # the ray at k = 0
        if abs(step[axis]) < 1e-15:
            outside = (o < lo) | (o >= hi)
            k_in, k_out = np.where(outside, np.inf, k_in), np.where(outside, -np.inf, k_out)
            continue
        t0, t1 = (lo - o) / step[axis], (hi - o) / step[axis]
        k_in, k_out = np.maximum(k_in, np.minimum(t0, t1)), np.minimum(k_out, np.maximum(t0, t1))
    return k_in, k_out


class Rays:
    """Rays point(k) = origin + (k - origin_k) step in original (x, y, z) indices, k = sign s: s grows along
    the ray (front to back); evaluated at preprocessed (z, y, x) indices."""

    def __init__(self, origins: np.ndarray, step: np.ndarray, k_axis: int, offset_zyx, sign: int = 1):
        self.origins, self.step, self.k_axis, self.sign = origins, step, k_axis, sign
        self.offset = np.asarray(offset_zyx, dtype=np.float64)

    def subset(self, rays: np.ndarray) -> Rays:
        return Rays(self.origins[rays], self.step, self.k_axis, self.offset, self.sign)

    @property
    def forward(self) -> tuple[float, float, float]:
        """d point / d s in (z, y, x) preprocessed indices."""
        return tuple(float(v) * self.sign for v in self.step[::-1])

    def points(self, rays: np.ndarray, s: np.ndarray) -> np.ndarray:
        """(M, 3) preprocessed (z, y, x) indices of rays[m] at s[m]."""
        o = self.origins[rays]
        p = o + (self.sign * s - o[:, self.k_axis])[:, None] * self.step[None, :]
        return p[:, ::-1] + self.offset


def first_crossings(evaluator, rays: Rays, iso: float, k_lo: np.ndarray, k_hi: np.ndarray, h: float,
                    bend: np.ndarray | None = None, rounding: float = 0.0):
    """The first sign change of value - iso on each ray in [k_lo, k_hi], found by sampling every h.

    k_lo, k_hi: (R,), or (R, M) for M runs per ray, searched in order (NaN: no such run). bend (R,) bounds
    each ray's |d2 value / dk2| (None: no bound, sign changes only): an interval without a sign change whose
    chord comes within bend h^2 / 8 + rounding of iso, next to which the samples' differences turn (an
    extremum), may hide a dip through it and is cut in _SUBDIVIDE pieces, _DEPTH levels down (_resolve).
    Rays are sampled in rounds, _PER_ROUND samples each at first and twice as many each round after, so
    that a frame takes a few transforms of many points (each transform pays for an FFT of the whole
    spectrum). Returns (found (R,) bool, a, b, value at a, value at b), value meaning value - iso: a sign
    change between k = a and k = b where found.
    """
    k_lo, k_hi = np.atleast_2d(np.asarray(k_lo, dtype=np.float64).T).T, np.atleast_2d(np.asarray(k_hi).T).T
    count, run_total = k_lo.shape
    found = np.zeros(count, dtype=bool)
    a, b, va, vb = np.zeros(count), np.zeros(count), np.zeros(count), np.zeros(count)
    index = np.arange(count)
    margin_on = bend is not None
    bend = np.zeros(count) if bend is None else np.asarray(bend, dtype=np.float64)
    run = np.zeros(count, dtype=np.int64)
    usable = k_lo < k_hi  # NaN: False
    while True:  # each ray's first usable run
        skip = (run < run_total) & ~usable[index, np.minimum(run, run_total - 1)]
        if not skip.any():
            break
        run[skip] += 1
    active = run < run_total
    safe_run = np.minimum(run, run_total - 1)
    position, end = k_lo[index, safe_run].copy(), k_hi[index, safe_run].copy()
    value, before = np.full(count, np.nan), np.full(count, np.nan)  # before: the sample before `value`'s
    chunk = _PER_ROUND
    while active.any():
        live = index[active]
        steps = position[live, None] + h * np.arange(1, chunk + 1)[None, :]
        ends = np.minimum(steps, end[live, None])
        starts = np.concatenate([position[live, None], ends[:, :-1]], axis=1)
        real = ends - starts > 0  # a prefix of each row: only the samples inside a ray's run are taken
        rows, cols = np.nonzero(real)
        fresh = np.flatnonzero(np.isnan(value[live]))  # rays at a run's start: that sample too
        evaluated = evaluator.evaluate(rays.points(np.concatenate([live[fresh], live[rows]]),
                                                   np.concatenate([position[live[fresh]], ends[rows, cols]])),
                                       [None])[0] - iso
        value[live[fresh]] = evaluated[:len(fresh)]
        samples = np.full(ends.shape, np.nan)
        samples[rows, cols] = evaluated[len(fresh):]
        chain = np.concatenate([value[live, None], samples], axis=1)
        change = real & ((chain[:, :-1] <= 0) != (chain[:, 1:] <= 0))
        if margin_on:
            # a dip through iso between two samples is an extremum: the differences next to it turn
            steps_d = np.diff(np.concatenate([before[live, None], chain, np.full((len(live), 1), np.nan)], axis=1))
            turns = ~((steps_d[:, :-2] * steps_d[:, 1:-1] > 0) & (steps_d[:, 1:-1] * steps_d[:, 2:] > 0))
            # the curvature the ray's own samples show (second differences at both ends of an interval) counts
            # too: the bracket's bound is blind where it had no second difference (the box's edge)
            curve = np.abs(np.diff(steps_d, axis=1))
            own = SAFETY * np.fmax(curve[:, :-1], curve[:, 1:]) / (h * h)
            local = np.fmax(bend[live, None], np.nan_to_num(own))
            near = real & ~change & turns & _near(chain[:, :-1], chain[:, 1:], ends - starts, local, rounding)
            ray_bend = np.max(np.where(near, local, 0.0), axis=1, initial=0.0)
        else:
            near, ray_bend = np.zeros_like(real), bend[live]
        has, ra, rb, rva, rvb = _resolve(evaluator, rays, iso, live, starts, ends, chain, change, near,
                                         ray_bend, rounding)
        hit = live[has]
        found[hit] = True
        a[hit], b[hit], va[hit], vb[hit] = ra[has], rb[has], rva[has], rvb[has]
        taken = np.maximum(real.sum(axis=1), 1)
        position[live] = ends[np.arange(len(live)), taken - 1]
        before[live] = chain[np.arange(len(live)), taken - 1]
        value[live] = chain[np.arange(len(live)), taken]
        # rays at the end of a run go on at their next usable one
        over = live[~has & (position[live] >= end[live] - 1e-12)]
        run[over] += 1
        while True:
            skip = over[(run[over] < run_total) & ~usable[over, np.minimum(run[over], run_total - 1)]]
            if not len(skip):
                break
            run[skip] += 1
        again = over[run[over] < run_total]
        position[again], end[again] = k_lo[again, run[again]], k_hi[again, run[again]]
        value[again], before[again] = np.nan, np.nan
        active[live] = ~has & (run[live] < run_total)
        chunk *= 2
    return found, a, b, va, vb


def _near(v0, v1, length, bend, rounding: float) -> np.ndarray:
    """Where the chord from v0 to v1 (value - iso, `length` apart) comes within the margin of 0."""
    wide = bend * length * length / 8 + rounding
    return (np.fmin(v0, v1) - wide <= 0) & (np.fmax(v0, v1) + wide >= 0)


def _resolve(evaluator, rays: Rays, iso: float, live, starts, ends, chain, change, near, bend, rounding: float):
    """Per row of a round, the first interval holding a sign change, near intervals before it looked into:
    each cut in _SUBDIVIDE pieces (one transform for every row's at once), pieces with a sign change or a
    margin that still admits one kept, and so on _DEPTH levels down. Returns (found, a, b, va, vb) per row."""
    count = len(live)
    rows, cols = np.nonzero(change | near)  # row-major: in each row, in order along the ray
    ray = rows
    ia, ib = starts[rows, cols], ends[rows, cols]
    iva, ivb, ichange = chain[rows, cols], chain[rows, cols + 1], change[rows, cols]
    for level in range(_DEPTH + 1):
        first = np.full(count, np.inf)
        np.minimum.at(first, ray[ichange], ia[ichange])
        keep_change = ichange & (ia == first[ray])
        keep_near = ~ichange & (ia < first[ray])
        if level == _DEPTH or not keep_near.any():
            break
        nr, na, nb = ray[keep_near], ia[keep_near], ib[keep_near]
        cuts = na[:, None] + (nb - na)[:, None] * (np.arange(_SUBDIVIDE + 1) / _SUBDIVIDE)[None, :]
        inner = evaluator.evaluate(rays.points(live[np.repeat(nr, _SUBDIVIDE - 1)], cuts[:, 1:-1].ravel()),
                                   [None])[0].reshape(len(nr), _SUBDIVIDE - 1) - iso
        v = np.concatenate([iva[keep_near, None], inner, ivb[keep_near, None]], axis=1)
        sub_change = (v[:, :-1] <= 0) != (v[:, 1:] <= 0)
        sub_near = ~sub_change & _near(v[:, :-1], v[:, 1:], ((nb - na) / _SUBDIVIDE)[:, None], bend[nr, None],
                                       rounding)
        pr, pc = np.nonzero(sub_change | sub_near)
        ray = np.concatenate([ray[keep_change], nr[pr]])
        ia = np.concatenate([ia[keep_change], cuts[pr, pc]])
        ib = np.concatenate([ib[keep_change], cuts[pr, pc + 1]])
        iva = np.concatenate([iva[keep_change], v[pr, pc]])
        ivb = np.concatenate([ivb[keep_change], v[pr, pc + 1]])
        ichange = np.concatenate([np.ones(keep_change.sum(), dtype=bool), sub_change[pr, pc]])
    found = np.zeros(count, dtype=bool)
    out = [np.zeros(count) for _ in range(4)]
    picked = np.flatnonzero(keep_change)
    found[ray[picked]] = True
    for target, source in zip(out, (ia, ib, iva, ivb), strict=True):
        target[ray[picked]] = source[picked]
    return (found, *out)


def newton(evaluator, rays: Rays, iso: float, a: np.ndarray, b: np.ndarray, va: np.ndarray, vb: np.ndarray):
    """(k, gradient (3, M) in (z, y, x)) where value - iso = 0 on each ray, between a and b (values va and vb
    there, of opposite signs): from the chord's root, Newton steps on the value and its derivative along
    the ray kept inside the shrinking bracket (bisection where a step leaves it), until a step is below
    _POLISH; then one step more from the value and the full gradient, which is the normal's."""
    direction = np.asarray(rays.forward)
    count = len(a)
    lo, hi = a.astype(np.float64).copy(), b.astype(np.float64).copy()
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.where(va != vb, a + (b - a) * va / (va - vb), (a + b) / 2)
    k = np.clip(np.nan_to_num(k, nan=0.0), lo, hi)
    k = np.where(np.isfinite(va + vb), k, (lo + hi) / 2)
    rising = va <= 0  # value - iso goes from <= 0 at lo to > 0 at hi
    active = np.ones(count, dtype=bool)
    for _ in range(_NEWTON_STEPS):
        live = np.flatnonzero(active)
        if not len(live):
            break
        value, slope = evaluator.evaluate(rays.points(live, k[live]), [None, tuple(direction)])
        value -= iso
        below = (value <= 0) == rising[live]
        lo[live] = np.where(below, k[live], lo[live])
        hi[live] = np.where(below, hi[live], k[live])
        with np.errstate(divide="ignore", invalid="ignore"):
            step = k[live] - value / slope
        inside = np.isfinite(step) & (step > lo[live]) & (step < hi[live])
        new = np.where(inside, step, (lo[live] + hi[live]) / 2)
        done = (np.abs(new - k[live]) < _POLISH) | (value == 0) | (hi[live] - lo[live] < _POLISH)
        k[live] = np.where(value == 0, k[live], new)
        active[live] = ~done
    value, *gradient = evaluator.evaluate(rays.points(np.arange(count), k), [None, 0, 1, 2])
    gradient = np.stack(gradient)
    slope = direction @ gradient
    with np.errstate(divide="ignore", invalid="ignore"):
        step = k - (value - iso) / slope
    k = np.where(np.isfinite(step) & (step >= lo) & (step <= hi), step, k)
    return k, gradient


def iso_channels(evaluator, rays: Rays, iso: float, k_lo: np.ndarray, k_hi: np.ndarray, h: float,
                 bend: np.ndarray, rounding: float, spacing_xyz) -> np.ndarray:
    """(5, R) coverage (0/1), k of the hit and world gradient (x, y, z) there; k_lo, k_hi (R, M) the runs
    to search, h, bend and rounding as first_crossings takes them, all in s (k = rays.sign s)."""
    count = len(k_lo)
    channels = np.zeros((5, count))
    rays_index = np.flatnonzero(np.isfinite(k_lo).any(axis=1))
    sub = rays.subset(rays_index)
    found, a, b, va, vb = first_crossings(evaluator, sub, iso, k_lo[rays_index], k_hi[rays_index], h,
                                          bend[rays_index], rounding)
    hits = np.flatnonzero(found)
    if len(hits):
        s, gradient_zyx = newton(evaluator, sub.subset(hits), iso, a[hits], b[hits], va[hits], vb[hits])
        target = rays_index[hits]
        channels[0, target] = 1
        channels[1, target] = rays.sign * s
        for axis in range(3):  # (x, y, z) world: index derivative per voxel over the spacing
            channels[2 + axis, target] = gradient_zyx[2 - axis] / spacing_xyz[axis]
    return channels
