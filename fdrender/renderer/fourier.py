"""Frequency-domain resampling: the band-limited interpolant along k, slice zoom and sub-pixel shift.

Every function works on an already transformed (unnormalised, numpy-convention) spectrum, as
scipy.ndimage.fourier_shift does. Positions are in samples of the transformed axis. Even-length
Nyquist bins are split half to +n/2 and half to -n/2, so real signals stay real and shifts are exact.
"""

from __future__ import annotations

import collections
import functools
import math
import threading

import numpy as np

from fdrender.backend import fft, parallel


def _signed_frequencies(n: int) -> np.ndarray:
    """Frequencies (cycles per n samples) of the bins of a full length-n spectrum, numpy order."""
    return np.fft.fftfreq(n, d=1.0 / n)


def resample_matrix(n: int, positions: np.ndarray, dtype=np.complex64, derivative: bool = False) -> np.ndarray:
    """E with (E @ X)[s] = band-limited interpolant at positions[s] of the signal whose full spectrum is X.

    The interpolant is the trigonometric polynomial through the n samples (the DFT evaluated at exact,
    non-integer positions): no zero-padding, so no rounding of the number of samples. derivative: its
    derivative per sample instead (derivative theorem: each frequency f times 2 pi i f / n).
    """
    freqs = _signed_frequencies(n)
    x = np.asarray(positions, dtype=np.float64)[:, None]
    matrix = np.exp(2j * np.pi * freqs[None, :] * x / n) / n
    if derivative:
        matrix *= 2j * np.pi * freqs[None, :] / n
    if n % 2 == 0:
        # bin n/2 stands for +n/2 and -n/2 at once: half of each, e^{i pi x}/2 + e^{-i pi x}/2.
        matrix[:, n // 2] = (-np.pi * np.sin(np.pi * x[:, 0]) if derivative else np.cos(np.pi * x[:, 0])) / n
    return matrix.astype(dtype)


def sinc_matrix(n: int, positions: np.ndarray, dtype=np.float32, derivative: bool = False) -> np.ndarray:
    """D with (D @ x)[s] = resample_matrix(n, positions) @ fft(x): the band-limited interpolant at positions[s]
    of the n samples x (periodic), i.e. D[s, m] = the periodic sinc at positions[s] - m, or its derivative.

    Real: the interpolant's frequencies come in +-f pairs (an even n's Nyquist split between them).
    """
    return np.fft.fft(resample_matrix(n, positions, np.complex128, derivative), axis=1).real.astype(dtype)


def _mirror_index(array: np.ndarray, axes: tuple[int, ...]) -> np.ndarray:
    """array[..., -p, ...] over the given spectral axes (p -> -p mod n)."""
    flipped = np.flip(array, axis=axes)
    return np.roll(flipped, 1, axis=axes)


# Slices per matrix product and per batched FFT. BLAS and FFTW round differently for different batch
# sizes, so a fixed count keeps images bit-identical whatever the slab size the memory budget allows.
SLICES_PER_CALL = 8
# Rows per matrix product where the positions are a frame's uniform grid (below CZT_MIN_LENGTH), aligned to the
# grid. A product reads its block of the spectrum whole, so more rows a product read it fewer times: one core,
# S2's 270-long axis, a 4 MiB block, 632 positions: 8 rows 27 ms, 16 22 ms, 32 18 ms, 64 17 ms, all in one
# product 15 ms. A slab or halo that starts or ends inside a product computes its other rows for nothing.
GRID_ROWS = 32


# Uniform positions are resampled by a chirp-z transform (Bluestein) in chunks of resample_chunk(n)
# positions, chunk c always positions [c C, (c + 1) C) of the caller's grid: each position's value is
# computed the same way whatever slab asks for it. CZT_COLUMN_BYTES bounds one batch of columns (one
# FFT plan shape, cache-sized buffers).
CZT_COLUMN_BYTES = 2**20
# Below this length the matrix product is used even on a grid. On a quiet 2-core machine (72 positions a
# call, complex64) BLAS's product was the faster one at every length measured: n = 135, 10 ms against the
# transform's 35 ms; 270, 105 against 187 ms; 400, 343 against 600 ms (the half axis 902 against 824 ms);
# 525, 1.15 against 1.35 s (a 512^3 volume's mapped spectrum). In a frame too: that 512^3 volume's warm frame
# (256^2, zoom 1, sampling 0.5) took 22.7 s with the product against 32.8 s with the transform. The transform
# won (3-6x) only while other work shared the cores with BLAS's threads. Beyond 525 nothing was measured.
CZT_MIN_LENGTH = 1024


# From this length up to CZT_MIN_LENGTH, where a stream's samples fit GRID_SAMPLES_BYTES, a frame's slices are a whole
# number M a period apart (grid_length: methods.Fourier.slice_spacing rounds their spacing down to n / M, the sampling
# distance by 0.4 % on average and 4.5 % at most), and each line's values at all M of them are one FFT of length M of
# its spectrum, ramped to the grid's origin: the product's n multiply-adds a slice per line become ~log M. S2's
# 270-long axis, 660 slices, one core: 0.15-0.19 s against the product's 0.43 s. The frame keeps those samples between
# its slabs where its memory limit holds them (_grid_values).
GRID_FFT_MIN_LENGTH = 128
# What one stream's samples of a frame may take (two are kept: the values and their derivative along k).
GRID_SAMPLES_BYTES = 256 * 2**20
# Lines per FFT call of _grid_samples: S2's frame, one core, 256 at a time 0.19 s, 970 0.24 s, 4096 0.41 s.
GRID_LINES = 256


def grid_length(n: int, spacing: float) -> int | None:
    """M: the samples per period n at the largest spacing n / M <= `spacing` whose length has no prime factor above
    11 (pocketfft's own radices), where a frame's uniform grid is resampled by FFTs; None elsewhere."""
    if not GRID_FFT_MIN_LENGTH <= n < CZT_MIN_LENGTH:
        return None
    length = max(1, math.ceil(n / spacing - 1e-9))
    while not _smooth(length):
        length += 1
    return length


def _smooth(length: int) -> bool:
    for prime in (2, 3, 5, 7, 11):
        while length % prime == 0:
            length //= prime
    return length == 1


def _grid_period(n: int, step: float) -> int | None:
    """M where the grid's step is n / M (to rounding) and its values are FFTs (grid_length), else None."""
    if not GRID_FFT_MIN_LENGTH <= n < CZT_MIN_LENGTH or step == 0:
        return None
    length = round(n / abs(step))
    return length if length >= 1 and abs(length * abs(step) - n) <= 1e-9 * n else None


def resample_chunk(n: int) -> int:
    """Positions per chunk of a frame's uniform grid along an axis of length n: GRID_ROWS below CZT_MIN_LENGTH
    (the matrix product's), else per chirp-z chunk (a multiple of SLICES_PER_CALL, <= 72).

    Transforms of length L >= F + C - 1 (F = n + 1 frequency terms) serve C positions. Larger C costs
    less per position, but a chunk is computed whole for every slab that asks for part of it: at S2's
    default budget (n = 270) a slab holds ~76 slices, and chunks of 144 (L = 420) measured 1.8x faster
    than the matrix product over a frame, chunks of 72 (L = 343) in slabs of 72 2.5x. Callers that
    slab a frame waste least with slabs of whole chunks.
    """
    if n < CZT_MIN_LENGTH:
        return GRID_ROWS
    terms = n + 1
    length = fft.next_fast_length(terms + min(_MAX_CHUNK, max(SLICES_PER_CALL, terms // 2)) - 1)
    return max(SLICES_PER_CALL, min(_MAX_CHUNK, (length - terms + 1) // SLICES_PER_CALL * SLICES_PER_CALL))


_MAX_CHUNK = 72


def fourier_resample_axis(spectrum: np.ndarray, axis: int, positions: np.ndarray, n: int,
                          half: bool = False, block_bytes: int = 2 * 2**20,
                          derivative: bool = False,
                          grid: tuple[float, float, int] | None = None, columns: int | None = None,
                          keep_lines: bool | None = None) -> np.ndarray:
    """Evaluate the band-limited interpolant along `axis` at `positions`; other axes stay spectral.

    Parameters
    ----------
    spectrum : complex array, the unnormalised FFT over all axes of a real signal; may be memory-mapped.
    axis : the axis to resample; it becomes the first axis of the result (length len(positions)).
    positions : sample positions in samples of that axis (any real numbers; the signal is periodic).
    n : the real length of `axis` (needed when it is stored as a half spectrum).
    half : {False, True}. True when `axis` is the half-spectrum axis of an rfftn. The result is then the
        full spectrum of the remaining axes (a real slice has a Hermitian 2D spectrum).
    derivative : {False, True}. True: the interpolant's derivative along `axis` (per sample) instead.
    block_bytes : how much of the spectrum is read at a time. The spectrum is read once per call; the
        products within are SLICES_PER_CALL rows each, so the result does not depend on len(positions).
        Each block is read by every product: blocks that stay in cache made S1's resampling 1.6x faster
        on one core (135^3, 632 positions: 0.11 s with 32 MiB blocks, 0.07 s with 2 MiB).
    grid : (origin, step, first), or None. positions[s] = origin + (first + s) step: the positions are
        samples first.. of a uniform grid (a frame's slices). The values are then a chirp-z transform
        in chunks aligned to that grid, at origin + index * step exactly, independent of which and how
        many of the grid's positions a call asks for. None: the matrix product at `positions`.
    columns : int, or None (all). Only the first `columns` entries of the last remaining axis, e.g. a
        half spectrum of the slices where `half` makes the result a full one (what an inverse rFFT reads).
    keep_lines : whether the matrix product keeps the spectrum's lines for the next calls (_lines, up to
        KEPT_LINES_BYTES; None: where the spectrum is in memory, not mapped), or a grid of FFTs its samples
        (_grid_values, up to GRID_SAMPLES_BYTES; None: kept); the same bits either way.

    Returns
    -------
    (len(positions), *remaining axes) complex: the slices, spatial along `axis`, spectral in the others
    (the last remaining axis cut to `columns`).
    """
    count = len(positions)
    if grid is not None and count:
        origin, step, first = float(grid[0]), float(grid[1]), int(grid[2])
        expected = origin + (first + np.arange(count)) * step
        if not np.allclose(positions, expected, rtol=0, atol=1e-9 * max(1.0, np.abs(expected).max())):
            raise ValueError(f"positions are not samples {first}.. of the grid origin {origin} + index * {step}")
        if n >= CZT_MIN_LENGTH:
            return _resample_chirp_z(spectrum, axis, (origin, step, first, count), n, half, block_bytes,
                                     derivative)[..., :columns]
        period = _grid_period(n, step)
        if period is not None:
            return _grid_values(spectrum, axis, n, half, columns, derivative, (origin, step, first, count), period,
                                block_bytes, keep_lines is not False)
        # products of GRID_ROWS rows aligned to the grid, at origin + index * step: BLAS rounds a row by the
        # product's row count, so each row is always computed in the same product whatever slab asks for it
        unit = GRID_ROWS
        first_row = first // unit * unit
        rows = origin + np.arange(first_row, ((first + count - 1) // unit + 1) * unit) * step
        skip = first - first_row
    else:
        unit = SLICES_PER_CALL
        rows = np.pad(np.asarray(positions, dtype=np.float64), (0, -count % unit), mode="edge")
        skip = 0
    others = [a for a in range(spectrum.ndim) if a != axis]
    last = others[-1]
    kept = spectrum.shape[last] if columns is None else min(int(columns), spectrum.shape[last])
    rest = tuple(spectrum.shape[a] for a in others[:-1]) + (kept,)
    # The product runs in the spatial domain along the axis: x_m = the inverse FFT of each line (the
    # samples, still spectral in the other axes), then sum_m x_m D(position - m) with D the interpolant's
    # periodic sinc (or its derivative), which is real, where the spectral form's e^{2 pi i f x / n} is
    # complex: a real matrix times complex columns, half the arithmetic of the complex product.
    kernel = sinc_matrix(n, rows, np.finfo(spectrum.dtype).dtype, derivative)
    out = np.empty((count,) + rest, dtype=spectrum.dtype)
    for start, stop, samples, shape in _lines(spectrum, axis, n, half, kept, block_bytes, keep_lines):
        terms = samples.view(kernel.dtype)  # (n, 2 columns): real and imaginary parts side by side
        for row in range(0, len(rows), unit):
            lo, hi = max(row, skip), min(row + unit, skip + count)  # the product's rows the caller asked for
            if lo < hi:
                product = (kernel[row:row + unit] @ terms).view(spectrum.dtype).reshape((unit,) + shape)
                out[lo - skip:hi - skip, start:stop] = product[lo - row:hi - row]
    return out


# The frame's grid samples (_grid_samples): a stream's key -> its (M, ...) values, the latest two streams.
_grid_kept: collections.OrderedDict[tuple, np.ndarray] = collections.OrderedDict()
_grid_lock = threading.Lock()


def forget_grid_samples() -> None:
    """Drop the kept grid samples (a frame's end: the next frame's grid is another)."""
    with _grid_lock:
        _grid_kept.clear()


def grid_samples_bytes(spectrum: np.ndarray, axis: int, n: int, columns: int | None, step: float) -> int | None:
    """The bytes of one stream's grid samples (_grid_samples) at this step, or None where the grid is not FFTs'."""
    period = _grid_period(n, step)
    if period is None:
        return None
    others = [a for a in range(spectrum.ndim) if a != axis]
    kept = spectrum.shape[others[-1]] if columns is None else min(int(columns), spectrum.shape[others[-1]])
    return period * math.prod(spectrum.shape[a] for a in others[:-1]) * kept * spectrum.dtype.itemsize


def _grid_values(spectrum: np.ndarray, axis: int, n: int, half: bool, columns: int | None, derivative: bool,
                 grid: tuple[float, float, int, int], period: int, block_bytes: int, keep: bool) -> np.ndarray:
    """fourier_resample_axis on a grid of step +-n / M: the rows first .. first + count - 1 (modulo M: the grid is
    periodic) of _grid_samples, kept for the frame's other slabs where `keep` and one stream's M rows take at most
    GRID_SAMPLES_BYTES (read-only views then), else computed for these rows alone: the same bits either way."""
    origin, step, first, count = grid
    rows = np.arange(first, first + count) % period
    if not keep or grid_samples_bytes(spectrum, axis, n, columns, step) > GRID_SAMPLES_BYTES:
        return _grid_samples(spectrum, axis, n, half, columns, derivative, origin, step, period, block_bytes, rows)
    key = (id(spectrum), spectrum.shape, spectrum.dtype.str, axis, n, half, columns, derivative, origin, step)
    with _grid_lock:
        samples = _grid_kept.get(key)
        if samples is not None:
            _grid_kept.move_to_end(key)
    if samples is None:
        samples = _grid_samples(spectrum, axis, n, half, columns, derivative, origin, step, period, block_bytes,
                                np.arange(period))
        samples.flags.writeable = False
        with _grid_lock:
            _grid_kept[key] = samples
            while len(_grid_kept) > 2:  # a frame's streams: the values and their derivative along k
                _grid_kept.popitem(last=False)
    if 0 <= first and first + count <= period:
        return samples[first:first + count]
    return np.take(samples, rows, axis=0)  # a halo around the period


def _grid_samples(spectrum: np.ndarray, axis: int, n: int, half: bool, columns: int | None, derivative: bool,
                  origin: float, step: float, period: int, block_bytes: int, rows: np.ndarray) -> np.ndarray:
    """(len(rows), *remaining axes): row r (of 0 .. M - 1) the interpolant (or its derivative) at origin + r step,
    step = +-n / M.

    Each line's value there is sum_f c_f e^{2 pi i f (origin + r step) / n} (c_f its spectrum's bins / n, an even n's
    Nyquist bin half at +n/2 and half at -n/2, times 2 pi i f / n for the derivative): with P_{f mod M} =
    c_f e^{2 pi i f origin / n} (bins that meet there added) it is sum_b P_b e^{+-2 pi i b r / M}, the unnormalised
    inverse (step > 0) or forward (step < 0) DFT of length M, each line's whichever rows are asked for."""
    others = [a for a in range(spectrum.ndim) if a != axis]
    kept = spectrum.shape[others[-1]] if columns is None else min(int(columns), spectrum.shape[others[-1]])
    src, dst, factor = _grid_terms(n, period, origin, derivative)
    first = np.unique(dst, return_index=True)[1]
    rest = np.setdiff1d(np.arange(len(dst)), first)
    ramp = factor.astype(spectrum.dtype)
    every = len(rows) == period and bool(np.all(rows == np.arange(period)))
    out = np.empty((len(rows),) + tuple(spectrum.shape[a] for a in others[:-1]) + (kept,), dtype=spectrum.dtype)
    flat = out.reshape(len(rows), -1)
    per_index = flat.shape[1] // max(1, out.shape[1])
    ranges = _block_ranges(spectrum, axis, block_bytes)
    transform = np.fft.ifft if step > 0 else np.fft.fft
    norm = "forward" if step > 0 else "backward"  # neither scaled

    def blocks(part: slice) -> None:
        # lines GRID_LINES at a time, made contiguous along k (pocketfft's fastest layout), the spectrum's bins
        # ramped into their DFT bins and the rest zero, transformed, and the rows asked for written out
        lanes = np.empty((GRID_LINES, period), dtype=spectrum.dtype)
        for start, stop in ranges[part]:
            lines = _frequency_block(spectrum, axis, n, half, kept, start, stop).reshape(n, -1)
            for column in range(0, lines.shape[1], GRID_LINES):
                width = min(GRID_LINES, lines.shape[1] - column)
                padded = lanes[:width]
                padded[...] = 0
                chunk = lines[:, column:column + width]
                padded[:, dst[first]] = (chunk[src[first]] * ramp[first, None]).T
                if len(rest):
                    np.add.at(padded.T, dst[rest], chunk[src[rest]] * ramp[rest, None])
                values = transform(padded, axis=1, norm=norm)
                at = start * per_index + column
                flat[:, at:at + width] = values.T if every else values[:, rows].T

    # a frame's first call comes while compositing waits for its first slices: every core
    parallel.split(blocks, len(ranges), fft.threads_for(flat.size))
    return out


def _grid_terms(n: int, period: int, origin: float, derivative: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """_grid_samples' terms: (spectrum bin, bin of the length-M DFT, factor c_f / X_f e^{2 pi i f origin / n})."""
    freqs = _signed_frequencies(n).astype(np.int64)
    src = np.arange(n)
    weight = np.ones(n)
    if n % 2 == 0:
        freqs[n // 2] = n // 2  # bin n/2 stands for +n/2 and -n/2 at once: half of each
        freqs, src, weight = np.append(freqs, -n // 2), np.append(src, n // 2), np.append(weight, 0.5)
        weight[n // 2] = 0.5
    factor = weight * _phase(freqs * origin / n) / n
    if derivative:
        factor = factor * (2j * np.pi * freqs / n)
    return src, freqs % period, factor


# The lines' samples along the resampled axis are the same for every slab of a frame and every frame of an orbit
# that resamples that axis: kept (one axis at a time, for a spectrum up to this size, about a 320^3 volume's, where
# the caller keeps them: a frame where its memory limit leaves room) rather than transformed again by every slab.
# S2 (270^3): 0.06 s a slab of 64 slices, ten slabs a frame.
KEPT_LINES_BYTES = 256 * 2**20


def _lines(spectrum: np.ndarray, axis: int, n: int, half: bool, kept: int, block_bytes: int,
           keep: bool | None = None):
    """The spectrum's lines along `axis` made samples (inverse FFT; spectral in the other axes), by blocks along
    the first remaining axis: [(start, stop, samples (n, columns), the block's shape less the axis)]. For axis != 0
    each block is a contiguous run of the array, so a memory-mapped spectrum streams through in bounded memory;
    where `keep` (None: a spectrum in memory, not mapped) the lines are kept (KEPT_LINES_BYTES), computed by the
    same blocks, so the same bits."""
    if keep is None:
        keep = not isinstance(spectrum, np.memmap)
    if not keep or spectrum.nbytes > KEPT_LINES_BYTES:
        return _line_blocks(spectrum, axis, n, half, kept, block_bytes)
    from fdrender.renderer import spectrum as spectra  # noqa: PLC0415 - the cache of what a spectrum implies

    return spectra.kept(spectrum, "lines along the resampled axis", (axis, n, half, kept, block_bytes),
                        lambda: [(start, stop, samples.copy(), shape)  # copied out of the plan's buffer
                                 for start, stop, samples, shape in _line_blocks(spectrum, axis, n, half, kept,
                                                                                 block_bytes)])


def _line_blocks(spectrum: np.ndarray, axis: int, n: int, half: bool, kept: int, block_bytes: int):
    """_lines, one block at a time."""
    for start, stop, block, shape in _frequency_blocks(spectrum, axis, n, half, kept, block_bytes):
        # (the plan's own buffer, overwritten by the next block's transform)
        yield start, stop, fft.fft_columns(block, inverse=True), shape


def _frequency_blocks(spectrum: np.ndarray, axis: int, n: int, half: bool, kept: int, block_bytes: int):
    """The spectrum's full lines along `axis` (n bins, numpy's order; a half axis completed from the mirrored
    lines), by blocks along the first remaining axis: [(start, stop, lines (n, columns), the block's shape less the
    axis)], each block C-contiguous."""
    for start, stop in _block_ranges(spectrum, axis, block_bytes):
        lines = _frequency_block(spectrum, axis, n, half, kept, start, stop)
        yield start, stop, lines.reshape(n, -1), lines.shape[1:]


def _block_ranges(spectrum: np.ndarray, axis: int, block_bytes: int) -> list[tuple[int, int]]:
    """(start, stop) along the first remaining axis of _frequency_blocks' blocks, about block_bytes of the spectrum
    each (a 2D spectrum, whose one remaining axis is also the last: one block)."""
    others = [a for a in range(spectrum.ndim) if a != axis]
    along, last = others[0], others[-1]
    per_index = spectrum.nbytes // max(1, spectrum.shape[along])
    step = max(1, block_bytes // max(1, per_index)) if along != last else spectrum.shape[along]
    return [(start, min(start + step, spectrum.shape[along])) for start in range(0, spectrum.shape[along], step)]


def _frequency_block(spectrum: np.ndarray, axis: int, n: int, half: bool, kept: int, start: int,
                     stop: int) -> np.ndarray:
    """One of _frequency_blocks' blocks, C-contiguous, (n, stop - start, ...)."""
    others = [a for a in range(spectrum.ndim) if a != axis]
    along, last = others[0], others[-1]
    mirrored_last = -np.arange(kept) % spectrum.shape[last]
    negatives = slice((n - 1) // 2, 0, -1)  # X[-p] at bins (n - 1)//2 .. 1: the full line's n//2 + 1 .. n - 1
    block = _block(spectrum, along, np.s_[start:stop], axis)[..., :kept]
    if half and along == last:
        block = np.concatenate([block, np.conj(_block(spectrum, along, mirrored_last, axis)[negatives])])
    elif half:  # X[-p]: the mirrored rows along `along` (another block), the last and middle axes mirrored
        mirrored = _block(spectrum, along, -np.arange(start, stop) % spectrum.shape[along], axis)
        mirrored = mirrored[negatives][..., mirrored_last]
        if mirrored.ndim > 3:
            mirrored = _mirror_index(mirrored, tuple(range(2, mirrored.ndim - 1)))
        block = np.concatenate([block, np.conj(mirrored)])
    return np.ascontiguousarray(block)


def _block(spectrum: np.ndarray, along: int, index, axis: int) -> np.ndarray:
    """spectrum[index] along `along` (read from disk if mapped), with `axis` moved to the front."""
    where = [slice(None)] * spectrum.ndim
    where[along] = index
    return np.moveaxis(np.asarray(spectrum[tuple(where)]), axis, 0)


def _axis_frequencies(n: int, half: bool, derivative: bool) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """(source bin, frequency, [weight per term]) of an axis's interpolant, frequencies ascending by one.

    A full axis: the signed frequencies, an even n's Nyquist bin twice (+n/2 and -n/2, half each).
    A half axis: 0..n//2 with two weight sets: E0's for X[p] and E1's for conj(X[-p]) at the mirrored
    frequency p of the other axes (DC counted once, in E0; an even n's Nyquist split between them).
    Weights include 1/n and the derivative factor 2 pi i f / n.
    """
    if half:
        freqs = np.arange(n // 2 + 1)
        a, b = np.ones(len(freqs)), np.ones(len(freqs))
        b[0] = 0.0
        if n % 2 == 0:
            a[-1] = b[-1] = 0.5
        sets = [a, b]
        src = freqs
    else:
        freqs = np.arange(-(n // 2), n // 2 + 1)  # odd n: -(n - 1)/2..(n - 1)/2
        weight = np.ones(len(freqs))
        if n % 2 == 0:
            weight[0] = weight[-1] = 0.5
        sets = [weight]
        src = freqs % n
    scale = (2j * np.pi * freqs / n if derivative else 1.0) / n
    return src, freqs, [w * scale for w in sets]


def _phase(cycles: np.ndarray) -> np.ndarray:
    """e^{2 pi i cycles}, the whole cycles dropped first so large arguments keep their fraction."""
    return np.exp(2j * np.pi * np.mod(cycles, 1.0))


def _resample_chirp_z(spectrum: np.ndarray, axis: int, grid: tuple[float, float, int, int], n: int, half: bool,
                      block_bytes: int, derivative: bool) -> np.ndarray:
    """fourier_resample_axis at origin + (first + s) step, s < count, by chirp-z transforms (Bluestein).

    Per chunk of C positions x_m = a + m d: sum_f c_f e^{2 pi i f x_m / n} with f = f_lo + g is
    e^{2 pi i f_lo x_m / n} e^{i t m^2} sum_g [c_f e^{2 pi i g a / n} e^{i t g^2}] e^{-i t (m - g)^2},
    t = pi d / n: a convolution, done by FFTs of length L >= F + C - 1 (F terms), in complex128; the
    values are cast to the spectrum's dtype.
    """
    origin, step, first, count = grid
    chunk = resample_chunk(n)
    dtype = spectrum.dtype
    # the transforms in complex128 whatever the spectrum: in complex64 the chirp-z values were 1.1-1.2x
    # further from the closed form than the matrix product's (1.9e-7 vs 1.5e-7); in complex128 they are
    # as close (1.5e-7 vs 1.5e-7) and, memory-bound, measured no slower
    wide = np.dtype(np.complex128)
    src, freqs, weight_sets = _axis_frequencies(n, half, derivative)
    # A half axis's E1 is E0 without the DC term (zero anyway in a derivative): one transform, and E1's
    # values are E0's less the DC bin's constant
    weight_sets = weight_sets[:1]
    terms = len(freqs)
    g = np.arange(terms, dtype=np.float64)
    f_lo = float(freqs[0])
    length = fft.next_fast_length(terms + chunk - 1)
    lag = np.arange(length, dtype=np.float64)
    lag[chunk:] -= length  # m - g runs over -(F - 1)..C - 1, stored modulo L
    kernel_spectrum = np.fft.fft(_phase(-step * lag * lag / (2 * n))).astype(wide)[:, None]
    m = np.arange(chunk, dtype=np.float64)
    first_chunk, stop_chunk = first // chunk, (first + count - 1) // chunk + 1
    chirps = []  # per chunk: (pre-chirps per weight set (F, 1), post-chirp (C, 1))
    for c in range(first_chunk, stop_chunk):
        a = origin + c * chunk * step
        ramp = _phase(g * a / n + step * g * g / (2 * n))
        post = _phase(f_lo * (a + m * step) / n + step * m * m / (2 * n)).astype(wide)[:, None]
        chirps.append(([(w * ramp).astype(wide)[:, None] for w in weight_sets], post))
    others = [x for x in range(spectrum.ndim) if x != axis]
    rest = tuple(spectrum.shape[x] for x in others)
    outputs = [np.empty((count,) + rest, dtype=dtype) for _ in weight_sets]
    flat_outputs = [out.reshape(count, -1) for out in outputs]
    along = others[0]
    per_index = spectrum.nbytes // max(1, spectrum.shape[along])
    step_along = max(1, block_bytes // max(1, per_index))
    columns_per_index = int(np.prod(rest[1:], dtype=np.int64))
    block_columns = min(step_along, spectrum.shape[along]) * columns_per_index
    width = max(1, min(block_columns, CZT_COLUMN_BYTES // (length * wide.itemsize)))
    work = np.zeros((length, width), dtype=wide)  # rows F.. stay zero: the zero-padding
    for start in range(0, spectrum.shape[along], step_along):
        index = [slice(None)] * spectrum.ndim
        index[along] = slice(start, start + step_along)
        block = np.moveaxis(np.asarray(spectrum[tuple(index)]), axis, 0)
        columns = np.ascontiguousarray(block).reshape(block.shape[0], -1)
        offset = start * columns_per_index
        # fixed batches of `width` columns (the last padded with zeros): one plan shape, the same
        # rounding for a column whatever else is in its batch
        for col in range(0, columns.shape[1], width):
            live = min(width, columns.shape[1] - col)
            terms_block = columns[src, col:col + live]  # the terms in frequency order (Nyquist twice)
            for set_index, flat in enumerate(flat_outputs):
                for c, (pre, post) in zip(range(first_chunk, stop_chunk), chirps, strict=True):
                    np.multiply(terms_block, pre[set_index], out=work[:terms, :live])
                    if live < width:
                        work[:terms, live:] = 0
                    transformed = fft.fft_columns(work)
                    transformed *= kernel_spectrum
                    values = fft.fft_columns(transformed, inverse=True)
                    lo, hi = max(first, c * chunk), min(first + count, (c + 1) * chunk)
                    rows = slice(lo - c * chunk, hi - c * chunk)
                    np.multiply(values[rows, :live], post[rows], out=flat[lo - first:hi - first,
                                                                          offset + col:offset + col + live])
    if not half:
        return outputs[0]
    positive = outputs[0]
    negative = positive if derivative else positive - (np.asarray(np.take(spectrum, 0, axis=axis)) / n).astype(dtype)
    other_axes = tuple(range(1, 1 + len(rest)))
    return positive + np.conj(_mirror_index(negative, other_axes))


def _full_axis_terms(n: int, m: int, shift: np.ndarray,
                     derivative: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For a full axis zoomed from n to m bins: (input bin, output bin, factor[slice, term]) per term.

    The factor holds the phase ramp of the shift (in output samples) and the Nyquist split; an even
    n's Nyquist bin appears twice (as +n/2 and -n/2), and when m == n both land in one bin. When m < n
    only the frequencies up to the new Nyquist m/2 are kept (an ideal low-pass); for an even m the two
    bins +m/2 and -m/2 are joined in the new Nyquist bin, the reverse of the split: truncating a
    zero-padded spectrum gives back the original, and the m/2 component is sampled exactly.
    """
    freqs = _signed_frequencies(n).astype(np.int64)
    src = np.arange(n)
    weight = np.ones(n)
    if n % 2 == 0:
        freqs[n // 2] = n // 2  # fftfreq calls bin n/2 -n/2; it holds +n/2, and gets a -n/2 twin
        freqs = np.append(freqs, -n // 2)
        src = np.append(src, n // 2)
        weight = np.append(weight, 0.5)
        weight[n // 2] = 0.5
    if m < n:
        keep = 2 * np.abs(freqs) <= m
        freqs, src, weight = freqs[keep], src[keep], weight[keep]
    dst = freqs % m
    factor = weight[None, :] * np.exp(2j * np.pi * freqs[None, :] * shift[:, None] / m)
    if derivative:
        factor = factor * (2j * np.pi * freqs[None, :] / n)
    return src, dst, factor


def _half_axis_factor(n: int, m: int, shift: np.ndarray, derivative: bool = False) -> tuple[np.ndarray, bool]:
    """Phase ramps [slice, bin] for the half-spectrum axis (bins 0..n//2) zoomed from n to m.

    Returns the factors of the bins kept (0..min(n, m)//2) and whether the last kept bin is a new
    Nyquist bin of a truncation (m < n, m even), where +m/2 and -m/2 are distinct input bins: the
    caller joins the implicit -m/2 partner to it (see fourier_zoom_shift).
    """
    f = np.arange(min(n, m) // 2 + 1)
    factor = np.exp(2j * np.pi * f[None, :] * shift[:, None] / m)
    if derivative:
        factor *= 2j * np.pi * f[None, :] / n
    if m < n:
        return factor, m % 2 == 0
    if n % 2 == 0:
        if m > n:
            # the implicit conjugate partner at -n/2 carries the other half
            factor[:, -1] *= 0.5
        else:
            # n/2 stays the Nyquist bin of the result, whose imaginary part an inverse rFFT drops;
            # the split pair e^{i pi s}/2 + e^{-i pi s}/2 is the real factor cos(pi s) (its
            # derivative, i pi e^{i pi s}/2 - i pi e^{-i pi s}/2, is -pi sin(pi s)).
            factor[:, -1] = -np.pi * np.sin(np.pi * shift) if derivative else np.cos(np.pi * shift)
    return factor, False


def fourier_zoom_shift(spectra: np.ndarray, n: tuple[int, int], out_shape: tuple[int, int],
                       shift: np.ndarray, derivative: int | None = None) -> np.ndarray:
    """Zoom real 2D slices by resizing their spectra (packing theorem) and shift them by phase ramps.

    M > n zero-pads the spectrum: the band-limited interpolant, sampled more densely. M < n truncates
    it to the frequencies up to the new Nyquist M/2 (an ideal low-pass; for an even M the bins +M/2 and
    -M/2 are joined in the new Nyquist bin, the reverse of padding's split), then samples: a minified
    slice without aliasing.

    Parameters
    ----------
    spectra : (S, n_i, n_j // 2 + 1) complex half spectra (last axis halved) of S real slices.
    n : (n_i, n_j), the real slice shape.
    out_shape : (M_i, M_j), any sizes >= 1: output sample spacing is n/M input samples.
    shift : (S, 2) sub-sample shifts in output samples: output[m] = slice at (m + shift) * n / M.
    derivative : {None, 0, 1}. 0 or 1: the derivative along i or j (per input sample) instead.

    Returns
    -------
    (S, M_i, M_j) real slices.
    """
    n_j, (m_i, m_j) = n[1], out_shape
    if m_i < 1 or m_j < 1:
        raise ValueError(f"a zoomed slice needs at least one sample per axis: {n} -> {out_shape}")
    slices, unit = spectra.shape[0], SLICES_PER_CALL
    # whole batches, so that FFTW writes each one straight into it; the padding slices are cut off at the end
    out = np.empty((-(-slices // unit) * unit, m_i, m_j), dtype=np.finfo(spectra.dtype).dtype)
    cols = min(n_j, m_j) // 2 + 1
    # Zoomed by f, only ~1/f of the spectrum's columns are non-zero: the inverse then runs along i on
    # those columns alone (fft.irfft2's narrow form), where that pays
    width = cols if fft.live_columns_pay((m_i, m_j), cols) else m_j // 2 + 1
    for start, padded in _zoomed_spectra(spectra, n, out_shape, shift, derivative, width):
        fft.irfft2(padded, (m_i, m_j), out=out[start:start + unit])
    return out[:slices]


def fourier_zoom_shift_rows(spectra: np.ndarray, n: tuple[int, int], out_shape: tuple[int, int], shift: np.ndarray,
                            rows: list[np.ndarray], fill: float, derivative: int | None = None) -> np.ndarray:
    """fourier_zoom_shift at the rows rows[s] (indices < M_i) of each slice s only (fft.irfft2_rows: a pruned
    inverse); the other rows hold `fill`. A row's bits do not depend on which other rows are computed."""
    n_j, (m_i, m_j) = n[1], out_shape
    if m_i < 1 or m_j < 1:
        raise ValueError(f"a zoomed slice needs at least one sample per axis: {n} -> {out_shape}")
    slices, unit = spectra.shape[0], SLICES_PER_CALL
    out = np.full((-(-slices // unit) * unit, m_i, m_j), fill, dtype=np.finfo(spectra.dtype).dtype)
    cols = min(n_j, m_j) // 2 + 1
    for start, padded in _zoomed_spectra(spectra, n, out_shape, shift, derivative, cols):
        chosen = rows[start:start + unit]
        which = np.repeat(np.arange(len(chosen)), [len(r) for r in chosen])
        fft.irfft2_rows(padded, m_j, which, np.concatenate(chosen).astype(np.intp), out[start:start + unit])
    return out[:slices]


def _zoomed_spectra(spectra: np.ndarray, n: tuple[int, int], out_shape: tuple[int, int], shift: np.ndarray,
                    derivative: int | None, width: int):
    """(first slice, (SLICES_PER_CALL, M_i, width) half spectra) of each batch of fourier_zoom_shift's slices,
    resized and phase-ramped, the last batch padded with zeros."""
    (n_i, n_j), (m_i, m_j) = n, out_shape
    shift = np.asarray(shift, dtype=np.float64).reshape(-1, 2)
    slices, cdtype, unit = spectra.shape[0], spectra.dtype, SLICES_PER_CALL
    src, dst, factor_i = _full_axis_terms(n_i, m_i, shift[:, 0], derivative == 0)
    # irfft2 normalises by the output size; the resized spectrum must keep the input's amplitude.
    ramp_i = factor_i.astype(cdtype)
    factor_j, hermitian_last = _half_axis_factor(n_j, m_j, shift[:, 1], derivative == 1)
    ramp_j = (factor_j * ((m_i * m_j) / (n_i * n_j))).astype(cdtype)
    cols = factor_j.shape[1]
    first, rest = _first_and_rest(dst.tobytes())
    mirror_i = -np.arange(m_i) % m_i
    kernels = _loaded_kernels()
    if kernels is not None:  # one batch's array, written whole by each call (its caller is done with the last)
        padded, real = np.empty((unit, m_i, width), dtype=cdtype), np.finfo(cdtype).dtype
        views = [np.ascontiguousarray(a).view(real) for a in (spectra, ramp_i, ramp_j)]
    # SLICES_PER_CALL slices per FFT (the last batch padded with zeros): one plan, and the same
    # rounding, for every slice whatever the caller's batch; memory for one batch of zoomed slices
    for start in range(0, slices, unit):
        chunk = slice(start, min(slices, start + unit))
        if kernels is not None:
            kernels.zoomed_spectra(views[0], start, src, dst, first, rest, views[1], views[2], padded.view(real))
        else:
            padded = np.zeros((unit, m_i, width), dtype=cdtype)
            _ramped(spectra[chunk], src, dst, first, rest, ramp_i[chunk], ramp_j[chunk], padded)
        live = padded[: chunk.stop - start]
        if hermitian_last:
            # the new Nyquist column holds +m/2 only; its -m/2 partner (the conjugate at the mirrored
            # i frequency) is joined to it, which leaves the column Hermitian, as an inverse rFFT reads it
            column = live[:, :, cols - 1]
            live[:, :, cols - 1] = column + np.conj(column[:, mirror_i])
        yield start, padded


@functools.lru_cache(maxsize=16)
def _first_and_rest(dst_bytes: bytes) -> tuple[np.ndarray, np.ndarray]:
    """The terms of output bins dst (int64, as bytes): one per output bin, then the leftovers added to theirs. Kept
    (every batch of a frame asks for the same: np.unique and np.setdiff1d took 68 us a batch, 5 ms of S1's frame
    thread); read-only."""
    dst = np.frombuffer(dst_bytes, dtype=np.int64)
    first = np.unique(dst, return_index=True)[1]
    rest = np.setdiff1d(np.arange(len(dst)), first)
    first.flags.writeable = rest.flags.writeable = False
    return first, rest


def _ramped(spectra, src, dst, first, rest, ramp_i, ramp_j, padded) -> None:
    """kernels.zoomed_spectra's formulas in numpy (their reference), into a zeroed batch `padded`."""
    live, cols = padded[:len(spectra)], ramp_j.shape[1]
    for terms, accumulate in ((first, False), (rest, True)):
        if len(terms) == 0:
            continue
        values = spectra[:, src[terms], :cols]  # a gathered copy: the ramps apply in place
        values *= ramp_i[:, terms, None]
        values *= ramp_j[:, None, :]
        if accumulate:
            live[:, dst[terms], :cols] += values
        else:
            live[:, dst[terms], :cols] = values


def _loaded_kernels():
    """fdrender.renderer.kernels where this process has loaded them for compositing (so the zoom's compiled pass
    pays for no start-up of its own: modes.kernels_pay) and they make _ramped's bits here, else None."""
    from fdrender.renderer import modes  # noqa: PLC0415  (modes -> methods -> fourier)

    kernels = modes.loaded_kernels()
    return kernels if kernels is not None and _same_bits_as_numpy(kernels) else None


@functools.cache
def _same_bits_as_numpy(kernels) -> bool:
    """Whether kernels.zoomed_spectra makes _ramped's bits on this machine, complex64 and complex128. It forms
    numpy's complex products as numpy's SIMD loops do (with fused multiply-adds); a numpy that formed them
    otherwise would give frames whose bits depended on when the process loaded the kernels, so there the zoom
    keeps numpy."""
    rng = np.random.default_rng(0)
    src, dst = np.array([0, 1, 2, 1]), np.array([0, 2, 3, 2])
    first, rest = np.array([0, 1, 2]), np.array([3])
    for cdtype in (np.complex64, np.complex128):
        real = np.finfo(cdtype).dtype

        def draw(*shape):
            return (rng.normal(size=shape) + 1j * rng.normal(size=shape)).astype(cdtype)  # noqa: B023

        spectra, ramp_i, ramp_j = draw(3, 3, 64), draw(3, 4), draw(3, 64)
        want = np.zeros((SLICES_PER_CALL, 5, 70), cdtype)
        _ramped(spectra, src, dst, first, rest, ramp_i, ramp_j, want)
        got = np.full_like(want, np.nan)
        kernels.zoomed_spectra(spectra.view(real), 0, src, dst, first, rest, ramp_i.view(real), ramp_j.view(real),
                               got.view(real))
        if not np.array_equal(got, want):
            return False
    return True


def fourier_shift_zoom_1d(signal: np.ndarray, m: int, shift: float) -> np.ndarray:
    """Band-limited samples of a real periodic 1D signal at (k + shift) * n / m, k = 0..m-1.

    A convenience for tests and benchmarks, built from the same 2D operation.
    """
    n = signal.shape[-1]
    plane = np.fft.rfft(np.asarray(signal)[None, :])  # (1, n//2+1): a slice with n_i = 1
    out = fourier_zoom_shift(plane[None].astype(np.complex128), (1, n), (1, m), np.array([[0.0, shift]]))
    return out[0, 0]


def _grid_kernel(n: int, positions: np.ndarray, derivative: bool, step: float) -> np.ndarray:
    """sinc_matrix(n, positions), low-passed to the grid's Nyquist where its spacing `step` (samples) exceeds 1."""
    matrix = resample_matrix(n, positions, np.complex128, derivative)
    if step > 1:
        matrix[:, np.abs(_signed_frequencies(n)) > n / (2 * step)] = 0
    return np.fft.fft(matrix, axis=1).real


def fourier_sample_slice(spectrum: np.ndarray, n: tuple[int, int], rows: np.ndarray, cols: np.ndarray,
                         derivative: int | None = None, spacing: tuple[float, float] = (1.0, 1.0),
                         gradient: np.ndarray | None = None):
    """The band-limited interpolant of one real slice at the grid rows x cols (any real positions, in samples).

    A matrix Fourier transform: the slice's inverse DFT evaluated on an arbitrary grid per axis, written in the
    spatial domain as D_rows @ slice @ D_colsᵀ with D the periodic sinc (the real form of e^{2πi f x / n}, an even
    n's Nyquist split as resample_matrix splits it): two real matrix products after one inverse FFT, half the
    arithmetic of the complex products, so a zoom by any factor and any shift are exact, where the zero-padding
    of fourier_zoom_shift takes whole ratios of FFT lengths. The perspective shear-warp scales every slice by its
    own factor (docs/design.md §2).

    spectrum : (n_i, n_j // 2 + 1) complex half spectrum (last axis halved) of the real (n_i, n_j) slice.
    derivative : {None, 0, 1}: the derivative along i or j (per sample) instead.
    spacing : (along i, along j) the grid's spacing in samples: where it is above 1 the frequencies above the
        grid's Nyquist are dropped (an ideal low-pass), so a minified slice does not alias.
    gradient : the same slice's derivative along k (its half spectrum), or None. Given: (value, d/di, d/dj,
        d/dk) at once, sharing the grid's kernels and the value's product along j.
    """
    n_i, n_j = n
    real = np.fft.irfft2(spectrum, s=(n_i, n_j))  # the samples: the spectrum is numpy-convention, unnormalised
    dtype = real.dtype
    if gradient is None:
        rows_kernel = _grid_kernel(n_i, rows, derivative == 0, spacing[0]).astype(dtype)
        cols_kernel = _grid_kernel(n_j, cols, derivative == 1, spacing[1]).astype(dtype)
        if len(rows) * n_i * n_j + len(rows) * n_j * len(cols) <= n_i * n_j * len(cols) + len(rows) * n_i * len(cols):
            return (rows_kernel @ real) @ cols_kernel.T
        return rows_kernel @ (real @ cols_kernel.T)
    rows_kernel = _grid_kernel(n_i, rows, False, spacing[0]).astype(dtype)
    rows_slope = _grid_kernel(n_i, rows, True, spacing[0]).astype(dtype)
    cols_both = np.concatenate([_grid_kernel(n_j, cols, False, spacing[1]),
                                _grid_kernel(n_j, cols, True, spacing[1])]).astype(dtype)
    along_j = real @ cols_both.T  # (n_i, 2 len(cols)): the value and d/dj along j, still samples along i
    both = rows_kernel @ along_j
    width = len(cols)
    along_k = rows_kernel @ (np.fft.irfft2(gradient, s=(n_i, n_j)) @ cols_both[:width].T)
    return both[:, :width], rows_slope @ along_j[:, :width], both[:, width:], along_k
