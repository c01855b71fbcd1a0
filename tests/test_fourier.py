"""The theorems on band-limited signals, where sinc reconstruction is exact."""

import math

import numpy as np
import pytest

from fdrender.backend import fft
from fdrender.renderer import fourier

RTOL = 1e-5  # float32 precision


def trig_signal(n: int, rng: np.random.Generator):
    """A random real trigonometric polynomial with every frequency a length-n grid can carry.

    For even n the Nyquist term is a cosine (a sine would vanish on the grid); the returned function
    evaluates it anywhere, so it is the analytic reference.
    """
    freqs = np.arange(n // 2 + 1)
    a, b = rng.normal(size=len(freqs)), rng.normal(size=len(freqs))
    b[0] = 0.0
    if n % 2 == 0:
        b[-1] = 0.0

    def f(x):
        x = np.asarray(x, dtype=np.float64)[..., None]
        arg = 2 * np.pi * freqs * x / n
        return np.sum(a * np.cos(arg) + b * np.sin(arg), axis=-1)

    return f


def trig_plane(n_i: int, n_j: int, rng: np.random.Generator):
    """A real 2D trigonometric polynomial on an n_i x n_j grid, Nyquist rows and columns included."""
    fi, fj = trig_signal(n_i, rng), trig_signal(n_j, rng)
    gi, gj = trig_signal(n_i, rng), trig_signal(n_j, rng)
    return lambda y, x: fi(y) * fj(x) + 0.5 * gi(y) * gj(x)


def relative_max_error(got, want):
    return np.abs(got - want).max() / np.abs(want).max()


@pytest.mark.parametrize("n", [15, 16])
@pytest.mark.parametrize("m", [1, 7, 24])  # output size = n + m - 1 ... n + 23
@pytest.mark.parametrize("shift", [0.0, 0.37, -0.81])
def test_shift_and_zoom_1d_reproduce_the_signal(n, m, shift):
    """Zooming and shifting a random trigonometric polynomial (every frequency the grid carries, odd and even
    lengths) in the frequency domain gives the analytic polynomial at the new positions to 1e-12."""
    rng = np.random.default_rng(n * 100 + m)
    f = trig_signal(n, rng)
    size = n + m - 1
    got = fourier.fourier_shift_zoom_1d(f(np.arange(n)), size, shift)
    want = f((np.arange(size) + shift) * n / size)
    assert relative_max_error(got, want) < 1e-12


@pytest.mark.parametrize("shape", [(12, 10), (11, 13), (12, 13), (9, 16)])
@pytest.mark.parametrize("out_extra", [(0, 0), (1, 1), (2, 2), (18, 29)])  # (2, 2): even to even
def test_zoom_shift_2d_in_float32(shape, out_extra):
    """Each slice in a batch gets its own shift; float32 spectra keep float32 precision."""
    rng = np.random.default_rng(sum(shape) + sum(out_extra))
    n_i, n_j = shape
    m_i, m_j = n_i + out_extra[0], n_j + out_extra[1]
    f = trig_plane(n_i, n_j, rng)
    grid = np.meshgrid(np.arange(n_i), np.arange(n_j), indexing="ij")
    spectra = np.stack([np.fft.rfft2(f(*grid))] * 3).astype(np.complex64)
    shifts = np.array([[0.0, 0.0], [0.25, -0.6], [-0.93, 0.5]])
    got = fourier.fourier_zoom_shift(spectra, shape, (m_i, m_j), shifts)
    assert got.dtype == np.float32
    for s, (si, sj) in enumerate(shifts):
        y, x = np.meshgrid((np.arange(m_i) + si) * n_i / m_i, (np.arange(m_j) + sj) * n_j / m_j, indexing="ij")
        assert relative_max_error(got[s], f(y, x)) < RTOL


def band_signal(n: int, low: int, high: int, rng: np.random.Generator):
    """A random real trigonometric polynomial on n samples with frequencies low..high only, and its
    derivative: f(x, derivative=False). A Nyquist term (even n, high = n/2) is a cosine."""
    freqs = np.arange(low, high + 1)
    a, b = rng.normal(size=len(freqs)), rng.normal(size=len(freqs))
    b[freqs == 0] = 0.0
    if n % 2 == 0:
        b[freqs == n // 2] = 0.0

    def f(x, derivative=False):
        w = 2 * np.pi * freqs / n
        arg = w * np.asarray(x, dtype=np.float64)[..., None]
        if derivative:
            return np.sum(w * (-a * np.sin(arg) + b * np.cos(arg)), axis=-1)
        return np.sum(a * np.cos(arg) + b * np.sin(arg), axis=-1)

    return f


@pytest.mark.parametrize("n, m", [(40, 20), (40, 15), (39, 10), (16, 1)])
@pytest.mark.parametrize("shift", [0.0, 0.37, -0.81])
def test_minify_1d_is_an_ideal_low_pass(n, m, shift):
    """Zoom m/n < 1 keeps what the m samples can carry (frequencies up to m/2) and drops the rest:
    a cosine above the new Nyquist vanishes instead of aliasing, one below passes unchanged."""
    x = (np.arange(m) + shift) * n / m
    below = np.cos(2 * np.pi * (m // 2 - (m % 2 == 0)) * np.arange(n) / n + 0.3)
    above = np.cos(2 * np.pi * (m // 2 + 1) * np.arange(n) / n - 1.1)
    np.testing.assert_allclose(fourier.fourier_shift_zoom_1d(above, m, shift), 0.0, atol=1e-13)
    want = np.cos(2 * np.pi * (m // 2 - (m % 2 == 0)) * x / n + 0.3)
    np.testing.assert_allclose(fourier.fourier_shift_zoom_1d(below + above, m, shift), want, atol=1e-13)
    # sampled point-wise (the spatial filters' way) the cosine above would alias to full amplitude
    assert m == 1 or np.abs(np.cos(2 * np.pi * (m // 2 + 1) * x / n - 1.1)).max() > 0.5


@pytest.mark.parametrize("n", [16, 17])
def test_minify_keeps_the_new_nyquist_component_sampled_exactly(n):
    """An even m's Nyquist bin joins +m/2 and -m/2 (the reverse of padding's split): the m/2 component,
    cosine and sine, is sampled exactly, and zero-padding then truncating gives back the samples."""
    m, shift = 8, 0.3
    signal = np.cos(2 * np.pi * 4 * np.arange(n) / n + 0.7)
    got = fourier.fourier_shift_zoom_1d(signal, m, shift)
    np.testing.assert_allclose(got, np.cos(np.pi * (np.arange(m) + shift) + 0.7), atol=1e-13)
    samples = np.random.default_rng(n).normal(size=m)
    up = fourier.fourier_shift_zoom_1d(samples, n, 0.0)
    np.testing.assert_allclose(fourier.fourier_shift_zoom_1d(up, m, 0.0), samples, atol=1e-13)


@pytest.mark.parametrize("shape, out_shape", [((12, 10), (6, 4)), ((11, 13), (5, 7)), ((12, 13), (7, 6)),
                                              ((16, 11), (10, 20)), ((9, 16), (20, 9))])
@pytest.mark.parametrize("derivative", [None, 0, 1])
def test_minify_2d_low_passes_shifts_and_differentiates(shape, out_shape, derivative):
    """Per axis, a band the output carries (up to M/2) plus one above it: the result is the band
    alone, shifted (and differentiated) exactly, in float32 precision."""
    rng = np.random.default_rng(sum(shape) + sum(out_shape) + (derivative or 0))
    (n_i, n_j), (m_i, m_j) = shape, out_shape
    keep_i, keep_j = min(n_i, m_i) // 2, min(n_j, m_j) // 2
    fi, fj = band_signal(n_i, 0, keep_i, rng), band_signal(n_j, 0, keep_j, rng)
    hi = band_signal(n_i, keep_i + 1, n_i // 2, rng) if keep_i < n_i // 2 else (lambda x, d=False: 0 * x)
    hj = band_signal(n_j, keep_j + 1, n_j // 2, rng) if keep_j < n_j // 2 else (lambda x, d=False: 0 * x)
    grid = np.meshgrid(np.arange(n_i), np.arange(n_j), indexing="ij")
    plane = (fi(grid[0]) + hi(grid[0])) * fj(grid[1]) + fi(grid[0]) * hj(grid[1])
    spectra = np.stack([np.fft.rfft2(plane)] * 2).astype(np.complex64)
    shifts = np.array([[0.0, 0.0], [0.3, -0.45]])
    got = fourier.fourier_zoom_shift(spectra, shape, out_shape, shifts, derivative=derivative)
    assert got.dtype == np.float32 and got.shape == (2, m_i, m_j)
    for s, (si, sj) in enumerate(shifts):
        y, x = np.meshgrid((np.arange(m_i) + si) * n_i / m_i, (np.arange(m_j) + sj) * n_j / m_j, indexing="ij")
        want = fi(y, derivative == 0) * fj(x, derivative == 1)
        assert relative_max_error(got[s], want) < RTOL


def test_zoom_refuses_an_empty_output():
    """An output of zero samples on an axis raises ValueError instead of returning an empty array."""
    with pytest.raises(ValueError, match="at least one sample"):
        fourier.fourier_zoom_shift(np.zeros((1, 8, 5), np.complex64), (8, 8), (0, 8), np.zeros((1, 2)))


@pytest.mark.parametrize("shape", [(14, 9, 12), (15, 10, 11)])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_resample_axis_at_arbitrary_positions(shape, axis):
    """Along any axis (the half-spectrum axis included) the slices equal the analytic signal."""
    rng = np.random.default_rng(axis + shape[0])
    fz, fy, fx = (trig_signal(n, rng) for n in shape)

    def f(z, y, x):
        return fz(z) * fy(y) * fx(x) + fz(z) + fx(x)  # products and sums: all axes interact

    grid = np.meshgrid(*(np.arange(n) for n in shape), indexing="ij")
    spectrum = np.fft.rfftn(f(*grid)).astype(np.complex64)
    n = shape[axis]
    positions = np.array([-0.5, 0.0, 0.31, n / 2 + 0.77, n - 1.2, n + 0.4])
    slices = fourier.fourier_resample_axis(spectrum, axis, positions, n, half=(axis == 2))
    rest = [shape[a] for a in range(3) if a != axis]
    if axis == 2:  # full (z, y) spectra of real slices
        real = np.fft.ifft2(slices).real
    else:  # (other full axis, x half)
        real = np.fft.irfft2(slices, s=rest)
    for s, p in enumerate(positions):
        coords = [np.arange(n_) for n_ in shape]
        coords[axis] = np.array([p])
        want = np.squeeze(f(*np.meshgrid(*coords, indexing="ij")), axis=axis)
        assert relative_max_error(real[s], want) < RTOL


def test_resample_matrix_nyquist_is_real():
    """An even length's Nyquist bin is split: a real signal's interpolant stays real between samples."""
    n = 8
    signal = np.cos(np.pi * np.arange(n))  # the Nyquist cosine
    values = fourier.resample_matrix(n, np.array([0.5, 1.25]), np.complex128) @ np.fft.fft(signal)
    np.testing.assert_allclose(values.imag, 0, atol=1e-15)
    np.testing.assert_allclose(values.real, np.cos(np.pi * np.array([0.5, 1.25])), atol=1e-14)


def trig_signal_with_derivative(n: int, rng: np.random.Generator):
    """A random real trigonometric polynomial on n samples and its analytic derivative."""
    freqs = np.arange(n // 2 + 1)
    a, b = rng.normal(size=len(freqs)), rng.normal(size=len(freqs))
    b[0] = 0.0
    if n % 2 == 0:
        b[-1] = 0.0

    def f(x, derivative=False):
        x = np.asarray(x, dtype=np.float64)[..., None]
        w = 2 * np.pi * freqs / n
        if derivative:
            return np.sum(w * (-a * np.sin(w * x) + b * np.cos(w * x)), axis=-1)
        return np.sum(a * np.cos(w * x) + b * np.sin(w * x), axis=-1)

    return f


@pytest.mark.parametrize("shape", [(12, 10), (11, 13)])
@pytest.mark.parametrize("out_extra", [(0, 0), (1, 1), (18, 29)])
@pytest.mark.parametrize("axis", [0, 1])
def test_derivative_theorem_in_the_slice_matches_the_analytic_derivative(shape, out_extra, axis):
    """Multiplying the slice spectrum by i w (the derivative theorem) while zooming and shifting gives the analytic
    derivative of a trigonometric polynomial along either axis, to float32 precision."""
    rng = np.random.default_rng(sum(shape) + axis)
    (n_i, n_j), (m_i, m_j) = shape, (shape[0] + out_extra[0], shape[1] + out_extra[1])
    fi, fj = trig_signal_with_derivative(n_i, rng), trig_signal_with_derivative(n_j, rng)
    grid = np.meshgrid(np.arange(n_i), np.arange(n_j), indexing="ij")
    spectra = np.fft.rfft2(fi(grid[0]) * fj(grid[1]))[None].astype(np.complex64)
    shift = np.array([[0.3, -0.45]])
    got = fourier.fourier_zoom_shift(spectra, shape, (m_i, m_j), shift, derivative=axis)[0]
    y, x = np.meshgrid((np.arange(m_i) + 0.3) * n_i / m_i, (np.arange(m_j) - 0.45) * n_j / m_j, indexing="ij")
    want = fi(y, axis == 0) * fj(x, axis == 1)
    assert relative_max_error(got, want) < RTOL


@pytest.mark.parametrize("shape", [(14, 9, 12), (15, 10, 11)])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_derivative_along_k_matches_the_analytic_derivative(shape, axis):
    """Resampling along any axis with derivative=True gives the analytic derivative along that axis at arbitrary
    positions, the half-spectrum axis included, to float32 precision."""
    rng = np.random.default_rng(axis + 7 * shape[0])
    fs = [trig_signal_with_derivative(n, rng) for n in shape]
    grid = np.meshgrid(*(np.arange(n) for n in shape), indexing="ij")
    volume = fs[0](grid[0]) * fs[1](grid[1]) * fs[2](grid[2])
    spectrum = np.fft.rfftn(volume).astype(np.complex64)
    n = shape[axis]
    positions = np.array([-0.5, 0.31, n / 2 + 0.77, n - 1.2])
    slices = fourier.fourier_resample_axis(spectrum, axis, positions, n, half=(axis == 2), derivative=True)
    rest = [shape[a] for a in range(3) if a != axis]
    real = np.fft.ifft2(slices).real if axis == 2 else np.fft.irfft2(slices, s=rest)
    for s, p in enumerate(positions):
        coords = [np.arange(n_) for n_ in shape]
        coords[axis] = np.array([p])
        mesh = np.meshgrid(*coords, indexing="ij")
        want = np.prod([fs[a](mesh[a], a == axis) for a in range(3)], axis=0)
        assert relative_max_error(real[s], np.squeeze(want, axis=axis)) < RTOL


@pytest.mark.parametrize("shape", [(12, 10), (11, 13)])
@pytest.mark.parametrize("zoom", [4, 8])
@pytest.mark.parametrize("derivative", [None, 0, 1])
@pytest.mark.parametrize("cdtype, tol", [(np.complex64, RTOL), (np.complex128, 1e-12)])
def test_large_zoom_reproduces_the_signal(shape, zoom, derivative, cdtype, tol):
    """At zoom 4 and 8 the inverse runs on the spectrum's non-zero columns only: still the signal (or
    its derivative), shifted, at each dtype's precision."""
    rng = np.random.default_rng(sum(shape) + zoom)
    (n_i, n_j), (m_i, m_j) = shape, (zoom * shape[0] + 1, zoom * shape[1])
    fi, fj = trig_signal_with_derivative(n_i, rng), trig_signal_with_derivative(n_j, rng)
    grid = np.meshgrid(np.arange(n_i), np.arange(n_j), indexing="ij")
    spectra = np.stack([np.fft.rfft2(fi(grid[0]) * fj(grid[1]))] * 3).astype(cdtype)
    shifts = np.array([[0.0, 0.0], [0.3, -0.45], [-0.7, 0.9]])
    got = fourier.fourier_zoom_shift(spectra, shape, (m_i, m_j), shifts, derivative=derivative)
    assert got.dtype == np.finfo(cdtype).dtype
    for s, (si, sj) in enumerate(shifts):
        y, x = np.meshgrid((np.arange(m_i) + si) * n_i / m_i, (np.arange(m_j) + sj) * n_j / m_j, indexing="ij")
        assert relative_max_error(got[s], fi(y, derivative == 0) * fj(x, derivative == 1)) < tol


CZT_SHAPES = [(48, 45, 46), (45, 50, 47)]  # even and odd lengths on every axis


@pytest.fixture
def chirp_z(monkeypatch):
    """The chirp-z path for these small lengths too (by default it starts at fourier.CZT_MIN_LENGTH)."""
    monkeypatch.setattr(fourier, "CZT_MIN_LENGTH", 44)


@pytest.mark.parametrize("shape", CZT_SHAPES)
@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("derivative", [False, True])
@pytest.mark.parametrize("cdtype, tol", [(np.complex64, 1e-6), (np.complex128, 1e-13)])
def test_chirp_z_resampling_equals_the_matrix_product(shape, axis, derivative, cdtype, tol, chirp_z):
    """Positions on a uniform grid: the chirp-z transform gives the matrix product's values (the
    reference) at each dtype's precision, forward and backward steps, half and full axes."""
    rng = np.random.default_rng(sum(shape) + axis)
    spectrum = np.fft.rfftn(rng.normal(size=shape)).astype(cdtype)
    n = shape[axis]
    assert n >= fourier.CZT_MIN_LENGTH
    for origin, step, first in ((0.37, 0.43, 5), (n - 0.2, -0.61, 0)):
        count = 2 * fourier.resample_chunk(n) + 3  # whole and partial chunks
        positions = origin + (first + np.arange(count)) * step
        want = fourier.fourier_resample_axis(spectrum, axis, positions, n, half=(axis == 2), derivative=derivative)
        got = fourier.fourier_resample_axis(spectrum, axis, positions, n, half=(axis == 2), derivative=derivative,
                                            grid=(origin, step, first))
        assert got.dtype == cdtype and got.shape == want.shape
        assert np.abs(got - want).max() <= tol * np.abs(want).max()


@pytest.mark.parametrize("axis", [0, 2])
def test_chirp_z_values_do_not_depend_on_the_batch(axis, tmp_path, chirp_z):
    """Each position's value is computed in the chunk of the grid it belongs to, whichever positions
    a call asks for: slabs of 1, 7 and all slices give bit-identical slices, mapped from disk too."""
    shape = CZT_SHAPES[0]
    spectrum = np.fft.rfftn(np.random.default_rng(axis).normal(size=shape)).astype(np.complex64)
    mapped = np.lib.format.open_memmap(tmp_path / "spectrum.npy", mode="w+", dtype=spectrum.dtype, shape=spectrum.shape)
    mapped[...] = spectrum
    n, origin, step = shape[axis], 0.8, 0.37
    count = int(n / step)
    positions = origin + np.arange(count) * step

    def slabs(source, size):
        return np.concatenate([fourier.fourier_resample_axis(source, axis, positions[s:s + size], n, half=(axis == 2),
                                                             block_bytes=4096, grid=(origin, step, s))
                               for s in range(0, count, size)])

    whole = slabs(spectrum, count)
    for source, size in ((spectrum, 1), (spectrum, 7), (mapped, 7), (mapped, count)):
        np.testing.assert_array_equal(slabs(source, size), whole)


@pytest.mark.parametrize("axis", [0, 2])
@pytest.mark.parametrize("derivative", [False, True])
def test_grid_products_do_not_depend_on_the_slab(axis, derivative):
    """Below CZT_MIN_LENGTH a frame's grid is resampled in matrix products of GRID_ROWS rows aligned to it: slabs of
    1, 7, GRID_ROWS + 3 and all slices, a halo before the first, give bit-identical slices, within float32's
    rounding of the products of SLICES_PER_CALL rows at the callers' positions."""
    shape = CZT_SHAPES[1]
    spectrum = np.fft.rfftn(np.random.default_rng(axis).normal(size=shape)).astype(np.complex64)
    n, origin, step = shape[axis], 0.8, 0.37
    assert n < fourier.CZT_MIN_LENGTH and fourier.resample_chunk(n) == fourier.GRID_ROWS
    first, count = -4, int(n / step)
    positions = origin + np.arange(first, count) * step

    def slabs(size):
        return np.concatenate([fourier.fourier_resample_axis(spectrum, axis, positions[s:s + size], n,
                                                             half=(axis == 2), derivative=derivative, block_bytes=4096,
                                                             grid=(origin, step, first + s))
                               for s in range(0, len(positions), size)])

    whole = slabs(len(positions))
    for size in (1, 7, fourier.GRID_ROWS + 3):
        np.testing.assert_array_equal(slabs(size), whole)
    eight = fourier.fourier_resample_axis(spectrum, axis, positions, n, half=(axis == 2), derivative=derivative)
    assert not np.array_equal(eight, whole)  # other products, other rounding
    np.testing.assert_allclose(whole, eight, rtol=0, atol=2e-6 * np.abs(eight).max())


def test_chirp_z_refuses_positions_off_its_grid(chirp_z):
    """A position that is not a sample of the grid passed to the chirp-z path raises ValueError, so the fast path
    never returns values for the wrong positions."""
    spectrum = np.zeros((48, 48, 25), np.complex64)
    with pytest.raises(ValueError, match="not samples 2.. of the grid"):
        fourier.fourier_resample_axis(spectrum, 0, np.array([1.0, 2.5]), 48, grid=(0.0, 0.5, 2))


def test_resample_chunk_is_whole_batches_of_slices_on_a_fast_length(chirp_z):
    """A chirp-z chunk is whole batches of SLICES_PER_CALL, at most 72 (a slab at the default budget holds ~76
    slices), and its transforms are of a 7-smooth length."""
    for n in (44, 64, 135, 270, 512):
        chunk = fourier.resample_chunk(n)
        assert chunk % fourier.SLICES_PER_CALL == 0 and min(72, n // 3) <= chunk <= min(72, n)
        length = fft.next_fast_length(n + chunk)
        assert length - n <= 1.2 * chunk


@pytest.mark.parametrize("cdtype", [np.complex64, np.complex128])
@pytest.mark.parametrize("n, m, derivative", [
    ((24, 30), (48, 60), None),  # zoom 2, even sides: the Nyquist pair split
    ((25, 31), (50, 62), 0),  # odd sides, the derivative along i
    ((24, 30), (24, 30), 1),  # the same size: an even side's Nyquist twins land in one bin (added terms)
    ((30, 30), (20, 22), None),  # minified: truncated, the new Nyquist column joined
])
def test_the_zooms_compiled_pass_makes_its_numpy_formulas_bits(monkeypatch, cdtype, n, m, derivative):
    """fourier_zoom_shift with the zoom's spectra made by kernels.zoomed_spectra (used once the process has loaded
    the kernels) is its numpy formulas' frame bit for bit, so where the process loads them changes no frame; and
    the process does use it wherever it makes those bits, as it does here."""
    from fdrender.renderer import kernels, modes

    a, b = (np.random.default_rng(seed).normal(size=(2, 1000)).astype(np.float32) for seed in (1, 2))
    textbook = a[0] * b[0] - a[1] * b[1]
    if np.array_equal(((a[0] + 1j * a[1]).astype(np.complex64) * (b[0] + 1j * b[1]).astype(np.complex64)).real,
                      textbook):
        pytest.skip("this numpy forms complex products without fused multiply-adds: the zoom keeps numpy's pass")
    assert fourier._same_bits_as_numpy(kernels), "the compiled pass differs from numpy's bits on this machine"
    rng = np.random.default_rng(sum(n) + sum(m))
    slices = 11  # a batch and a part
    spectra = np.fft.rfft2(rng.normal(size=(slices, *n))).astype(cdtype)
    shifts = rng.uniform(-0.5, 0.5, size=(slices, 2))
    monkeypatch.setattr(modes, "_compiled_kernels", None)
    want = fourier.fourier_zoom_shift(spectra.copy(), n, m, shifts, derivative)
    monkeypatch.setattr(modes, "_compiled_kernels", kernels)
    assert fourier._loaded_kernels() is kernels
    np.testing.assert_array_equal(fourier.fourier_zoom_shift(spectra.copy(), n, m, shifts, derivative), want)
    rows = [np.arange(0, m[0], 3)] * slices
    np.testing.assert_array_equal(fourier.fourier_zoom_shift_rows(spectra, n, m, shifts, rows, 0.0, derivative)[:, ::3],
                                  want[:, ::3])


@pytest.fixture
def grid_fft(monkeypatch):
    """The FFT grid for these small lengths too (by default from fourier.GRID_FFT_MIN_LENGTH); what it keeps is
    forgotten after."""
    monkeypatch.setattr(fourier, "GRID_FFT_MIN_LENGTH", 40)
    yield
    fourier.forget_grid_samples()


@pytest.mark.parametrize("shape", CZT_SHAPES)
@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("derivative", [False, True])
@pytest.mark.parametrize("cdtype, tol", [(np.complex64, 2e-6), (np.complex128, 1e-13)])
def test_grid_ffts_equal_the_matrix_product(shape, axis, derivative, cdtype, tol, grid_fft):
    """A grid of step n / M: one FFT of length M per line gives the matrix product's values (the reference) at each
    dtype's precision, half and full axes, forward and backward steps, M above, at and below n (the bins that meet
    in the length-M DFT added), and a halo on either side of the period."""
    rng = np.random.default_rng(sum(shape) + axis)
    spectrum = np.fft.rfftn(rng.normal(size=shape)).astype(cdtype)
    n = shape[axis]
    for length, sign, first in ((fourier.grid_length(n, 0.37), 1, -4), (n, -1, 3), (n - 7, 1, n - 12),
                                (2 * n + 1, -1, -2)):
        step, origin = sign * n / length, 0.61
        count = min(length + 8, 60)
        positions = origin + (first + np.arange(count)) * step
        fourier.forget_grid_samples()
        got = fourier.fourier_resample_axis(spectrum, axis, positions, n, half=(axis == 2), derivative=derivative,
                                            grid=(origin, step, first), columns=9)
        assert fourier._grid_kept  # the FFTs served it
        want = fourier.fourier_resample_axis(spectrum, axis, positions, n, half=(axis == 2), derivative=derivative,
                                             columns=9)
        assert got.dtype == cdtype and got.shape == want.shape
        assert np.abs(got - want).max() <= tol * np.abs(want).max()


def test_grid_length_rounds_the_spacing_down_to_a_fast_length():
    """M is the least 11-smooth length whose spacing n / M is at most the one asked for; the FFT grid serves only
    from GRID_FFT_MIN_LENGTH to CZT_MIN_LENGTH."""
    n = 270
    for spacing in (0.41, 0.25, 1.0, 1.7):
        length = fourier.grid_length(n, spacing)
        assert n / length <= spacing < n / (length - 1) or not fourier._smooth(length - 1)
        assert fourier._smooth(length) and length >= n / spacing - 1e-9
        assert all(not fourier._smooth(m) for m in range(math.ceil(n / spacing - 1e-9), length))
    assert fourier.grid_length(n, 0.41) == 660 and fourier._smooth(660)
    assert fourier.grid_length(fourier.GRID_FFT_MIN_LENGTH - 1, 0.5) is None
    assert fourier.grid_length(fourier.CZT_MIN_LENGTH, 0.5) is None


@pytest.mark.parametrize("axis", [0, 2])
def test_grid_ffts_do_not_depend_on_the_slab_or_the_threads(axis, grid_fft):
    """The FFT grid's values are computed once for the whole period and kept: slabs of 1, 7 and all slices, with one
    thread or every core, and slabs that keep nothing (a tight memory limit), give bit-identical slices; a slab's
    slices are views of the kept (read-only) samples."""
    shape = CZT_SHAPES[1]
    spectrum = np.fft.rfftn(np.random.default_rng(axis).normal(size=shape)).astype(np.complex64)
    n = shape[axis]
    step, origin, first = n / fourier.grid_length(n, 0.37), 0.8, -4
    count = int(n / step)
    positions = origin + np.arange(first, count) * step

    def slabs(size):
        fourier.forget_grid_samples()
        return np.concatenate([fourier.fourier_resample_axis(spectrum, axis, positions[s:s + size], n,
                                                             half=(axis == 2), block_bytes=4096,
                                                             grid=(origin, step, first + s))
                               for s in range(0, len(positions), size)])

    whole = slabs(len(positions))
    for size in (1, 7):
        np.testing.assert_array_equal(slabs(size), whole)
    with fft.thread_limit(1):
        np.testing.assert_array_equal(slabs(len(positions)), whole)
    fourier.forget_grid_samples()
    unkept = [fourier.fourier_resample_axis(spectrum, axis, positions[s:s + 7], n, half=(axis == 2), block_bytes=4096,
                                            grid=(origin, step, first + s), keep_lines=False)
              for s in range(0, len(positions), 7)]
    assert not fourier._grid_kept  # each slab computed its own rows
    np.testing.assert_array_equal(np.concatenate(unkept), whole)
    inside = fourier.fourier_resample_axis(spectrum, axis, positions[4:10], n, half=(axis == 2), block_bytes=4096,
                                           grid=(origin, step, 0))
    assert not inside.flags.writeable and not inside.flags.owndata
