"""The spatial-domain baselines: their kernels, their twins of the fourier_* operations, and where sinc wins."""

import math
from fractions import Fraction

import numpy as np
import pytest
from scipy import ndimage

from fdrender.io import phantoms
from fdrender.renderer import pipeline, spatial, view
from fdrender.run.prepare import prepare
from fdrender.scene import CameraSpec, RenderSpec, Scene, TFPoint, TransferFunction, VolumeSpec
from fdrender.verify import reference


@pytest.mark.parametrize("filter", spatial.FILTERS)
def test_kernels_reproduce_constants_and_ramps_and_their_derivatives(filter):
    """Every spatial filter's taps sum to 1 and reproduce a ramp (the first moment is t), and its derivative taps sum
    to 0 with slope 1, to 1e-14: the least any interpolation kernel must do."""
    t = np.linspace(0, 0.999, 11)
    offsets, weights = spatial.kernel_taps(filter, t)
    _, slopes = spatial.kernel_taps(filter, t, derivative=True)
    np.testing.assert_allclose(sum(weights), 1, atol=1e-14)
    np.testing.assert_allclose(sum(o * w for o, w in zip(offsets, weights, strict=True)), t, atol=1e-14)
    np.testing.assert_allclose(sum(slopes), 0, atol=1e-14)
    np.testing.assert_allclose(sum(o * w for o, w in zip(offsets, slopes, strict=True)), 1, atol=1e-14)


@pytest.mark.parametrize("filter", ["linear", "catmull-rom", "cubic", "d0c3-4ef"])
def test_interpolating_filters_pass_through_the_samples(filter):
    """The interpolating filters give the samples back exactly (1e-12) at zero shift in the 2-D twin and at sample
    positions along one axis, the cubic B-spline on its prefiltered coefficients."""
    rng = np.random.default_rng(3)
    slices = rng.normal(size=(2, 12, 10))
    coefficients = np.stack([spatial.prefilter(plane, filter) for plane in slices])  # 2-D per slice
    same = spatial.spatial_zoom_shift(coefficients, (12, 10), np.zeros((2, 2)), filter)
    np.testing.assert_allclose(same, slices, atol=1e-12)
    # along one axis only, so the coefficients are prefiltered along that axis only
    along_axis = ndimage.spline_filter1d(slices, 3, axis=1, mode="grid-wrap") if filter == "cubic" else slices
    along = spatial.spatial_resample_axis(along_axis, 1, np.array([3.0, 7.0]), filter)
    np.testing.assert_allclose(np.moveaxis(along, 0, 1), slices[:, [3, 7], :], atol=1e-12)


def _poly_mul(a, b):
    out = [Fraction(0)] * (len(a) + len(b) - 1)
    for i, x in enumerate(a):
        for j, y in enumerate(b):
            out[i + j] += x * y
    return out


def _poly_derivative(a, times=1):
    for _ in range(times):
        a = [e * c for e, c in enumerate(a)][1:] or [Fraction(0)]
    return a


def _poly_at(a, u):
    return sum(c * Fraction(u) ** e for e, c in enumerate(a))


def _compose(a, inner):
    """a(inner(t)) for polynomials as coefficient lists (increasing powers), by Horner's rule."""
    out = [a[-1]]
    for c in reversed(a[:-1]):
        out = _poly_mul(out, inner)
        out[0] += c
    return out


def _poly_add(a, b):
    a, b = a + [Fraction(0)] * (len(b) - len(a)), b + [Fraction(0)] * (len(a) - len(b))
    return [x + y for x, y in zip(a, b, strict=True)]


def test_d0c3_4ef_kernel_meets_its_definition_exactly():
    """Interpolating, C3 (and not C4), reproducing cubics (and not quartics): checked in rationals on the
    pieces themselves, so nothing here is a rounding tolerance."""
    pieces = [list(piece) for piece in spatial.D0C3_4EF_PIECES]  # |x| = p + u, u in [0, 1]
    assert len(pieces) == 3 and all(len(piece) == 7 for piece in pieces)  # support [-3, 3], degree 6
    # D0, interpolating: w(0) = 1, w(1) = w(2) = 0 from both sides, and w(3) = 0 where it meets zero
    assert _poly_at(pieces[0], 0) == 1
    assert [_poly_at(pieces[p], 1) for p in range(3)] == [0, 0, 0]
    assert [_poly_at(pieces[p], 0) for p in (1, 2)] == [0, 0]
    # C3: derivatives 1..3 agree across x = 1, 2, vanish at 3; the odd ones vanish at 0 (w is even, so
    # the even ones match there by symmetry)
    for r in (1, 2, 3):
        ends = [_poly_at(_poly_derivative(piece, r), 1) for piece in pieces]
        starts = [_poly_at(_poly_derivative(piece, r), 0) for piece in pieces[1:]] + [0]
        assert ends == starts, r
    assert [_poly_at(_poly_derivative(pieces[0], r), 0) for r in (1, 3)] == [0, 0]
    # ... and no more: the fourth derivative jumps at 0 (its third derivative is odd there) or elsewhere
    fourth = [(_poly_at(_poly_derivative(p, 4), 1), _poly_at(_poly_derivative(q, 4), 0))
              for p, q in zip(pieces, pieces[1:] + [[Fraction(0)]], strict=True)]
    assert any(end != start for end, start in fourth)
    # 4EF: for t in [0, 1], sum_k w(t - k) (t - k)^m is identically delta_m0 in t for m = 0..3, not for m = 4
    t, one_minus_t = [Fraction(0), Fraction(1)], [Fraction(1), Fraction(-1)]
    moments = []
    for m in range(5):
        total = [Fraction(0)]
        for k in range(-2, 4):
            weight = _compose(pieces[-k], t) if k <= 0 else _compose(pieces[k - 1], one_minus_t)
            term = _poly_mul(weight, _compose([Fraction(0)] * m + [Fraction(1)], [Fraction(-k), Fraction(1)]))
            total = _poly_add(total, term)
        moments.append(total)
    for m in range(4):
        assert moments[m][0] == (m == 0) and not any(moments[m][1:]), m
    # what is left: x^4 sampled and interpolated comes back off by sum_k w(t - k) (t - k)^4, which is
    # -7/2 t^2 (1 - t)^2 (1 + 2t - 2t^2): zero at the samples, -21/64 half-way
    leading = [Fraction(0), Fraction(0), Fraction(-7, 2), Fraction(0), Fraction(35, 2), Fraction(-21), Fraction(7)]
    assert moments[4][:7] == leading and not any(moments[4][7:])
    assert _poly_at(moments[4], Fraction(1, 2)) == Fraction(-21, 64)


def _definition_system(radius, degree):
    """The D0 C3 4EF conditions on a symmetric kernel of integer pieces p = 0 .. radius - 1 of `degree`
    (w(p + u) = sum_e c[p, e] u^e): linear in the radius * (degree + 1) coefficients, as (A, b)."""
    n = degree + 1
    rows, rhs = [], []

    def at(piece, u, r):  # the r-th derivative of a piece at u, as a row over the unknowns
        row = np.zeros(radius * n)
        if piece < radius:
            for e in range(r, n):
                row[piece * n + e] = math.perm(e, r) * u ** (e - r)
        return row

    rows += [at(0, 0, 0)] + [at(p, 1, 0) for p in range(radius)] + [at(p, 0, 0) for p in range(1, radius)]
    rhs += [1] + [0] * (2 * radius - 1)  # interpolating, and meeting 0 at the support's end
    rows += [at(0, 0, 1), at(0, 0, 3)] + [at(p, 1, r) - at(p + 1, 0, r) for r in (1, 2, 3) for p in range(radius)]
    rhs += [0] * (2 + 3 * radius)  # C3 at 0 (odd derivatives vanish), at 1 .. radius - 1 and at the end
    polynomial = np.polynomial.Polynomial
    for m in range(4):  # 4EF: each power of t in sum_k w(t - k) (t - k)^m, for t in [0, 1]
        columns = np.zeros((n + m, radius * n))
        for k in range(1 - radius, radius + 1):
            piece, u = (-k, polynomial([0, 1])) if k <= 0 else (k - 1, polynomial([1, -1]))
            for e in range(n):
                coef = (u**e * polynomial([-k, 1]) ** m).coef
                columns[: len(coef), piece * n + e] += coef
        rows += list(columns)
        rhs += [1.0 if m == 0 and power == 0 else 0.0 for power in range(n + m)]
    return np.array(rows, dtype=np.float64), np.array(rhs, dtype=np.float64)


def test_d0c3_4ef_definition_has_one_solution_of_radius_3_the_pieces():
    """Solving the definition (not trusting the derivation): no kernel of radius 2 or of radius 3 below degree
    6 meets it, exactly one of radius 3 and degree 6 does, and it is D0C3_4EF_PIECES; degree 7 leaves one
    free parameter, so 'the' D0 C3 4EF kernel of radius 3 is the lowest degree's."""
    def solve(radius, degree):
        a, b = _definition_system(radius, degree)
        x, *_ = np.linalg.lstsq(a, b, rcond=None)
        return np.abs(a @ x - b).max(), a.shape[1] - np.linalg.matrix_rank(a), x

    for radius, degree in [(2, d) for d in range(3, 9)] + [(3, d) for d in range(3, 6)]:
        assert solve(radius, degree)[0] > 1e-3, (radius, degree)  # inconsistent: the least squares miss
    residual, free, x = solve(3, 6)
    assert residual < 1e-11 and free == 0
    np.testing.assert_allclose(x.reshape(3, 7), np.array(spatial.D0C3_4EF_PIECES, dtype=float), atol=1e-12)
    residual, free, _ = solve(3, 7)
    assert residual < 1e-11 and free == 1


# nEF in Möller's count. ('cubic' is the B-spline kernel on prefiltered coefficients: its order, 4, is
# the prefilter's doing, shown by test_spatial_twins_take_the_fourier_operations_positions.)
ERROR_ORDERS = {"linear": 2, "catmull-rom": 3, "bspline": 2, "d0c3-4ef": 4}


@pytest.mark.parametrize("filter, order", ERROR_ORDERS.items())
def test_kernels_reproduce_polynomials_below_their_error_order(filter, order):
    """The taps reproduce x^m for m < n and their derivative weights its slope; x^n they do not."""
    t = np.linspace(0, 0.999, 23)
    offsets, weights = spatial.kernel_taps(filter, t)
    _, slopes = spatial.kernel_taps(filter, t, derivative=True)
    for m in range(order + 1):
        value = sum(w * float(k) ** m for k, w in zip(offsets, weights, strict=True))
        slope = sum(w * float(k) ** m for k, w in zip(offsets, slopes, strict=True))
        if m < order:
            np.testing.assert_allclose(value, t**m, atol=1e-13)
            np.testing.assert_allclose(slope, m * t ** max(m - 1, 0), atol=1e-13)
        else:
            assert np.abs(value - t**m).max() > 0.05, (filter, m)


def test_d0c3_4ef_taps_are_the_pieces_and_their_derivative():
    """kernel_taps evaluates the exact pieces (offset k weighs w(t - k)), its derivative weights are w'
    (central differences of w agree to 1e-9), and the weights are continuous from t -> 1 to t = 0 of
    the next sample, value and slope."""
    t = np.linspace(0, 1, 41)
    offsets, weights = spatial.kernel_taps("d0c3-4ef", t)
    _, slopes = spatial.kernel_taps("d0c3-4ef", t, derivative=True)
    assert list(offsets) == [-2, -1, 0, 1, 2, 3]

    def w(x):
        p = np.minimum(np.floor(np.abs(x)), 2).astype(int)
        u = np.abs(x) - p
        table = np.array(spatial.D0C3_4EF_PIECES, dtype=float)
        return np.where(np.abs(x) < 3, sum(table[p, e] * u**e for e in range(7)), 0.0)

    h = 1e-5
    for k, weight, slope in zip(offsets, weights, slopes, strict=True):
        np.testing.assert_allclose(weight, w(t - k), atol=1e-15)
        np.testing.assert_allclose(slope, (w(t - k + h) - w(t - k - h)) / (2 * h), atol=1e-9)
    at_one = spatial.kernel_taps("d0c3-4ef", np.array([1.0]))[1]
    at_zero = spatial.kernel_taps("d0c3-4ef", np.array([0.0]))[1]
    np.testing.assert_allclose(np.ravel(at_zero), [0, 0, 1, 0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(np.ravel(at_one)[1:], np.ravel(at_zero)[:-1], atol=1e-14)  # the base moved on
    slope_one = np.ravel(spatial.kernel_taps("d0c3-4ef", np.array([1.0]), derivative=True)[1])
    slope_zero = np.ravel(spatial.kernel_taps("d0c3-4ef", np.array([0.0]), derivative=True)[1])
    np.testing.assert_allclose(slope_one[1:], slope_zero[:-1], atol=1e-14)
    assert slope_one[0] == pytest.approx(0, abs=1e-14) and slope_zero[-1] == pytest.approx(0, abs=1e-14)


def _cubic_i(x):
    return 0.4 - 0.3 * x + 0.06 * x**2 - 0.002 * x**3


def _cubic_j(x):
    return 1.1 + 0.2 * x - 0.01 * x**2 + 0.0007 * x**3


def test_d0c3_4ef_twins_reproduce_cubics_away_from_the_wrap():
    """Samples of a cubic are not periodic: the wrap from sample n - 1 to 0 is a jump. Where the six taps
    (base - 2 .. base + 3) stay inside one period, i.e. at positions in [2, n - 3), both twins give the
    cubic back exactly, value and derivative, at any position of that range in any period; Catmull-Rom
    does not, and neither does d0c3-4ef where its taps straddle the wrap."""
    n_i, n_j = 20, 24
    samples = _cubic_i(np.arange(n_i))[:, None, None] * np.ones((1, 3, 2))
    inside = np.array([2.0, 2.37, 5.5, 9.91, 13.0, 16.99])
    periods = np.array([0, 0, -1, 1, 0, 2])  # the same points of the period, in other periods
    positions = inside + periods * n_i
    value = spatial.spatial_resample_axis(samples, 0, positions, "d0c3-4ef")
    slope = spatial.spatial_resample_axis(samples, 0, positions, "d0c3-4ef", derivative=True)
    np.testing.assert_allclose(value, _cubic_i(inside)[:, None, None] * np.ones((1, 3, 2)), atol=1e-13)
    d_cubic = -0.3 + 0.12 * inside - 0.006 * inside**2
    np.testing.assert_allclose(slope, d_cubic[:, None, None] * np.ones((1, 3, 2)), atol=1e-13)
    catmull = spatial.spatial_resample_axis(samples, 0, positions, "catmull-rom")
    assert np.abs(catmull[:, 0, 0] - _cubic_i(inside)).max() > 5e-5  # measured 1.3e-4: 3EF
    near_wrap = spatial.spatial_resample_axis(samples, 0, np.array([0.5, n_i - 2.5]), "d0c3-4ef")[:, 0, 0]
    assert np.all(np.abs(near_wrap - _cubic_i(np.array([0.5, n_i - 2.5]))) > 5e-3)  # measured 0.14, 9.8e-3

    # the 2-D twin: a product of cubics, zoomed (20, 24) -> (50, 36) and shifted by a fraction of an output
    # sample, scored where both axes' positions are in [2, n - 3)
    planes = _cubic_i(np.arange(n_i))[None, :, None] * _cubic_j(np.arange(n_j))[None, None, :] * np.ones((2, 1, 1))
    shift = np.array([[0.3, -0.45], [1.7, 0.2]])
    out_shape = (50, 36)
    for derivative in (None, 0, 1):
        zoomed = spatial.spatial_zoom_shift(planes, out_shape, shift, "d0c3-4ef", derivative)
        for s in range(2):
            rows = (np.arange(out_shape[0]) + shift[s, 0]) * n_i / out_shape[0]
            cols = (np.arange(out_shape[1]) + shift[s, 1]) * n_j / out_shape[1]
            keep_i, keep_j = (rows >= 2) & (rows < n_i - 3), (cols >= 2) & (cols < n_j - 3)
            f_i = {None: _cubic_i, 0: lambda x: -0.3 + 0.12 * x - 0.006 * x**2, 1: _cubic_i}[derivative](rows)
            f_j = {None: _cubic_j, 0: _cubic_j, 1: lambda x: 0.2 - 0.02 * x + 0.0021 * x**2}[derivative](cols)
            want = (f_i[:, None] * f_j[None, :])[np.ix_(keep_i, keep_j)]
            assert want.size > 300
            np.testing.assert_allclose(zoomed[s][np.ix_(keep_i, keep_j)], want, atol=1e-12)


def slow_field(z, y, x, n):
    """Periodic and band-limited (at most 2 cycles in n samples along z, 1 in 5 along y, 1 in 7 along x)."""
    return ((np.cos(2 * np.pi * z / n) + 0.3 * np.sin(4 * np.pi * z / n + 0.4)) * (1 + 0.2 * np.cos(2 * np.pi * y / 5))
            + 0.1 * np.sin(2 * np.pi * x / 7))


def resample_both_ways(n, filter):
    """(sinc, filter, exact) along axis 0 of slow_field at positions off the samples, negative and past n."""
    from fdrender.renderer import fourier

    z, y, x = np.arange(n)[:, None, None], np.arange(5)[None, :, None], np.arange(7)[None, None, :]
    volume = slow_field(z, y, x, n)
    positions = np.array([-3.6, 1.25, 10.5, 30.75, 47.9, 52.3]) * (n / 48)  # the same points of the period
    sinc = np.fft.irfft2(fourier.fourier_resample_axis(np.fft.rfftn(volume), 0, positions, n), s=(5, 7))
    # resampled along axis 0 only, so the B-spline coefficients are taken along axis 0 only (a 3-D
    # prefilter would leave y and x as coefficients, 0.085 off the samples)
    data = ndimage.spline_filter1d(volume, 3, axis=0, mode="grid-wrap") if filter == "cubic" else volume
    spline = spatial.spatial_resample_axis(data, 0, positions, filter)
    return sinc, spline, slow_field(positions[:, None, None], y, x, n)


def test_spatial_twins_take_the_fourier_operations_positions():
    """Same positions, same layout of results as the fourier twins: on a slowly varying band-limited
    signal sinc is exact, cubic nearly so, and cubic closes in on sinc as h^4."""
    from fdrender.renderer import fourier

    sinc, cubic, exact = resample_both_ways(48, "cubic")
    assert cubic.shape == sinc.shape == (6, 5, 7)
    np.testing.assert_allclose(sinc, exact, atol=1e-12)  # measured 8.9e-16
    errors = {filter: np.abs(resample_both_ways(48, filter)[1] - sinc).max() for filter in spatial.FILTERS}
    # measured at 48 samples per period: cubic 3.7e-6, d0c3-4ef 1.8e-5, catmull-rom 8.8e-5, linear 4.4e-3,
    # bspline 7.0e-3
    assert errors["cubic"] < 1e-5
    assert 9e-6 < errors["d0c3-4ef"] < 4e-5
    assert (errors["cubic"] < errors["d0c3-4ef"] < errors["catmull-rom"] < errors["linear"] < errors["bspline"]
            < 1.5e-2)
    finer = {filter: np.abs(np.subtract(*resample_both_ways(96, filter)[:2])).max()
             for filter in ("cubic", "d0c3-4ef", "catmull-rom")}
    assert 8 < errors["cubic"] / finer["cubic"] < 20  # measured 12.4 (16 in the limit): fourth order
    assert 8 < errors["d0c3-4ef"] / finer["d0c3-4ef"] < 20  # measured 11.7: fourth order too (4EF)
    assert 4 < errors["catmull-rom"] / finer["catmull-rom"] < 8  # measured 6.3 (8 in the limit): 3EF

    # the k-resampling of the pipeline: 3-D coefficients, resampled along k, then the 2-D twin at
    # zero shift and the same size consumes the coefficients left in i and j: the samples again
    z, y, x = np.arange(48)[:, None, None], np.arange(5)[None, :, None], np.arange(7)[None, None, :]
    volume = slow_field(z, y, x, 48)
    positions = np.array([-3.6, 1.25, 10.5, 30.75, 47.9, 52.3])
    chain = spatial.spatial_zoom_shift(spatial.spatial_resample_axis(spatial.prefilter(volume, "cubic"), 0, positions,
                                                                     "cubic"), (5, 7), np.zeros((6, 2)), "cubic")
    np.testing.assert_allclose(chain, sinc, atol=1e-5)  # measured 3.7e-6, the same as along the axis alone

    # and the derivative along k (per sample): measured 1.4e-5 on a peak slope of 0.25
    d_sinc = np.fft.irfft2(fourier.fourier_resample_axis(np.fft.rfftn(volume), 0, positions, 48, derivative=True),
                           s=(5, 7))
    d_cubic = spatial.spatial_resample_axis(ndimage.spline_filter1d(volume, 3, axis=0, mode="grid-wrap"), 0,
                                            positions, "cubic", derivative=True)
    np.testing.assert_allclose(d_cubic, d_sinc, atol=5e-5)

    # the 2-D twin, zoomed 2x and shifted half an output sample: a cosine along j, constant along i
    n = 48
    planes = np.cos(2 * np.pi * np.arange(n) / n)[None, None, :] * np.ones((2, 5, 1))
    shift = np.array([[0.0, 0.5], [0.0, 0.5]])
    zoomed = spatial.spatial_zoom_shift(np.stack([spatial.prefilter(plane, "cubic") for plane in planes]),
                                        (10, 2 * n), shift, "cubic")
    want = np.cos(2 * np.pi * (np.arange(2 * n) + 0.5) / 2 / n)
    np.testing.assert_allclose(zoomed, want * np.ones((2, 10, 1)), atol=2e-6)  # measured 4.3e-7
    sinc = fourier.fourier_zoom_shift(np.fft.rfft2(planes), (5, n), (10, 2 * n), shift)
    np.testing.assert_allclose(sinc, want * np.ones((2, 10, 1)), atol=1e-12)  # measured 1.1e-15


SHAPE, SPACING = (48, 56, 36), (1.0, 0.8, 1.6)
BLOBS = [((0.0, 0.0, 0.0), 3.4, 1.0), ((5.0, -4.0, 3.0), 3.2, 0.7), ((-4.0, 5.0, -4.0), 3.3, -0.5)]


def test_sinc_wins_on_band_limited_data_and_each_baseline_lands_in_its_band():
    """X-ray of Gaussian blobs, against the closed form: the relative RMS error per method."""
    volume = phantoms.gaussian_blobs(SHAPE, SPACING, BLOBS)
    camera = CameraSpec(azimuth=30, elevation=20)
    errors = {}
    for method in ("fourier",) + spatial.FILTERS:
        scene = Scene(volume=VolumeSpec(shape=SHAPE, spacing=SPACING),
                      render=RenderSpec(mode="xray", sampling_distance=0.25, method=method))
        frame = pipeline.render_frame(prepare(scene, volume), scene, camera)
        ref = reference.gaussian_xray(camera, frame.rgba.shape[1::-1], SHAPE, SPACING, BLOBS)
        errors[method] = float(np.sqrt(np.mean((frame.rgba[..., 0] - ref) ** 2)) / np.sqrt(np.mean(ref**2)))
    # measured: fourier 2.8e-7, cubic 1.9e-4, d0c3-4ef 8.1e-4, catmull-rom 1.3e-3, linear 1.7e-2, bspline 3.4e-2
    assert errors["fourier"] < 1e-6
    assert 5e-5 < errors["cubic"] < 5e-4
    assert 4e-4 < errors["d0c3-4ef"] < 1.1e-3
    assert 5e-4 < errors["catmull-rom"] < 3e-3
    assert 5e-3 < errors["linear"] < 3e-2
    assert 1e-2 < errors["bspline"] < 6e-2
    assert (errors["fourier"] < errors["cubic"] < errors["d0c3-4ef"] < errors["catmull-rom"] < errors["linear"]
            < errors["bspline"])
    # the paper's "close to Catmull-Rom": 0.62 of its error, 4.2x cubic's, so past the geometric mean of the two
    assert errors["d0c3-4ef"] < 0.8 * errors["catmull-rom"]
    assert errors["d0c3-4ef"] ** 2 > errors["cubic"] * errors["catmull-rom"]


BLOB_SHAPE, BLOB_SIGMA, ISO = (20, 20, 20), 3.0, 0.5
BLOB = [((0.0, 0.0, 0.0), BLOB_SIGMA, 1.0)]
BLOB_RADIUS = BLOB_SIGMA * np.sqrt(2 * np.log(1 / ISO))  # 3.53: where exp(-r^2 / 2 sigma^2) = iso
BLOB_TF = TransferFunction(points=(TFPoint(0.0, (0.2, 0.4, 1.0), 0.0), TFPoint(0.5, (1.0, 0.6, 0.2), 0.3),
                                   TFPoint(1.0, (1.0, 1.0, 1.0), 0.8)))
BLOB_VIEWS = [(20, 10), (100, -40), (0, 90)]  # k = x, y and z
# per method, the worst over the three views (measured): iso depth (voxel units) and normal (degrees) in
# the inner half of the disc, mip against the peak on the ray, xray relative RMS against the closed form,
# composite against the fourier render (max over RGBA); about twice the measurement
TOLERANCES = {  # method: (Z, N, mip, xray, composite)
    "cubic": (0.005, 0.25, 2e-3, 3e-4, 5e-4),  # 0.0015, 0.088, 1.1e-3, 1.0e-4, 1.7e-4
    "d0c3-4ef": (0.006, 0.7, 4e-3, 9e-4, 1e-3),  # 0.0029, 0.32, 2.1e-3, 4.2e-4, 5.3e-4
    "catmull-rom": (0.02, 3.0, 6e-3, 2e-3, 3e-3),  # 0.0092, 1.52, 3.1e-3, 9.9e-4, 1.4e-3
    "linear": (0.15, 20.0, 0.06, 0.025, 0.025),  # 0.078, 11.5, 0.039, 0.013, 0.012
    "bspline": (0.15, 1.5, 0.08, 0.04, 0.03),  # 0.093, 0.83, 0.054, 0.025, 0.017 (it shrinks the sphere)
}


@pytest.fixture(scope="module")
def blob_volume():
    return phantoms.gaussian_blobs(BLOB_SHAPE, (1, 1, 1), BLOB)


def render_blob(volume, method, mode, camera):
    extra = {"iso_value": ISO} if mode == "iso" else {}
    scene = Scene(volume=VolumeSpec(shape=BLOB_SHAPE), transfer_function=BLOB_TF,
                  render=RenderSpec(mode=mode, method=method, sampling_distance=0.25, **extra))
    return pipeline.render_frame(prepare(scene, volume), scene, camera)


@pytest.mark.parametrize("method", spatial.FILTERS)
def test_spatial_methods_render_every_mode(method, blob_volume):
    """Every mode against an analytic answer (composite against fourier), at the method's own tolerance."""
    z_tol, n_tol, mip_tol, xray_tol, composite_tol = TOLERANCES[method]
    size = (32, 32)
    for azimuth, elevation in BLOB_VIEWS:
        camera = CameraSpec(azimuth=azimuth, elevation=elevation, zoom=3.0, size=size)
        forward, _, _ = view.camera_frame(camera)
        origins = view.pixel_origins(camera, size, (1.0, 1.0, 1.0))
        t_closest = -origins @ forward  # the blob is at the origin
        d2 = np.sum(origins**2, axis=-1) - t_closest**2
        reach = d2 / BLOB_RADIUS**2

        iso = render_blob(blob_volume, method, "iso", camera)
        # the silhouette pixels are measured within reach 0.82..1.18 for every method
        assert np.all(iso.rgba[..., 3][reach < 0.7] == 1) and np.all(iso.rgba[..., 3][reach > 1.3] == 0)
        t = t_closest - np.sqrt(np.clip(BLOB_RADIUS**2 - d2, 0, None))
        normal = (origins + t[..., None] * forward) / BLOB_RADIUS
        inner = reach < 0.5**2
        rendered = np.stack([iso.aovs[name] for name in ("N.X", "N.Y", "N.Z")], axis=-1)
        angle = np.degrees(np.arccos(np.clip(np.sum(rendered * normal, axis=-1), -1, 1)))[inner]
        assert np.abs(iso.aovs["Z"] - t)[inner].max() < z_tol
        assert angle.max() < n_tol

        mip = render_blob(blob_volume, method, "mip", camera).rgba[..., 0]
        # fourier too is 9.5e-4 off: the samples 0.25 apart straddle the peak on the ray
        assert np.abs(mip - np.exp(-d2 / (2 * BLOB_SIGMA**2))).max() < mip_tol

        xray = render_blob(blob_volume, method, "xray", camera).rgba[..., 0]
        ref = reference.gaussian_xray(camera, size, BLOB_SHAPE, (1, 1, 1), BLOB)
        assert np.sqrt(np.mean((xray - ref) ** 2) / np.mean(ref**2)) < xray_tol

        composite = render_blob(blob_volume, method, "composite", camera).rgba
        sinc = render_blob(blob_volume, "fourier", "composite", camera).rgba
        assert sinc[..., 3].max() > 0.999  # measured 0.99976: the blob's core is nearly opaque
        assert np.abs(composite - sinc).max() < composite_tol
