"""FFT plumbing: fast lengths, which library transforms what, the plan cache, wisdom as plain data."""

import numpy as np
import pytest

from fdrender.backend import fft
from fdrender.io.cache import SpectrumCache


def test_next_fast_length_is_the_smallest_7_smooth_length():
    """next_fast_length(n) is the smallest length >= n whose only prime factors are 2, 3, 5 and 7, checked by brute
    force for n below 600."""
    def smooth(m):
        for p in (2, 3, 5, 7):
            while m % p == 0:
                m //= p
        return m == 1

    for n in range(1, 600):
        want = next(m for m in range(n, 2 * n + 2) if smooth(m))
        assert fft.next_fast_length(n) == want


# irfft2's two libraries: FFTW's plans (every size, as beyond POCKETFFT_LARGEST) and numpy's pocketfft (the default)
BACKENDS = pytest.mark.parametrize("largest", [0, fft.POCKETFFT_LARGEST], ids=["fftw", "pocketfft"])


def test_plan_and_buffer_caches_keep_only_the_recent_ones(monkeypatch):
    """After transforms of twice as many sizes as the caches hold, FFTW's plan cache and pocketfft's buffers each
    hold exactly _MAX_PLANS, so memory stays bounded across many views."""
    for largest, cache in ((0, fft._plans), (fft.POCKETFFT_LARGEST, fft._buffers)):
        monkeypatch.setattr(fft, "POCKETFFT_LARGEST", largest)
        for n in range(8, 8 + 2 * fft._MAX_PLANS):
            fft.irfft2(np.zeros((1, n, n // 2 + 1), np.complex64), (n, n))
        assert len(cache) == fft._MAX_PLANS


def test_wisdom_round_trips_and_rejects_garbage():
    """Exported FFTW wisdom imports again, while a truncated copy and arbitrary bytes are refused (restore_wisdom
    returns False) rather than raising."""
    blob = fft.wisdom()
    assert fft.restore_wisdom(blob)
    assert not fft.restore_wisdom(blob[:-1])
    assert not fft.restore_wisdom(b"not wisdom")


def test_wisdom_is_kept_in_the_cache_directory(tmp_path):
    """The cache keeps the process's wisdom byte for byte in its folder and reads it back; a garbage wisdom file
    warns 'malformed FFTW wisdom' and is removed."""
    cache = SpectrumCache(tmp_path)
    fft.irfft2(np.zeros((1, 30, 16), np.complex64), (30, 30))
    cache.keep_wisdom()
    assert cache.wisdom_path.read_bytes() == fft.wisdom()
    cache.restore_wisdom()  # and reads back without complaint
    cache.wisdom_path.write_bytes(b"garbage")
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cache.restore_wisdom()
    assert any("malformed FFTW wisdom" in str(w.message) for w in caught)
    assert not cache.wisdom_path.exists()


@BACKENDS
@pytest.mark.parametrize("dtype, tol", [(np.complex64, 1e-6), (np.complex128, 1e-14)])
@pytest.mark.parametrize("shape, cols", [((40, 64), 5), ((33, 45), 4), ((8, 10), 1)])
def test_irfft2_of_a_narrow_spectrum_is_the_zero_padded_inverse(monkeypatch, largest, dtype, tol, shape, cols):
    """Columns beyond the given ones are zero: two 1D passes equal the full 2D inverse, call after call
    (the c2r pass must keep the zero columns of its input), with either library."""
    monkeypatch.setattr(fft, "POCKETFFT_LARGEST", largest)
    rng = np.random.default_rng(sum(shape) + cols)
    for _ in range(2):
        narrow = (rng.normal(size=(3, shape[0], cols)) + 1j * rng.normal(size=(3, shape[0], cols))).astype(dtype)
        full = np.zeros((3, shape[0], shape[1] // 2 + 1), dtype)
        full[..., :cols] = narrow
        got = fft.irfft2(narrow, shape)
        want = np.fft.irfft2(full, s=shape)
        assert got.dtype == np.finfo(dtype).dtype and got.shape == (3, *shape)
        assert np.abs(got - want).max() <= tol * np.abs(want).max()
        np.testing.assert_allclose(fft.irfft2(full, shape), want, rtol=0, atol=tol * np.abs(want).max())


@BACKENDS
def test_irfft2_of_spectra_of_one_shape_at_alternating_widths(monkeypatch, largest):
    """Narrow spectra of one shape at widths 3, 9 and 3 again, each called twice: each is its zero-padded
    inverse, so no width's live columns leave anything in the zero columns another width's inverse reads."""
    monkeypatch.setattr(fft, "POCKETFFT_LARGEST", largest)
    rng = np.random.default_rng(11)
    shape = (24, 30)
    for cols in (3, 9, 3, 9):
        narrow = rng.normal(size=(2, shape[0], cols)) + 1j * rng.normal(size=(2, shape[0], cols))
        full = np.zeros((2, shape[0], shape[1] // 2 + 1), np.complex128)
        full[..., :cols] = narrow
        np.testing.assert_allclose(fft.irfft2(narrow, shape), np.fft.irfft2(full, s=shape), rtol=0, atol=1e-13)


@pytest.mark.skipif(fft.THREADS < 2, reason="one FFT thread: nothing to cap")
@BACKENDS
def test_thread_limit_gives_the_same_transform(monkeypatch, largest):
    """A frame that composites in its own thread caps the FFTs' threads (pipeline): the capped transforms give the
    same bits as the others (neither library's thread count changes them), and FFTW keeps the capped plans apart."""
    monkeypatch.setattr(fft, "POCKETFFT_LARGEST", largest)
    spectra = np.fft.rfft2(np.random.default_rng(3).normal(size=(8, 270, 270))).astype(np.complex64)
    with fft.thread_limit(1):
        capped = fft.irfft2(spectra.copy(), (270, 270))
        assert fft.threads_for(10**9) == 1
    free = fft.irfft2(spectra.copy(), (270, 270))
    assert fft.threads_for(10**9) == fft.THREADS
    if largest == 0:
        assert {key[-1] for key in fft._plans if key[0] == "irfftn"} >= {1, fft.THREADS}
    np.testing.assert_array_equal(capped, free)


def test_pocketfft_bits_do_not_depend_on_the_batch_the_rows_or_the_narrow_form():
    """A slice's pocketfft inverse is the same bits alone or in any batch, whether its spectrum comes narrow or
    zero-padded to full width, and irfft2_rows gives irfft2's bits at the rows asked for: so the slab budget,
    the pruned transforms and the caller's choice of form change no bit of a frame."""
    rng = np.random.default_rng(5)
    shape, cols = (270, 405), 70
    narrow = (rng.normal(size=(8, shape[0], cols)) + 1j * rng.normal(size=(8, shape[0], cols))).astype(np.complex64)
    full = np.zeros((8, shape[0], shape[1] // 2 + 1), np.complex64)
    full[..., :cols] = narrow
    batch = fft.irfft2(narrow.copy(), shape)
    for s in range(8):
        np.testing.assert_array_equal(fft.irfft2(narrow[s:s + 1].copy(), shape)[0], batch[s])
    np.testing.assert_array_equal(fft.irfft2(narrow[2:5].copy(), shape), batch[2:5])
    np.testing.assert_array_equal(fft.irfft2(full, shape), batch)
    slices, rows = np.array([0, 3, 3, 7]), np.array([0, 5, 269, 100])
    out = np.full((8, *shape), np.float32(7))
    fft.irfft2_rows(narrow.copy(), shape[1], slices, rows, out)
    np.testing.assert_array_equal(out[slices, rows], batch[slices, rows])
    kept = np.ones((8, shape[0]), bool)
    kept[slices, rows] = False
    assert (out[kept] == 7).all()


def test_irfft2_refuses_an_out_it_could_not_write_into():
    """An out of the wrong shape or type, or not C-contiguous, is refused (a reshaped copy would take the
    result and lose it)."""
    spectra = np.zeros((2, 20, 16), np.complex64)
    for out in (np.zeros((2, 6, 20, 30), np.float32)[:, 0], np.zeros((2, 20, 30)), np.zeros((3, 20, 30), np.float32)):
        with pytest.raises(ValueError, match="irfft2's out must be C-contiguous float32 of shape"):
            fft.irfft2(spectra, (20, 30), out=out)


@BACKENDS
def test_irfft2_refuses_spectra_that_do_not_fit_the_shape(largest, monkeypatch):
    """Spectra whose rows are not the result's M_i, or with more columns than M_j // 2 + 1, are refused by either
    library (FFTW's plans would pad or crop them; pocketfft's passes would read them as another shape)."""
    monkeypatch.setattr(fft, "POCKETFFT_LARGEST", largest)
    for spectra, shape in ((np.zeros((2, 10, 6), np.complex64), (20, 10)), (np.zeros((2, 20, 17), np.complex64),
                                                                           (20, 30))):
        with pytest.raises(ValueError, match="irfft2's spectra must be"):
            fft.irfft2(spectra, shape)


def test_the_backend_loads_pyfftw_without_dask_and_leaves_dask_importable():
    """pyfftw's __init__ imports each interface it finds, dask.array's among them (a quarter of a render's imports);
    fdrender.backend.fft keeps that one out, in a fresh interpreter, and `import dask.array.fft` still works after."""
    import subprocess
    import sys

    code = ("import sys, fdrender.backend.fft as f; print(sorted(m for m in sys.modules if m.split('.')[0] == 'dask'));"
            " import dask.array.fft; print(callable(dask.array.fft.fft_wrap), f.pyfftw.builders.rfftn is not None)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0] == "[]" and out[1] == "True True"
