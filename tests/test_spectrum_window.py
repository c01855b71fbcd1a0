"""Spectral windows against ringing: their values, what they keep, what they remove."""

import numpy as np
import pytest

from fdrender.renderer import fourier, spectrum


@pytest.mark.parametrize("boundary", ["zero", "mirror", "periodic"])
def test_window_none_leaves_the_spectrum_and_the_extension_bit_identical(boundary):
    """window = 'none' (whatever its alpha) gives bit for bit the unwindowed spectrum and extension, for every
    boundary, so the default changes nothing."""
    volume = np.random.default_rng(3).random((9, 10, 7)).astype(np.float32)
    plain = spectrum.compute_spectrum(volume, boundary)
    none = spectrum.compute_spectrum(volume, boundary, window="none", window_alpha=0.3)
    np.testing.assert_array_equal(none.data, plain.data)
    extended, _ = spectrum.preprocess(volume, boundary)
    np.testing.assert_array_equal(spectrum.preprocess(volume, boundary, window="none")[0], extended)


def test_window_values_at_dc_nyquist_and_in_tukeys_flat_band():
    """The window profiles at r = 0, 1/4, 1/2, 3/4 and 1 of Nyquist equal their closed forms (Hann, Hamming, Tukey
    0.5), and Tukey reduces to 'none' at alpha 0 and to Hann at alpha 1."""
    r = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(spectrum.window_profile(r, "none"), 1.0)
    np.testing.assert_allclose(spectrum.window_profile(r, "hann"), [1, 0.8535534, 0.5, 0.1464466, 0], atol=1e-7)
    np.testing.assert_allclose(spectrum.window_profile(r, "hamming"), [1, 0.8652691, 0.54, 0.2147309, 0.08],
                               atol=1e-7)
    # alpha 0.5: flat up to half the band, 0.5 halfway down the taper, 0 at Nyquist
    np.testing.assert_allclose(spectrum.window_profile(r, "tukey", 0.5), [1, 1, 1, 0.5, 0], atol=1e-15)
    np.testing.assert_allclose(spectrum.window_profile(r, "tukey", 0.0), 1.0)  # no taper: 'none'
    np.testing.assert_allclose(spectrum.window_profile(r, "tukey", 1.0), spectrum.window_profile(r, "hann"))


@pytest.mark.parametrize("n", [8, 9])
def test_window_per_bin_is_even_in_f_and_the_half_axis_agrees(n):
    """The per-bin window is even in frequency, its half-axis form is the first n/2 + 1 bins of the full one, and
    only an even length reaches Nyquist, where Hann is 0."""
    full = spectrum.spectral_window(n, "hann")
    np.testing.assert_array_equal(full, full[-np.arange(n) % n])  # w(-f) = w(f)
    np.testing.assert_array_equal(spectrum.spectral_window(n, "hann", half=True), full[: n // 2 + 1])
    # an even length reaches Nyquist (r = 1) in its last half bin; an odd one stops at (n - 1) / n
    last = spectrum.window_profile(np.array([(n - n % 2) / n]), "hann")[0]
    assert full[n // 2] == pytest.approx(last, abs=1e-15) and (last == 0) == (n % 2 == 0)


def test_a_cosine_in_tukeys_flat_band_comes_back_unchanged():
    """3 cycles in 32 samples is r = 0.1875 of Nyquist, inside the flat band r < 1 - alpha = 0.5."""
    z, y, x = np.meshgrid(*(np.arange(n) for n in (8, 12, 32)), indexing="ij")
    volume = np.cos(2 * np.pi * 3 * x / 32 + 0.4) * (1 + 0.5 * np.cos(2 * np.pi * y / 12))
    windowed = spectrum.compute_spectrum(volume, "periodic", "float64", window="tukey", window_alpha=0.5)
    np.testing.assert_allclose(windowed.data, np.fft.rfftn(volume), atol=1e-10 * volume.size)
    extended, _ = spectrum.preprocess(volume, "periodic", window="tukey", window_alpha=0.5)
    np.testing.assert_allclose(extended, volume, atol=1e-12)
    # the same cosine at r = 0.875, in the taper, is attenuated by the taper's value there
    fast = np.cos(2 * np.pi * 14 * x / 32)
    extended, _ = spectrum.preprocess(fast, "periodic", window="tukey", window_alpha=0.5)
    gain = spectrum.window_profile(np.array([0.875]), "tukey", 0.5)[0]
    np.testing.assert_allclose(extended, gain * fast, atol=1e-12)


@pytest.mark.parametrize("shape", [(9, 10, 11), (8, 12, 10), (7, 9, 13)])
@pytest.mark.parametrize("window", ["hann", "hamming", "tukey"])
def test_windowed_spectra_of_odd_and_even_lengths_stay_real(shape, window):
    """The windowed full spectrum's inverse is real, equals the windowed extension the spatial filters
    sample, and its half is what compute_spectrum caches."""
    volume = np.random.default_rng(sum(shape)).random(shape)
    extended, _ = spectrum.preprocess(volume, "zero", window=window, window_alpha=0.3)
    plain, _ = spectrum.preprocess(volume, "zero")
    gains = [spectrum.spectral_window(n, window, 0.3) for n in plain.shape]
    full = np.fft.fftn(plain) * gains[0][:, None, None] * gains[1][None, :, None] * gains[2][None, None, :]
    inverse = np.fft.ifftn(full)
    assert np.abs(inverse.imag).max() < 1e-14
    np.testing.assert_allclose(extended, inverse.real, atol=1e-13)
    cached = spectrum.compute_spectrum(volume, "zero", "float64", window=window, window_alpha=0.3)
    np.testing.assert_allclose(cached.data, full[..., : plain.shape[2] // 2 + 1], atol=1e-12 * volume.size)


def cube_slice_at_half_samples(window: str, boundary: str = "zero") -> np.ndarray:
    """The slice through the middle of a hard-edged 10^3 cube (value 1) in a 20^3 volume, resampled
    as a render does (along k by the DFT, in the slice by phase ramps) half a sample off the grid in
    all three axes, where the sinc interpolant rings most."""
    volume = np.zeros((20, 20, 20))
    volume[5:15, 5:15, 5:15] = 1.0
    spec = spectrum.compute_spectrum(volume, boundary, "float64", window=window)
    nz, ny, nx = spec.padded_shape
    slices = fourier.fourier_resample_axis(spec.data, 0, np.array([spec.offset[0] + 9.5]), nz)
    return fourier.fourier_zoom_shift(slices, (ny, nx), (ny, nx), np.array([[0.5, 0.5]]))[0]


# overshoot above 1 and undershoot below 0, relative to the edge height 1 (measured: none 0.380 /
# 0.160, hann 0.0177 / 0.0094, hamming 0.0095 / 0.0027, tukey(0.5) 0.161 / 0.086)
RINGING = {"none": (0.38, 0.16), "hann": (0.018, 0.0094), "hamming": (0.0095, 0.0027), "tukey": (0.161, 0.086)}


@pytest.mark.parametrize("window", ["none", "hann", "hamming", "tukey"])
def test_windows_reduce_the_ringing_of_a_hard_edged_cube(window):
    """The over- and undershoot of a hard-edged cube's slice resampled half a sample off the grid match the measured
    values per window within 5 %, and every window cuts the unwindowed overshoot below 45 % and undershoot below 55
    %."""
    image = cube_slice_at_half_samples(window)
    overshoot, undershoot = image.max() - 1.0, -image.min()
    want_over, want_under = RINGING[window]
    assert overshoot == pytest.approx(want_over, rel=0.05)
    assert undershoot == pytest.approx(want_under, rel=0.05)
    if window != "none":  # the point of a window: at most 45 % of the unwindowed overshoot, 55 % of its undershoot
        assert overshoot < 0.45 * RINGING["none"][0] and undershoot < 0.55 * RINGING["none"][1]
