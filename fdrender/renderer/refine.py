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

# The exact march samples each ray's bracket this many times per round (one transform per round).
_PER_ROUND = 8
# An interval whose margin admits a crossing without a sign change is cut in this many pieces, and so on
# _DEPTH levels down (the margin shrinks with the square of the length): a grazing dip is found unless it is
# shallower than margin / 8^(2 _DEPTH) (or the rounding), a tangency.
_SUBDIVIDE = 8
_DEPTH = 5
_NEWTON_STEPS = 40
# Newton stops when its step is below this (k units; a k unit is at most a few voxels of path).
_K_TOLERANCE = 1e-9


class FourierSeries:
    """The band-limited interpolant of a spectrum.Spectrum at arbitrary (z, y, x) preprocessed indices.

    The half spectrum along x is kept (a real signal: the value is Re of the sum over kx >= 0, interior kx
    counted twice), shifted to centred modes for the transform; z and y hold every frequency, an even n's
    Nyquist bin twice at half weight, so the transform's modes run -n/2 .. n/2.
    """

    def __init__(self, spec, precision: str):
        from fdrender.backend import fft, nufft  # noqa: PLC0415 - finufft loads with the first iso frame

        self._nufft, self._threads = nufft, fft.THREADS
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
            self._series = self._nufft.Series(self.modes, self.eps, self._threads)
        x = 2 * np.pi * points / self.periods
        phase = np.exp(1j * self._shift_x * x[:, 2])
        return [np.real(v * phase) for v in self._series.evaluate(x, [self._set(which) for which in sets])]

    def slope_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(S1 (3,), S2 (3, 3)): sup |d f / d x_a| <= S1[a] and sup |d2 f / d x_a d x_b| <= S2[a, b], from the
        coefficients' l1 norms weighted by |omega| (the series converges absolutely)."""
        magnitude = np.abs(self.coefficients)
        w = [np.abs(o).reshape([-1 if a == axis else 1 for a in range(3)]) for axis, o in enumerate(self.omega)]
        s1 = np.array([float(np.sum(magnitude * w[a])) for a in range(3)])
        s2 = np.array([[float(np.sum(magnitude * w[a] * w[b])) for b in range(3)] for a in range(3)])
        return s1, s2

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

    def slope_bounds(self) -> tuple[np.ndarray, None]:
        """(S1 (3,), None): sup |d f / d x_a| <= (max_t sum |w'|) (max_t sum |w|)^2 half the coefficients'
        range (the derivative weights sum to 0, so only deviations from the mid-range count). No bound on
        the second derivative: linear's is a kink."""
        t = np.linspace(0, 1, 1001)
        _, w = spatial.kernel_taps(self.filter, t)
        _, dw = spatial.kernel_taps(self.filter, t, derivative=True)
        total = float(np.max(np.sum(np.abs(w), axis=0)))
        slope = float(np.max(np.sum(np.abs(dw), axis=0)))
        half_range = (float(self.data.max()) - float(self.data.min())) / 2
        return np.full(3, 1.01 * slope * total**2 * half_range), None

    def sup(self) -> float:
        return float(np.max(np.abs(self.data)))


class Margins:
    """How far the interpolant can stray from what samples show (Bernstein-type bounds from slope_bounds).

    along(h): between two samples h apart (k units) on one ray, from the linear interpolation of the two;
    lateral(e): between two parallel rays e apart (index voxels along i and j) at one k.
    """

    def __init__(self, bounds, step_zyx: np.ndarray, i_axis: int, j_axis: int, rounding: float):
        s1, s2 = bounds
        u = np.abs(step_zyx)
        self.first = float(u @ s1)  # sup |d f / d k|
        self.second = None if s2 is None else float(u @ s2 @ u)  # sup |d2 f / d k2|
        self._s1_i, self._s1_j = float(s1[i_axis]), float(s1[j_axis])
        self._s2_i, self._s2_j = (None, None) if s2 is None else (float(s2[i_axis, i_axis]), float(s2[j_axis, j_axis]))
        self.rounding = rounding

    def along(self, h):
        h = np.abs(h)
        bound = self.first * h / 2
        if self.second is not None:
            bound = np.minimum(bound, self.second * h * h / 8)
        return bound + self.rounding

    def cell(self, e_i: float, e_j: float) -> float:
        """Between any ray inside a cell of four rays (e_i by e_j apart) and the range of the four's values:
        the bilinear interpolant stays within that range and departs from f by at most e_i^2 / 8 sup|f_ii| +
        e_j^2 / 8 sup|f_jj|; without second-derivative bounds, the slope times the distance to the nearest."""
        bound = self._s1_i * e_i / 2 + self._s1_j * e_j / 2
        if self._s2_i is not None:
            bound = min(bound, self._s2_i * e_i * e_i / 8 + self._s2_j * e_j * e_j / 8)
        return bound + self.rounding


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
                    margin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The first sign change of value - iso on each ray in [k_lo, k_hi], found by sampling every h.

    margin(h) bounds the interpolant's departure from the chord between samples h apart: an interval
    without a sign change whose chord comes within the margin of iso is cut in _SUBDIVIDE pieces once.
    Returns (found (R,) bool, a, b): a sign change of value - iso between k = a and k = b where found.
    """
    count = len(k_lo)
    found = np.zeros(count, dtype=bool)
    a, b = np.zeros(count), np.zeros(count)
    index = np.arange(count)
    position = k_lo.astype(np.float64).copy()
    active = position < k_hi
    if not active.any():
        return found, a, b
    value = np.full(count, np.nan)
    value[active] = evaluator.evaluate(rays.points(index[active], position[active]), [None])[0] - iso
    while active.any():
        live = index[active]
        steps = position[live, None] + h * np.arange(1, _PER_ROUND + 1)[None, :]
        ends = np.minimum(steps, k_hi[live, None])
        samples = evaluator.evaluate(rays.points(np.repeat(live, _PER_ROUND), ends.ravel()),
                                     [None])[0].reshape(ends.shape) - iso
        chain = np.concatenate([value[live, None], samples], axis=1)
        starts = np.concatenate([position[live, None], ends[:, :-1]], axis=1)
        lengths = ends - starts
        real = lengths > 0
        change = real & ((chain[:, :-1] <= 0) != (chain[:, 1:] <= 0))
        chord_lo, chord_hi = np.minimum(chain[:, :-1], chain[:, 1:]), np.maximum(chain[:, :-1], chain[:, 1:])
        near = real & ~change & (chord_lo - margin(lengths) <= 0) & (chord_hi + margin(lengths) >= 0)
        flagged = change | near
        first = np.where(flagged.any(axis=1), np.argmax(flagged, axis=1), -1)
        # rays with a near interval first: look inside it
        rows = np.flatnonzero((first >= 0) & ~change[np.arange(len(live)), np.maximum(first, 0)])
        if len(rows):
            f = first[rows]
            has, sub_a, sub_b = _inside(evaluator, rays, iso, live[rows], starts[rows, f], starts[rows, f] + lengths[rows, f],
                                        chain[rows, f], chain[rows, f + 1], margin, _DEPTH)
            hit = rows[has]
            found[live[hit]] = True
            a[live[hit]], b[live[hit]] = sub_a[has], sub_b[has]
            # rays whose near interval held no crossing go on after it
            miss = rows[~has]
            position[live[miss]] = starts[miss, first[miss]] + lengths[miss, first[miss]]
            value[live[miss]] = chain[miss, first[miss] + 1]
        changed = np.flatnonzero((first >= 0) & ~np.isin(np.arange(len(live)), rows))
        f = first[changed]
        found[live[changed]] = True
        a[live[changed]], b[live[changed]] = starts[changed, f], starts[changed, f] + lengths[changed, f]
        plain = np.flatnonzero(first < 0)
        position[live[plain]] = ends[plain, -1]
        value[live[plain]] = chain[plain, -1]
        active[live] = ~found[live] & (position[live] < k_hi[live] - 1e-12)
    return found, a, b


def _inside(evaluator, rays: Rays, iso: float, ray: np.ndarray, a, b, va, vb, margin, depth: int):
    """The first sign change inside each interval [a, b] (none at its ends, but its margin admits one):
    cut in _SUBDIVIDE pieces, each piece with a sign change or a margin that still admits one looked into in
    order, `depth` levels down. Returns (found, a', b')."""
    count = len(ray)
    found, out_a, out_b = np.zeros(count, dtype=bool), np.zeros(count), np.zeros(count)
    if count == 0 or depth == 0:
        return found, out_a, out_b
    cuts = a[:, None] + (b - a)[:, None] * (np.arange(_SUBDIVIDE + 1) / _SUBDIVIDE)[None, :]
    inner = evaluator.evaluate(rays.points(np.repeat(ray, _SUBDIVIDE - 1), cuts[:, 1:-1].ravel()),
                               [None])[0].reshape(count, _SUBDIVIDE - 1) - iso
    v = np.concatenate([va[:, None], inner, vb[:, None]], axis=1)
    change = (v[:, :-1] <= 0) != (v[:, 1:] <= 0)
    lo, hi = np.minimum(v[:, :-1], v[:, 1:]), np.maximum(v[:, :-1], v[:, 1:])
    wide = margin((b - a) / _SUBDIVIDE)[:, None]
    near = ~change & (lo - wide <= 0) & (hi + wide >= 0)
    sub_a, sub_b = cuts[:, :-1].copy(), cuts[:, 1:].copy()
    ri, rj = np.nonzero(near)
    deeper, da, db = _inside(evaluator, rays, iso, ray[ri], cuts[ri, rj], cuts[ri, rj + 1], v[ri, rj], v[ri, rj + 1],
                             margin, depth - 1)
    holds = change.copy()
    holds[ri[deeper], rj[deeper]] = True
    sub_a[ri[deeper], rj[deeper]], sub_b[ri[deeper], rj[deeper]] = da[deeper], db[deeper]
    found = holds.any(axis=1)
    j = np.argmax(holds, axis=1)
    out_a, out_b = sub_a[np.arange(count), j], sub_b[np.arange(count), j]
    return found, out_a, out_b


def newton(evaluator, rays: Rays, iso: float, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """k in [a, b] where value - iso = 0 on each ray (a sign change in between): Newton steps on the value and
    its derivative along the ray, kept inside the shrinking bracket, bisection where a step leaves it."""
    direction = rays.forward
    count = len(a)
    lo, hi = a.astype(np.float64).copy(), b.astype(np.float64).copy()
    v_lo = evaluator.evaluate(rays.points(np.arange(count), lo), [None])[0] - iso
    k = (lo + hi) / 2
    active = np.ones(count, dtype=bool)
    rising = v_lo <= 0  # value - iso goes from <= 0 at lo to > 0 at hi
    for _ in range(_NEWTON_STEPS):
        live = np.flatnonzero(active)
        if not len(live):
            break
        value, slope = evaluator.evaluate(rays.points(live, k[live]), [None, direction])
        value -= iso
        below = (value <= 0) == rising[live]
        lo[live] = np.where(below, k[live], lo[live])
        hi[live] = np.where(below, hi[live], k[live])
        with np.errstate(divide="ignore", invalid="ignore"):
            step = k[live] - value / slope
        inside = np.isfinite(step) & (step > lo[live]) & (step < hi[live])
        new = np.where(inside, step, (lo[live] + hi[live]) / 2)
        done = (np.abs(new - k[live]) < _K_TOLERANCE) | (value == 0) | (hi[live] - lo[live] < _K_TOLERANCE)
        k[live] = np.where(value == 0, k[live], new)
        active[live] = ~done
    return k


def iso_channels(evaluator, rays: Rays, iso: float, candidate: np.ndarray, k_lo: np.ndarray, k_hi: np.ndarray,
                 h: float, margin, spacing_xyz) -> np.ndarray:
    """(5, R) coverage (0/1), k of the hit and world gradient (x, y, z) there of the candidate rays; k_lo,
    k_hi, h in s (k = rays.sign s)."""
    count = len(k_lo)
    channels = np.zeros((5, count))
    rays_index = np.flatnonzero(candidate)
    sub = rays.subset(rays_index)
    found, a, b = first_crossings(evaluator, sub, iso, k_lo[rays_index], k_hi[rays_index], h, margin)
    hits = np.flatnonzero(found)
    if len(hits):
        hit_rays = sub.subset(hits)
        s = newton(evaluator, hit_rays, iso, a[hits], b[hits])
        gradient_zyx = evaluator.evaluate(hit_rays.points(np.arange(len(hits)), s), [0, 1, 2])
        target = rays_index[hits]
        channels[0, target] = 1
        channels[1, target] = rays.sign * s
        for axis in range(3):  # (x, y, z) world: index derivative per voxel over the spacing
            channels[2 + axis, target] = gradient_zyx[2 - axis] / spacing_xyz[axis]
    return channels
