"""Boundary handling and the 3D spectrum of a volume (computed once, view independent), and its inverse a run of
planes at a time."""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.fft

from fdrender.backend import fft
from fdrender.scene import WINDOWS

# The least zero padding per axis (split over both ends) that keeps a volume apart from its periodic
# replicas: the sinc interpolant then passes from the data to its neighbour through background.
_MIN_ZERO_PAD = 4


# What frames derive from prepared data and reuse (iso's interpolant, the data's steepest gradient, the skip
# bounds): per name, the last data's value, held by a weak reference to that data (see kept)
_KEPT: dict = {}


def kept(data, name: str, key, compute):
    """compute() for `data`, kept under `name` while that data lives: a frame's stages and an orbit's frames
    share it. One entry per name, the last data's; other data, or another `key` (the settings it depends on),
    computes it anew."""
    entry = _KEPT.get(name)
    if entry is not None and entry[0]() is data and entry[1] == key:
        return entry[2]
    value = compute()
    _KEPT[name] = (weakref.ref(data), key, value)
    return value


@dataclass(frozen=True)
class Spectrum:
    """The rfftn of a preprocessed volume and where the original voxels sit inside it.

    data : (n'z, n'y, n'x // 2 + 1) complex, unnormalised, half spectrum along x (the last axis).
    padded_shape : (n'z, n'y, n'x), the real shape of the preprocessed volume.
    offset : (z, y, x) index in the preprocessed volume of the original voxel (0, 0, 0).
    shape : (nz, ny, nx) of the original volume.
    """

    data: np.ndarray
    padded_shape: tuple[int, int, int]
    offset: tuple[int, int, int]
    shape: tuple[int, int, int]


def _zero_pads(n: int) -> tuple[int, int]:
    total = fft.next_fast_length(n + _MIN_ZERO_PAD) - n
    return total // 2, total - total // 2


def axis_boundaries(boundary: str | Sequence[str]) -> tuple[str, str, str]:
    """The boundary of each array axis (z, y, x): a scene's one mode for all, or its (x, y, z) list reversed."""
    if isinstance(boundary, str):
        return (boundary,) * 3
    if len(boundary) != 3:
        raise ValueError(f"boundary needs one mode or three (x, y, z), got {boundary!r}")
    return tuple(boundary)[::-1]


def _extended_length(n: int, boundary: str) -> int:
    if boundary == "zero":
        return n + sum(_zero_pads(n))
    if boundary == "mirror":
        return 2 * n - 2 if n > 2 else n
    if boundary == "periodic":
        return n
    raise ValueError(f"unknown boundary {boundary!r}")


def extended_shape(shape: tuple[int, ...], boundary: str | Sequence[str]) -> tuple[int, ...]:
    """The shape `preprocess` gives a volume of (z, y, x) `shape`, known before anything is allocated."""
    return tuple(_extended_length(n, b) for n, b in zip(shape, axis_boundaries(boundary), strict=True))


def memory_needed(shape: tuple[int, int, int], boundary: str | Sequence[str], precision: str) -> tuple[int, int]:
    """(bytes of the half spectrum, peak bytes while computing it) for a (z, y, x) volume of `shape`.

    The peak counts the loaded volume (as read, and converted), the extended volume, its half spectrum,
    the FFT's own buffers and the copy the plan's output is taken from.
    """
    itemsize = np.dtype(precision).itemsize
    extended = extended_shape(tuple(shape), boundary)
    half = math.prod(extended[:-1]) * (extended[-1] // 2 + 1) * 2 * itemsize
    return half, math.prod(shape) * 8 * 2 + math.prod(extended) * itemsize * 6


def window_profile(r: np.ndarray, window: str, alpha: float = 0.5) -> np.ndarray:
    """The window's gain at r = |f| / f_Nyquist in [0, 1]: 1 at DC, falling towards Nyquist.

    window : {'none', 'hann', 'hamming', 'tukey'}
        'hann' 0.5 + 0.5 cos(pi r) (0 at Nyquist); 'hamming' 0.54 + 0.46 cos(pi r) (0.08 at Nyquist);
        'tukey' flat for r < 1 - alpha, then a cosine taper to 0 at Nyquist (alpha 0 is 'none',
        alpha 1 is 'hann').
    """
    r = np.abs(np.asarray(r, dtype=np.float64))
    if window == "none":
        return np.ones_like(r)
    if window == "hann":
        return 0.5 + 0.5 * np.cos(np.pi * r)
    if window == "hamming":
        return 0.54 + 0.46 * np.cos(np.pi * r)
    if window == "tukey":
        if alpha <= 0:
            return np.ones_like(r)
        taper = np.clip((r - (1 - alpha)) / alpha, 0, 1)
        return 0.5 + 0.5 * np.cos(np.pi * taper)
    raise ValueError(f"unknown window {window!r} (expected one of {WINDOWS})")


def spectral_window(n: int, window: str, alpha: float = 0.5, half: bool = False) -> np.ndarray:
    """The window's gain for each bin of a length-n axis, numpy order; half: bins 0..n//2 (rfft axis).

    A function of |f| only, so the window is even in f: a Hermitian spectrum stays Hermitian and a real
    signal real. An even n's Nyquist bin (+n/2 and -n/2 at once) gets the gain at r = 1, the same for
    both halves; an odd n has no Nyquist bin, its last bins sit at r = (n - 1) / n.
    """
    bins = np.arange(n // 2 + 1) if half else np.fft.fftfreq(n, d=1.0 / n)
    return window_profile(2 * np.abs(bins) / n, window, alpha)


def _apply_window(data: np.ndarray, shape: tuple[int, int, int], window: str, alpha: float) -> None:
    """Multiply an rfftn's (n'z, n'y, n'x // 2 + 1) bins by the separable window, in place.

    One axis at a time, so no array the size of the spectrum is allocated beside it.
    """
    dtype = data.real.dtype
    data *= spectral_window(shape[0], window, alpha).astype(dtype)[:, None, None]
    data *= spectral_window(shape[1], window, alpha).astype(dtype)[None, :, None]
    data *= spectral_window(shape[2], window, alpha, half=True).astype(dtype)[None, None, :]


def _window_planes(planes: np.ndarray, gains: np.ndarray) -> np.ndarray:
    """Every (a, b) plane of a real (S, a, b) array low-passed by gains over its (a, b // 2 + 1) bins."""
    spectra = np.empty(planes.shape[:2] + (planes.shape[2] // 2 + 1,), dtype=np.result_type(planes.dtype, np.complex64))
    for index, plane in enumerate(planes):  # fft has no batched forward 2D transform; its plan is reused
        spectra[index] = fft.rfftn(np.ascontiguousarray(plane))
    spectra *= gains.astype(planes.dtype)
    return fft.irfft2(spectra, planes.shape[1:])


def _window_volume(extended: np.ndarray, window: str, alpha: float) -> np.ndarray:
    """The extended volume low-passed by the window: what the windowed spectrum transforms back to.

    fft offers a forward rfftn and a batched inverse 2D real FFT, so the separable window goes in two
    passes of 2D transforms: (y, x) on every z plane, then z alone on the (z, x) planes of every y.
    """
    nz, ny, nx = extended.shape
    gains_yx = spectral_window(ny, window, alpha)[:, None] * spectral_window(nx, window, alpha, half=True)[None, :]
    windowed = _window_planes(extended, gains_yx)
    gains_z = np.repeat(spectral_window(nz, window, alpha)[:, None], nx // 2 + 1, axis=1)
    windowed = _window_planes(windowed.transpose(1, 0, 2), gains_z).transpose(1, 0, 2)
    return np.ascontiguousarray(windowed, dtype=extended.dtype)


def preprocess(volume: np.ndarray, boundary: str | Sequence[str], pad_value: float = 0.0, *, window: str = "none",
               window_alpha: float = 0.5) -> tuple[np.ndarray, tuple[int, int, int]]:
    """Extend the volume for its boundary mode; returns the array and the offset of voxel (0, 0, 0).

    boundary : {'periodic', 'zero', 'mirror'}, or a sequence of them in (x, y, z) order (one per axis)
        'periodic' keeps the volume as one period; 'zero' pads with the background `pad_value` to an
        FFT-friendly length so replicas are separated; 'mirror' appends the whole-sample symmetric extension (length 2n - 2),
        which removes the jump between periods (the paper's rho_ml_ext).
    window : {'none', 'hann', 'hamming', 'tukey'}
        Low-pass the extended volume by this spectral window (see `spectral_window`; `window_alpha` is
        Tukey's tapered fraction), so the spatial filters sample the same data `compute_spectrum`
        transforms. 'none' returns the extension untouched.
    """
    extended, offset = volume, [0, 0, 0]
    for axis, (n, mode) in enumerate(zip(volume.shape, axis_boundaries(boundary), strict=True)):
        if mode == "zero":
            pads = [(0, 0)] * volume.ndim
            pads[axis] = _zero_pads(n)
            extended, offset[axis] = np.pad(extended, pads, constant_values=pad_value), pads[axis][0]
        elif mode == "mirror":
            if n > 2:
                inner = np.flip(np.take(extended, np.arange(1, n - 1), axis=axis), axis=axis)
                extended = np.concatenate([extended, inner], axis=axis)
        elif mode != "periodic":
            raise ValueError(f"unknown boundary {mode!r}")
    offset = tuple(offset)
    if window != "none":
        extended = _window_volume(extended, window, window_alpha)
    return extended, offset


def compute_spectrum(volume: np.ndarray, boundary: str | Sequence[str], precision: str = "float32", pad_value: float = 0.0, *,
                     window: str = "none", window_alpha: float = 0.5) -> Spectrum:
    """Preprocess the (z, y, x) volume and take its 3D real FFT in the requested precision.

    window, window_alpha : a separable low-pass against ringing (see `spectral_window`), applied once
    here so the cached spectrum holds it; 'none' leaves the spectrum as the FFT gives it.
    """
    extended, offset = preprocess(np.asarray(volume, dtype=precision), boundary, pad_value)
    data = fft.rfftn(np.ascontiguousarray(extended))
    if window != "none":
        _apply_window(data, extended.shape, window, window_alpha)
    return Spectrum(data=data, padded_shape=extended.shape, offset=offset, shape=volume.shape)


# Bytes of the spectrum read and inverse-transformed along z at a time (_along_z): the analyses of a spectrum
# (the data's steepest gradient, "auto" integration's sample rays, the skip bounds) hold one array the spectrum's
# size, the z inverse, not the several a whole-volume inverse FFT makes.
_CHUNK_BYTES = 16 << 20


def _along_z(spec, odd: bool) -> np.ndarray:
    """The spectrum inverse-transformed along z (unnormalised), at the grid's planes m or (odd) at m + 1/2, the
    fine grid's odd planes; a few y rows of the (mapped) spectrum at a time, into one array the spectrum's size.

    At m + 1/2 each signed bin k turns by exp(i pi k / n), and an even n's Nyquist pair, split as the interpolant
    splits it, cancels: the same planes as the 2n-point inverse of the zero-padded axis (_fine_axis), half of them."""
    data = spec.data
    nz, ny = data.shape[0], data.shape[1]
    out = np.empty(data.shape, dtype=np.result_type(data.dtype, np.complex64))
    turn = None
    if odd:
        bins = np.fft.fftfreq(nz, 1.0 / nz)
        turn = np.exp(1j * np.pi * bins / nz).astype(out.dtype)
        if nz % 2 == 0:
            turn[nz // 2] = 0
    rows = max(1, _CHUNK_BYTES // max(1, nz * data.shape[2] * out.itemsize))
    for start in range(0, ny, rows):
        block = np.asarray(data[:, start:start + rows], dtype=out.dtype)
        if turn is not None:
            block = block * turn[:, None, None]
        out[:, start:start + rows] = scipy.fft.ifft(block, axis=0, norm="forward", workers=fft.THREADS)
    return out


def inverse_planes(spec, planes: int, odd: bool = False, fine: bool = False):
    """(start, values) per run of `planes` z planes of the interpolant, normalised: at the grid's planes or (odd)
    half a voxel beyond each (_along_z), on the grid's y and x samples or (fine) on the grid twice as fine."""
    nz, ny, nx = spec.padded_shape
    scale = 1.0 / (nz * ny * nx)  # the spectrum is unnormalised; the inverses here are not normalised
    workers = fft.THREADS  # scipy's FFTs in threads (numpy's are serial); once per spectrum
    along = _along_z(spec, odd)
    for start in range(0, nz, planes):
        block = along[start:start + planes]
        if fine:
            block = scipy.fft.ifft(_fine_axis(block, 1, ny), axis=1, norm="forward", workers=workers)
            # the half axis x: bins 0 .. nx//2 of nx to bins 0 .. nx of 2nx (an even nx's Nyquist halved: its twin
            # at -nx/2 is implicit in the inverse rFFT)
            half = np.zeros(block.shape[:2] + (nx + 1,), dtype=block.dtype)
            half[..., :nx // 2 + 1] = block
            if nx % 2 == 0:
                half[..., nx // 2] /= 2
            values = scipy.fft.irfft(half, 2 * nx, axis=2, norm="forward", workers=workers)
        else:
            block = scipy.fft.ifft(block, axis=1, norm="forward", workers=workers)
            values = scipy.fft.irfft(block, nx, axis=2, norm="forward", workers=workers)
        values *= scale
        yield start, values


def _fine_axis(spectrum: np.ndarray, axis: int, n: int) -> np.ndarray:
    """Zero-pad a full (complex, numpy order) spectral axis from n to 2n bins, an even n's Nyquist split."""
    shape = list(spectrum.shape)
    shape[axis] = 2 * n
    out = np.zeros(shape, dtype=spectrum.dtype)
    low, high = (n + 1) // 2, n // 2  # bins 0 .. low-1 and -high .. -1 (even n: bin n/2 is split below)

    def at(array, index):
        return (slice(None),) * axis + (index,)

    out[at(out, slice(0, low))] = spectrum[at(spectrum, slice(0, low))]
    out[at(out, slice(2 * n - high, 2 * n))] = spectrum[at(spectrum, slice(n - high, n))]
    if n % 2 == 0:
        nyquist = spectrum[at(spectrum, slice(n // 2, n // 2 + 1))]
        out[at(out, slice(n // 2, n // 2 + 1))] = nyquist / 2
        out[at(out, slice(3 * n // 2, 3 * n // 2 + 1))] = nyquist / 2
    return out
