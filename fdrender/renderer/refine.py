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

# The exact march samples each ray's runs this many times in its first round, _PER_ROUND * _GROWTH in its
# second, and all that is left in its third (one transform per round: the few rays that get that far are
# cheaper sampled whole than in more transforms, each of which pays for an FFT of the spectrum).
_PER_ROUND = 3
_GROWTH = 2
_MOST_POINTS = 4_000_000  # per round: its (rays, samples) arrays stay ~100 MB
# An interval whose margin admits a crossing without a sign change is cut in this many pieces, and so on
# _DEPTH levels down (the margin shrinks with the square of the length): a grazing dip is found unless it is
# shallower than margin / 4^(2 _DEPTH) (or the rounding), a tangency. Four pieces cost 3 samples a level
# against 8's 7, and the levels take one transform each for all rays.
_SUBDIVIDE = 4
_DEPTH = 4
# Second differences of samples h apart stand for h^2 |f''| to within a factor 0.57 for any single frequency
# below the band limit at h <= half a voxel (the sampled peak of 4 sin^2(wh/2) cos(wh/2) against (wh)^2,
# wh <= pi/2); margins take them SAFETY times, which covers that twice over (modes/iso.py's bracket too).
SAFETY = 4.0
# Newton steps on value and slope (one transform each, for the rays still unsettled). A ray has settled when
# its step is below _POLISH (k units; a k unit is at most a few voxels of path): that step lands within
# ~1e-6 (quadratic convergence). Brackets not settled by then are cut in _SECTIONS pieces a round, at most
# _SECTION_ROUNDS rounds, down to _POLISH / 10 (16^3: a half-voxel bracket to ~1e-4 k).
_NEWTON_STEPS = 2
_POLISH = 1e-3
_SECTIONS = 16
_SECTION_ROUNDS = 3
# The last step, from the value and the full gradient, is taken again where it moved the hit by more than
# _NORMAL_TOLERANCE (k units), so that the normal is the gradient at the hit (a few rays in a thousand, grazing
# ones); measured on blobs: normals within 2e-5 degrees, hits within 2e-7 voxel.
_FINAL_STEPS = 3
_NORMAL_TOLERANCE = 1e-5


class FourierSeries:
    """The band-limited interpolant of a spectrum.Spectrum at arbitrary (z, y, x) preprocessed indices.

    The half spectrum along x is kept (a real signal: the value is Re of the sum over kx >= 0, interior kx
    counted twice), shifted to centred modes for the transform; z and y hold every frequency, an even n's
    Nyquist bin twice at half weight, so the transform's modes run -n/2 .. n/2.
    """

    def __init__(self, spec, precision: str):
        from fdrender.backend import nufft  # noqa: PLC0415 - finufft loads with the first iso frame

        self._nufft, self.precision = nufft, precision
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
        self._kept = None  # KeptGrid once made; False where it would not fit (finufft then)
        self._sup = None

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
        """Each requested set (see _set) at the (M, 3) points, real: from the kept fine grid (KeptGrid) where it
        fits KEPT_GRID_BYTES, else by finufft's transform (which pays for an FFT of its own grid every call)."""
        if len(points) == 0:
            return [np.zeros(0) for _ in sets]
        kept = self.kept_grid()
        if kept is not None:
            return kept.evaluate(points, sets)
        if self._series is None:
            self._series = self._nufft.Series(self.modes, self.precision)
        x = 2 * np.pi * points / self.periods
        phase = np.exp(1j * self._shift_x * x[:, 2])
        return [np.real(v * phase) for v in self._series.evaluate(x, [self._set(which) for which in sets])]

    def kept_grid(self) -> KeptGrid | None:
        """The series' KeptGrid, made on first use; None where it would exceed KEPT_GRID_BYTES."""
        if self._kept is None:
            self._kept = KeptGrid(self) if KeptGrid.fits(self.periods, self.precision) else False
        return self._kept or None

    @property
    def eps(self) -> float:
        """A bound on the evaluations' error relative to sup(): the kept grid's own (KeptGrid.error) where it
        holds the series, else finufft's tolerance. The refinement's margins count it."""
        kept = self.kept_grid()
        return kept.error / self.sup() if kept is not None else self._nufft.EPS[self.precision]

    def sup(self) -> float:
        """The coefficients' l1 norm, a bound on the series' magnitude (a frame's bracket and refinement ask)."""
        if self._sup is None:
            self._sup = float(np.sum(np.abs(self.coefficients)))
        return self._sup


# The kept grid (KeptGrid) where it holds at most this much: 157 MB for a 128^3 volume (padded 135^3)
KEPT_GRID_BYTES = 1 << 30
# Per precision, the kernel's width (grid points per axis) and its polynomials' degree. Measured on S3's
# spectrum against finufft at 1e-14, S3's own hit points: width 8, degree 10: values within 3e-9 of the
# series' l1 norm and derivatives within 2e-7 of theirs (width 7: 7.5e-8 and 1.8e-6); width 14, degree
# 17: 7e-15 and 2e-13.
_KERNEL = {"float32": (8, 10), "float64": (14, 17)}
_BETA_PER_WIDTH = 2.30  # the exponential of semicircle kernel's beta / width at upsampling 2 (finufft's)


class KeptGrid:
    """A spectrum's Fourier series (as FourierSeries describes it) at arbitrary points from one fine grid,
    made once: the type-2 non-uniform FFT's two halves, the first kept. The coefficients, divided by the
    kernel's Fourier transform, are inverse-transformed onto a grid twice as fine per axis (the deconvolved
    grid); a point's value is then the sum over the w^3 grid points around it, weighted by the exponential of
    semicircle kernel phi(z) = exp(beta (sqrt(1 - (2 z / w)^2) - 1)), and its gradient the same sums with one
    weight's slope (the derivative of this interpolant, within the widths' stated error of the series').
    finufft makes that grid anew for every call (an FFT of it, 40-240 ms at S3's size), which S3's
    refinement made 35 times a frame; here a call costs its points alone (kernels.series_at_points), on
    threads that split them (each point's sums are its own: the bits do not depend on the split)."""

    def __init__(self, series: FourierSeries):
        from scipy import fft as scipy_fft  # noqa: PLC0415 - loads with the first iso frame

        self.w, degree = _KERNEL[series.precision]
        beta = _BETA_PER_WIDTH * self.w
        padded = tuple(int(n) for n in series.periods)
        self.shape = KeptGrid.grid_shape(padded)
        self.scale = np.array([n / m for n, m in zip(self.shape, padded, strict=True)])  # grid points per index
        n0, n1, n2 = self.shape
        # the series' own modes (FourierSeries: z and y centred, an even n's Nyquist bin at both ends, halved; x
        # the half from 0, interior modes counted twice), each divided by the kernel's transform there. The fine
        # grid's real inverse counts its interior x bins twice itself, so x's interior modes and an even nx's
        # Nyquist bin (which the series counts once) are halved.
        kz = np.arange(series.modes[0]) - padded[0] // 2
        ky = np.arange(series.modes[1]) - padded[1] // 2
        kx = np.arange(series.modes[2])
        divide = [_kernel_transform(k / n, self.w, beta) for k, n in ((kz, n0), (ky, n1), (kx, n2))]
        divide[2] = np.where(kx == 0, 1.0, 0.5) / divide[2]
        block = series.coefficients * ((1 / divide[0])[:, None, None] * (1 / divide[1])[None, :, None]
                                       * divide[2][None, None, :])
        fine = np.zeros((n0, n1, n2 // 2 + 1), dtype=np.complex128)
        fine[np.ix_(kz % n0, ky % n1, kx)] = block
        del block
        grid = scipy_fft.irfftn(fine, s=self.shape, workers=-1)
        del fine  # at most two grids' worth at a time
        grid *= n0 * n1 * n2
        # the last axis's first w points again after its period: every point's runs along it are contiguous
        self.grid = np.empty((n0, n1, n2 + self.w))
        self.grid[:, :, :n2] = grid
        self.grid[:, :, n2:] = grid[:, :, :self.w]
        self.taps = _tap_polynomials(self.w, beta, degree)
        # a bound on |this grid's value - the series'| anywhere: the kernel and its transform are separable, so a
        # mode's relative error is at most the product of its axes' (1 + e) less 1; times |c_k|, summed (on S3's
        # spectrum 1.5e-7 of the l1 norm, on white noise 2.7e-7, where the values measure within 6e-9 of
        # finufft's); and the sums' float64 rounding, 3 w steps deep, over at most (sum |weights|)^3 max |grid|
        axis = [_axis_error(k / n, self.w, beta, self.taps) for k, n in ((kz, n0), (ky, n1), (kx, n2))]
        factor = (1 + axis[0])[:, None, None] * (1 + axis[1])[None, :, None] * (1 + axis[2])[None, None, :] - 1
        weights = max(float(np.sum(np.abs(np.polynomial.polynomial.polyval(2 * f - 1, self.taps[::-1]))))
                      for f in np.linspace(0.0, 1.0, 257))
        self.error = float(np.sum(np.abs(series.coefficients) * factor)) \
            + 3 * self.w * 2.0**-53 * weights**3 * max(float(self.grid.max()), -float(self.grid.min()))

    @staticmethod
    def grid_shape(padded) -> tuple[int, int, int]:
        from fdrender.backend import fft  # noqa: PLC0415

        return tuple(int(fft.next_fast_length(2 * m)) for m in padded)

    @staticmethod
    def fits(padded, precision: str) -> bool:
        """At most KEPT_GRID_BYTES, and at least the kernel's width along the axes whose indices
        kernels._series_sums wraps by one comparison."""
        n0, n1, n2 = KeptGrid.grid_shape(tuple(int(n) for n in padded))
        w = _KERNEL[precision][0]
        return 8 * n0 * n1 * (n2 + w) <= KEPT_GRID_BYTES and min(n0, n1) >= w

    def evaluate(self, points: np.ndarray, sets) -> list[np.ndarray]:
        """As FourierSeries.evaluate."""
        from fdrender.backend import nufft  # noqa: PLC0415
        from fdrender.renderer import modes  # noqa: PLC0415

        kernels = modes.compiled_kernels()
        at = np.ascontiguousarray(np.asarray(points, dtype=np.float64) * self.scale)
        count = len(at)
        with_gradient = any(which is not None for which in sets)
        value = np.empty(count)
        gradient = np.empty((3, count)) if with_gradient else np.empty((3, 0))
        threads = max(1, min(nufft.threads(), count // 2048))

        def part(a: int, b: int) -> None:
            kernels.series_at_points(self.grid, self.shape[2], at[a:b], self.w, self.taps, self.scale, value[a:b],
                                     gradient[:, a:b], with_gradient)

        on_threads(part, np.linspace(0, count, threads + 1).astype(np.int64), threads)
        return _chosen(sets, value, gradient)


def _chosen(sets, value: np.ndarray, gradient) -> list[np.ndarray]:
    """The requested sets (FourierSeries._set's None, axis, direction) from a value and its gradient (z, y, x)."""
    out = []
    for which in sets:
        if which is None:
            out.append(value)
        elif isinstance(which, int):
            out.append(gradient[which])
        else:
            out.append(sum(d * g for d, g in zip(which, gradient, strict=True)))
    return out


def _kernel_transform(cycles: np.ndarray, w: int, beta: float, nodes: int = 200) -> np.ndarray:
    """int phi(z) cos(2 pi cycles z) dz over |z| < w / 2 (z in grid points; Gauss-Legendre, phi is smooth)."""
    x, weights = np.polynomial.legendre.leggauss(nodes)
    z = x * w / 2
    return np.cos(2 * np.pi * np.outer(cycles, z)) @ (_kernel(z, w, beta) * weights * w / 2)


def _kernel(z: np.ndarray, w: int, beta: float) -> np.ndarray:
    t = 1 - (2 * z / w) ** 2
    return np.where(t > 0, np.exp(beta * (np.sqrt(np.maximum(t, 0.0)) - 1)), 0.0)


def _axis_error(cycles: np.ndarray, w: int, beta: float, taps: np.ndarray, offsets: int = 257) -> np.ndarray:
    """Per frequency (cycles per fine-grid point), the largest relative error of one axis's interpolant (the w
    taps' polynomial weights times the mode at the taps, over the kernel's transform there, against the mode)
    over `offsets` positions of the point between two grid points, where it varies smoothly, times 1.05."""
    worst, transform = np.zeros(len(cycles)), _kernel_transform(cycles, w, beta)
    for f in np.linspace(0.0, 1.0, offsets):
        weights = np.polynomial.polynomial.polyval(2 * f - 1, taps[::-1])  # each tap's polynomial at t
        at = np.arange(w) - (w / 2 - 1 + f)  # the taps less the point, in grid points
        interpolated = np.exp(2j * np.pi * np.outer(cycles, at)) @ weights / transform
        worst = np.maximum(worst, np.abs(interpolated - 1))
    return 1.05 * worst


def _tap_polynomials(w: int, beta: float, degree: int) -> np.ndarray:
    """(degree + 1, w) coefficients of phi at tap a in t = 2 f - 1 (f in [0, 1): the point's offset past the grid
    point w/2 - 1 after the first tap), fitted at Chebyshev points: row m the taps' coefficients of t^(degree - m),
    so that each of Horner's steps reads one contiguous row for all taps."""
    t = np.cos(np.pi * (np.arange(4 * degree) + 0.5) / (4 * degree))
    f = (t + 1) / 2
    taps = np.empty((w, degree + 1))
    for a in range(w):
        fit = np.polynomial.chebyshev.Chebyshev.fit(t, _kernel(f + w / 2 - 1 - a, w, beta), degree, domain=[-1, 1])
        taps[a] = fit.convert(kind=np.polynomial.Polynomial).coef[::-1]
    return np.ascontiguousarray(taps.T)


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
        return _chosen(sets, value, gradient)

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
        for tz, wz, dz in zip(taps[0], weights[0], slopes[0], strict=True):
            for ty, wy, dy in zip(taps[1], weights[1], slopes[1], strict=True):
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


class Rays:
    """Rays point(k) = origin + (k - origin_k) step in original (x, y, z) indices, k = sign s: s grows along
    the ray (front to back); evaluated at preprocessed (z, y, x) indices. step (3,) is every ray's, or (R, 3)
    one per ray (a perspective view's rays diverge from the eye)."""

    def __init__(self, origins: np.ndarray, step: np.ndarray, k_axis: int, offset_zyx, sign: int = 1):
        self.origins, self.step, self.k_axis, self.sign = origins, step, k_axis, sign
        self.offset = np.asarray(offset_zyx, dtype=np.float64)

    def subset(self, rays: np.ndarray) -> Rays:
        return Rays(self.origins[rays], self.step[rays] if np.ndim(self.step) == 2 else self.step, self.k_axis,
                    self.offset, self.sign)

    @property
    def forward(self) -> tuple[float, float, float]:
        """d point / d s in (z, y, x) preprocessed indices (rays sharing one step)."""
        return tuple(float(v) * self.sign for v in self.step[::-1])

    def points(self, rays: np.ndarray, s: np.ndarray) -> np.ndarray:
        """(M, 3) preprocessed (z, y, x) indices of rays[m] at s[m], C-contiguous (made a column at a time:
        a third fewer passes over the points than whole-array expressions, the same sums)."""
        o = self.origins[rays]
        along = self.sign * s - o[:, self.k_axis]
        step = self.step[rays] if np.ndim(self.step) == 2 else self.step
        out = np.empty((len(along), 3))
        for axis in range(3):  # out's (z, y, x) from the rays' (x, y, z)
            column = out[:, axis]
            np.multiply(along, step[..., 2 - axis], out=column)
            column += o[:, 2 - axis]
            column += self.offset[axis]
        return out

    def value_and_slope(self, evaluator, rays: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The value and its derivative along s of rays[m] at s[m]: one directional set where the rays share
        their step, else the gradient's three along each ray's own."""
        if np.ndim(self.step) != 2:
            return tuple(evaluator.evaluate(self.points(rays, s), [None, self.forward]))
        value, *gradient = evaluator.evaluate(self.points(rays, s), [None, 0, 1, 2])
        return value, self.along(rays, np.stack(gradient))

    def along(self, rays: np.ndarray, gradient_zyx: np.ndarray) -> np.ndarray:
        """d value / d s of rays[m] from its gradient (3, M) in (z, y, x)."""
        if np.ndim(self.step) != 2:
            return np.asarray(self.forward) @ gradient_zyx
        return np.sum(self.sign * self.step[rays][:, ::-1].T * gradient_zyx, axis=0)


def first_crossings(evaluator, rays: Rays, iso: float, k_lo: np.ndarray, k_hi: np.ndarray, h: float,
                    bend: np.ndarray | None = None, rounding: float = 0.0):
    """The first sign change of value - iso on each ray in [k_lo, k_hi], found by sampling every h.

    k_lo, k_hi: (R,), or (R, M) for M runs per ray, searched in order (NaN: no such run). bend (R,) bounds
    each ray's |d2 value / dk2| (None: no bound, sign changes only): an interval without a sign change whose
    chord comes within bend h^2 / 8 + rounding of iso, next to which the samples' differences turn (an
    extremum), may hide a dip through it and is cut in _SUBDIVIDE pieces, _DEPTH levels down (_resolve).
    Rays are sampled in three rounds at most (_PER_ROUND), so that a frame takes a few transforms of many
    points (each transform pays for an FFT of the whole spectrum). Returns (found (R,) bool, a, b, value at
    a, value at b, at a - h, at b + h), value meaning value - iso: a sign change between k = a and k = b
    where found (the last two NaN where they were not sampled h apart).
    """
    k_lo, k_hi = np.atleast_2d(np.asarray(k_lo, dtype=np.float64).T).T, np.atleast_2d(np.asarray(k_hi).T).T
    count, run_total = k_lo.shape
    found = np.zeros(count, dtype=bool)
    a, b, va, vb = np.zeros(count), np.zeros(count), np.zeros(count), np.zeros(count)
    vp, vn = np.full(count, np.nan), np.full(count, np.nan)
    index = np.arange(count)
    margin_on = bend is not None
    bend = np.zeros(count) if bend is None else np.asarray(bend, dtype=np.float64)
    run = np.zeros(count, dtype=np.int64)
    usable = k_lo < k_hi  # NaN: False
    _to_usable(run, index, usable)  # each ray's first usable run
    active = run < run_total
    safe_run = np.minimum(run, run_total - 1)
    position, end = k_lo[index, safe_run].copy(), k_hi[index, safe_run].copy()
    value, before = np.full(count, np.nan), np.full(count, np.nan)  # before: the sample before `value`'s
    chunk, round_count = _PER_ROUND, 0
    longest = int(np.ceil(np.nanmax(np.where(usable, k_hi - k_lo, 0.0), initial=0.0) / h)) + 1
    while active.any():
        live = index[active]
        round_count += 1
        if round_count >= 3:  # the last round: every sample left in the ray's run, within _MOST_POINTS
            chunk = max(chunk, min(int(np.ceil(np.max(end[live] - position[live]) / h)) + 1,
                                   _MOST_POINTS // len(live)))
        steps = position[live, None] + h * np.arange(1, chunk + 1)[None, :]
        ends = np.minimum(steps, end[live, None])
        starts = np.concatenate([position[live, None], ends[:, :-1]], axis=1)
        lengths = ends - starts
        real = lengths > 0  # a prefix of each row: only the samples inside a ray's run are taken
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
            near = real & ~change & turns & _near(chain[:, :-1], chain[:, 1:], lengths, local, rounding)
            ray_bend = np.max(np.where(near, local, 0.0), axis=1, initial=0.0)
        else:
            near, ray_bend = np.zeros_like(real), bend[live]
        has, ra, rb, rva, rvb = _resolve(evaluator, rays, iso, live, starts, ends, chain, change, near,
                                         ray_bend, rounding)
        hit = live[has]
        found[hit] = True
        a[hit], b[hit], va[hit], vb[hit] = ra[has], rb[has], rva[has], rvb[has]
        # a bracket that is one of the round's own intervals, with equally spaced samples on both sides:
        # their values too, for the cubic that starts Newton
        rows_hit = np.flatnonzero(has)
        at = (starts[rows_hit] == ra[rows_hit, None]) & (ends[rows_hit] == rb[rows_hit, None])
        col = np.argmax(at, axis=1)
        step_h = np.abs(lengths - h) <= 1e-9 * h
        in_round = at.any(axis=1) & step_h[rows_hit, col]
        left = np.flatnonzero(in_round & (col >= 1))
        left = left[step_h[rows_hit[left], col[left] - 1]]
        vp[hit[left]] = chain[rows_hit[left], col[left] - 1]
        right = np.flatnonzero(in_round & (col + 1 < chunk))
        right = right[step_h[rows_hit[right], col[right] + 1] & real[rows_hit[right], col[right] + 1]]
        vn[hit[right]] = chain[rows_hit[right], col[right] + 2]
        taken = np.maximum(real.sum(axis=1), 1)
        position[live] = ends[np.arange(len(live)), taken - 1]
        before[live] = chain[np.arange(len(live)), taken - 1]
        value[live] = chain[np.arange(len(live)), taken]
        # rays at the end of a run go on at their next usable one
        over = live[~has & (position[live] >= end[live] - 1e-12)]
        run[over] += 1
        _to_usable(run, over, usable)
        again = over[run[over] < run_total]
        position[again], end[again] = k_lo[again, run[again]], k_hi[again, run[again]]
        value[again], before[again] = np.nan, np.nan
        active[live] = ~has & (run[live] < run_total)
        chunk = min(chunk * _GROWTH, longest) if round_count < 2 else chunk
    return found, a, b, va, vb, vp, vn


def _to_usable(run: np.ndarray, rays: np.ndarray, usable: np.ndarray) -> None:
    """Move each of `rays` on from its run to its first usable one from there (run_total: none left)."""
    run_total = usable.shape[1]
    while True:
        skip = rays[(run[rays] < run_total) & ~usable[rays, np.minimum(run[rays], run_total - 1)]]
        if not len(skip):
            return
        run[skip] += 1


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


def _cubic_root(v0, v1, v2, v3) -> np.ndarray:
    """u in [0, 1] where the cubic through (-1, v0), (0, v1), (1, v2), (2, v3) crosses zero (v1, v2 of opposite
    signs; the parabola through the three known where v0 or v3 is NaN, the chord's root where both are):
    Newton steps on the polynomial, kept in [0, 1]."""
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.clip(np.nan_to_num(v1 / (v1 - v2), nan=0.5), 0.0, 1.0)
    c1 = -v0 / 3 - v1 / 2 + v2 - v3 / 6
    c2 = v0 / 2 - v1 + v2 / 2
    c3 = -v0 / 6 + v1 / 2 - v2 / 2 + v3 / 6
    after = np.isnan(v0) & np.isfinite(v3)  # through 0, 1, 2
    c1 = np.where(after, (-3 * v1 + 4 * v2 - v3) / 2, c1)
    c2 = np.where(after, (v1 - 2 * v2 + v3) / 2, c2)
    before = np.isfinite(v0) & np.isnan(v3)  # through -1, 0, 1
    c1 = np.where(before, (v2 - v0) / 2, c1)
    c2 = np.where(before, (v0 - 2 * v1 + v2) / 2, c2)
    c3 = np.where(after | before, 0.0, c3)
    cubic = np.isfinite(c1 + c2 + c3)
    for _ in range(4):
        value = v1 + u * (c1 + u * (c2 + u * c3))
        slope = c1 + u * (2 * c2 + 3 * u * c3)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = u - value / slope
        u = np.where(cubic & np.isfinite(step), np.clip(step, 0.0, 1.0), u)
    return u


def newton(evaluator, rays: Rays, iso: float, a: np.ndarray, b: np.ndarray, va: np.ndarray, vb: np.ndarray,
           v_before=None, v_after=None):
    """(k, gradient (3, M) in (z, y, x)) where value - iso = 0 on each ray, between a and b (values va and vb
    there, of opposite signs).

    From the root of the cubic through the samples around the bracket (v_before at a - (b - a), v_after at
    b + (b - a); the chord's where they are NaN or not given), one Newton step on the value and its
    derivative along the ray, and a second for the rays whose step was not below _POLISH or left the
    bracket (bisection then). Rays still unsettled have their bracket cut in _SECTIONS at once (one
    transform for all of them a round, where Newton's stragglers would take a transform each step) until
    it is below _POLISH / 10, and start from its chord's root. Then one step more for every ray, from the
    value and the full gradient, which is the normal's (again where the step moved the hit:
    _NORMAL_TOLERANCE).
    """
    count = len(a)
    lo, hi = a.astype(np.float64).copy(), b.astype(np.float64).copy()
    v_lo, v_hi = va.astype(np.float64).copy(), vb.astype(np.float64).copy()
    nan = np.full(count, np.nan)
    u = _cubic_root(nan if v_before is None else v_before, va, vb, nan if v_after is None else v_after)
    k = np.where(np.isfinite(va + vb), a + (b - a) * u, (lo + hi) / 2)
    rising = va <= 0  # value - iso goes from <= 0 at lo to > 0 at hi
    settled = np.zeros(count, dtype=bool)
    for _ in range(_NEWTON_STEPS):
        live = np.flatnonzero(~settled)
        if not len(live):
            break
        value, slope = rays.value_and_slope(evaluator, live, k[live])
        value -= iso
        below = (value <= 0) == rising[live]
        lo[live], v_lo[live] = np.where(below, k[live], lo[live]), np.where(below, value, v_lo[live])
        hi[live], v_hi[live] = np.where(below, hi[live], k[live]), np.where(below, v_hi[live], value)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = k[live] - value / slope
        inside = np.isfinite(step) & (step > lo[live]) & (step < hi[live])
        settled[live] = (inside & (np.abs(step - k[live]) < _POLISH)) | (value == 0)
        k[live] = np.where(value == 0, k[live], np.where(inside, step, (lo[live] + hi[live]) / 2))
    for _ in range(_SECTION_ROUNDS):
        left = np.flatnonzero(~settled & (hi - lo >= _POLISH / 10))
        if not len(left):
            break
        cuts = lo[left, None] + (hi - lo)[left, None] * (np.arange(1, _SECTIONS) / _SECTIONS)[None, :]
        inner = evaluator.evaluate(rays.points(np.repeat(left, _SECTIONS - 1), cuts.ravel()),
                                   [None])[0].reshape(cuts.shape) - iso
        ends = np.concatenate([lo[left, None], cuts, hi[left, None]], axis=1)
        values = np.concatenate([v_lo[left, None], inner, v_hi[left, None]], axis=1)
        piece = np.argmax((values[:, :-1] <= 0) != (values[:, 1:] <= 0), axis=1)
        pick = np.arange(len(left))
        lo[left], hi[left] = ends[pick, piece], ends[pick, piece + 1]
        v_lo[left], v_hi[left] = values[pick, piece], values[pick, piece + 1]
    unsettled = ~settled
    with np.errstate(divide="ignore", invalid="ignore"):
        chord = lo + (hi - lo) * v_lo / (v_lo - v_hi)
    k = np.where(unsettled, np.where(np.isfinite(chord), np.clip(chord, lo, hi), (lo + hi) / 2), k)
    gradient = np.zeros((3, count))
    pending = np.arange(count)
    for _ in range(_FINAL_STEPS):
        value, *at = evaluator.evaluate(rays.points(pending, k[pending]), [None, 0, 1, 2])
        gradient[:, pending] = np.stack(at)
        slope = rays.along(pending, gradient[:, pending])
        with np.errstate(divide="ignore", invalid="ignore"):
            step = k[pending] - (value - iso) / slope
        step = np.where(np.isfinite(step) & (step >= lo[pending]) & (step <= hi[pending]), step, k[pending])
        moved = np.abs(step - k[pending]) > _NORMAL_TOLERANCE
        k[pending] = step
        pending = pending[moved]  # its gradient was taken too far from the hit: again, at the hit
        if not len(pending):
            break
    return k, gradient


def iso_channels(evaluator, rays: Rays, iso: float, k_lo: np.ndarray, k_hi: np.ndarray, h: float,
                 bend: np.ndarray, rounding: float, spacing_xyz) -> np.ndarray:
    """(5, R) coverage (0/1), k of the hit and world gradient (x, y, z) there; k_lo, k_hi (R, M) the runs
    to search, h, bend and rounding as first_crossings takes them, all in s (k = rays.sign s). On a kept grid
    each ray is solved alone (_iso_channels_per_ray), else by first_crossings' and newton's passes."""
    kept = evaluator.kept_grid() if isinstance(evaluator, FourierSeries) else None
    if kept is not None:
        return _iso_channels_per_ray(kept, rays, iso, k_lo, k_hi, h, bend, rounding, spacing_xyz)
    rays_index = np.flatnonzero(np.isfinite(k_lo).any(axis=1))
    sub = rays.subset(rays_index)
    found, a, b, va, vb, vp, vn = first_crossings(evaluator, sub, iso, k_lo[rays_index], k_hi[rays_index], h,
                                                  bend[rays_index], rounding)
    hits = np.flatnonzero(found)
    s, gradient_zyx = np.zeros(0), np.zeros((3, 0))
    if len(hits):
        s, gradient_zyx = newton(evaluator, sub.subset(hits), iso, a[hits], b[hits], va[hits], vb[hits], vp[hits],
                                 vn[hits])
    return _channels(len(k_lo), rays_index[hits], s, gradient_zyx, rays.sign, spacing_xyz)


def _channels(count: int, hits: np.ndarray, s: np.ndarray, gradient_zyx: np.ndarray, sign: int,
              spacing_xyz) -> np.ndarray:
    """iso_channels' (5, count) from the rays that hit (their indices, s and index gradient (3, hits) in (z, y, x))."""
    channels = np.zeros((5, count))
    channels[0, hits] = 1
    channels[1, hits] = sign * s
    for axis in range(3):  # (x, y, z) world: index derivative per voxel over the spacing
        channels[2 + axis, hits] = gradient_zyx[2 - axis] / spacing_xyz[axis]
    return channels


# Per ray (kernels.iso_rays) a Newton step is cheap (no transform for all rays each), so a ray takes them on the
# full gradient until one moves the hit by at most _NORMAL_TOLERANCE (newton's steps and its final ones in one),
# bisecting where one leaves the bracket; 40 halvings take a half-voxel bracket below the rounding, so the
# chord's root (where a ray is still not settled) is a last resort.
_RAY_NEWTON_STEPS = 40
# Rays per kernel call: enough calls that the threads end together (rays that hit cost more than rays that miss)
_RAYS_PER_CALL = 8192


def _iso_channels_per_ray(kept: KeptGrid, rays: Rays, iso: float, k_lo, k_hi, h: float, bend, rounding: float,
                          spacing_xyz) -> np.ndarray:
    """iso_channels on the kept grid, each ray's march, cuts and Newton steps compiled in order along it
    (kernels.iso_rays: the rules of first_crossings, _resolve and newton, but a ray stops sampling at its
    crossing and takes Newton steps until it settles), the rays split over threads (each ray's result is its
    own: the bits do not depend on the split)."""
    from fdrender.backend import nufft  # noqa: PLC0415
    from fdrender.renderer import modes  # noqa: PLC0415

    kernels = modes.compiled_kernels()
    k_lo = np.ascontiguousarray(np.atleast_2d(np.asarray(k_lo, dtype=np.float64).T).T)
    k_hi = np.ascontiguousarray(np.atleast_2d(np.asarray(k_hi, dtype=np.float64).T).T)
    count = len(k_lo)
    solved = np.zeros((5, count))  # kernels.iso_rays's out: found, s, gradient (z, y, x)
    origins = np.ascontiguousarray(rays.origins, dtype=np.float64)
    steps = np.ascontiguousarray(np.atleast_2d(rays.step), dtype=np.float64)
    bend = np.ascontiguousarray(bend, dtype=np.float64)
    bounds = list(range(0, count, _RAYS_PER_CALL)) + [count]

    def part(first: int, last: int) -> None:
        kernels.iso_rays(kept.grid, kept.shape[2], kept.w, kept.taps, kept.scale, origins, steps, rays.k_axis,
                         float(rays.sign), rays.offset, k_lo, k_hi, float(h), bend, float(rounding), float(iso),
                         SAFETY, _SUBDIVIDE, _DEPTH, _RAY_NEWTON_STEPS, _NORMAL_TOLERANCE,
                         first, last, solved)

    on_threads(part, bounds, nufft.threads())
    # _channels' arrays, made in whole rows: a ray that misses has s and gradient 0 in `solved` (kernels.iso_rays
    # writes them only for a hit), and its s stays +0 whatever the sign
    found = solved[0] > 0
    channels = np.empty((5, count))
    channels[0] = found
    np.multiply(solved[1], rays.sign, out=channels[1], where=found)
    channels[1, ~found] = 0.0
    for axis in range(3):
        np.divide(solved[4 - axis], spacing_xyz[axis], out=channels[2 + axis])
    return channels


def on_threads(part, bounds, threads: int) -> None:
    """part(a, b) for each pair of consecutive bounds, on at most `threads` threads (in line where one will do),
    a part's error raised here. Parts that write disjoint outputs give the bits of calling them in order."""
    import concurrent.futures  # noqa: PLC0415

    pairs = list(zip(bounds[:-1], bounds[1:], strict=True))
    threads = min(threads, len(pairs))
    if threads <= 1:
        for a, b in pairs:
            part(a, b)
        return
    with concurrent.futures.ThreadPoolExecutor(threads) as pool:
        for done in [pool.submit(part, a, b) for a, b in pairs]:
            done.result()
