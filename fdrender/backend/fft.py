"""The FFT backend, the only pyfftw importer: which library transforms what (FFTW's plans, built once per shape and
reused, or numpy's pocketfft), threads, planner effort."""

from __future__ import annotations

import contextlib
import functools
import os
import threading
import warnings
from collections import OrderedDict

# pyFFTW's bundled OpenMP spin-waits between calls by default, costing ~8 ms per slice on two cores
# (docs/design.md §3); the policy must be set before the library loads.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402


def _import_pyfftw():
    """pyfftw, without its dask interface: pyfftw's __init__ imports every interface it finds, and dask.array (which
    fdrender's Dask scale-out does not use) took 0.24 s of each invocation's 0.73 s of imports. A None entry in
    sys.modules makes that one import fail at once; it is taken out again, so a later `import dask.array.fft`
    works."""
    import sys  # noqa: PLC0415

    blocked = "dask.array.fft" not in sys.modules
    if blocked:
        sys.modules["dask.array.fft"] = None
    try:
        import pyfftw.builders  # noqa: PLC0415
    finally:
        if blocked and sys.modules.get("dask.array.fft", ...) is None:
            del sys.modules["dask.array.fft"]
    return pyfftw


pyfftw = _import_pyfftw()

from fdrender.backend import parallel  # noqa: E402
from fdrender.errors import FdrenderWarning  # noqa: E402

# FFTW's plans, their buffers (fft_columns hands out a plan's own output), pocketfft's buffers and thread_limit are the
# process's: frames (and spectra) rendered from two threads at once would share them and come out wrong
# (a dask worker with two threads did, silently). One at a time, whatever thread asks.
ONE_AT_A_TIME = threading.RLock()


def _one_at_a_time(function):
    """function under ONE_AT_A_TIME: the frames hold it already; so are the other callers (a spectrum for the CLI's
    info, the verify tools) safe from one another. Never from a part that parallel.split runs: the caller that
    holds the lock waits for that part."""
    @functools.wraps(function)
    def locked(*args, **kwargs):
        with ONE_AT_A_TIME:
            return function(*args, **kwargs)
    return locked


_PLANNER_EFFORTS = ("FFTW_ESTIMATE", "FFTW_MEASURE", "FFTW_PATIENT", "FFTW_EXHAUSTIVE")


def _planner_effort_from_env() -> str:
    # FFTW_ESTIMATE is the default because it is deterministic: MEASURE may pick a different
    # algorithm run to run, and so change the last bits of a frame.
    value = os.environ.get("FDRENDER_FFTW_PLANNER", "FFTW_ESTIMATE").upper()
    if value not in _PLANNER_EFFORTS:
        warnings.warn(f"FDRENDER_FFTW_PLANNER={value!r} is not one of {_PLANNER_EFFORTS}; using FFTW_ESTIMATE",
                      FdrenderWarning, stacklevel=2)
        return "FFTW_ESTIMATE"
    return value


def _threads_from_env() -> int:
    value = os.environ.get("FDRENDER_FFT_THREADS", "")
    if value:
        try:
            return max(1, int(value))
        except ValueError:
            warnings.warn(f"FDRENDER_FFT_THREADS={value!r} is not an integer; using all cores", FdrenderWarning,
                          stacklevel=2)
    return os.cpu_count() or 1


PLANNER_EFFORT = _planner_effort_from_env()
THREADS = _threads_from_env()


def pin_planner(effort: str) -> str:
    """Plan with `effort` from now on; returns the effort planned with before.

    Forgets the cached plans and all wisdom: an FFTW_ESTIMATE plan reuses wisdom a measuring planner
    left in the process and then differs from a fresh one (deterministic mode, fdrender.backend.determinism).
    """
    global PLANNER_EFFORT
    previous, PLANNER_EFFORT = PLANNER_EFFORT, effort
    _plans.clear()
    pyfftw.forget_wisdom()
    return previous


# Below this many points per transform FFTW's threaded plans lose: for a batch of 45x45 inverse real
# FFTs the two threads' synchronisation (passive waits) made one call 0.2-0.8 s instead of 2 ms.
_THREADED_MIN_POINTS = 128 * 128

# Plans keyed conservatively (kind, input shape, dtype, output shape, axes): when in doubt, miss.
# Each plan holds buffers as large as its batch, so only the most recently used few are kept (and as many of
# pocketfft's buffers, _buffers).
_plans: OrderedDict[tuple, object] = OrderedDict()
_MAX_PLANS = 6


def _plan(kind: str, array: np.ndarray, s: tuple[int, ...] | None, axes: tuple[int, ...]) -> pyfftw.FFTW:
    threads = threads_for(int(np.prod(s if s is not None else [array.shape[a] for a in axes])))
    key = (kind, array.shape, array.dtype.str, s, axes, threads)
    plan = _plans.get(key)
    if plan is None:
        builder = getattr(pyfftw.builders, kind)
        template = pyfftw.empty_aligned(array.shape, dtype=array.dtype)
        plan = builder(template, s=s, axes=axes, planner_effort=PLANNER_EFFORT, threads=threads)
        _plans[key] = plan
        while len(_plans) > _MAX_PLANS:
            _plans.popitem(last=False)
    _plans.move_to_end(key)
    return plan


def rfftn(volume: np.ndarray) -> np.ndarray:
    """Unnormalised 3D real-to-complex FFT over all axes; the last axis holds the half spectrum."""
    axes = tuple(range(volume.ndim))
    return _plan("rfftn", volume, None, axes)(volume).copy()


# The frames' 2D inverses go to numpy's pocketfft up to this many samples along each side, and to FFTW's plans
# beyond. Measured on two cores (8 slices a call, one and two threads): pocketfft took 0.4-1.0x FFTW_ESTIMATE's
# time at every 7-smooth side from 64 to 960 (0.4-0.6x at 270, 405 and 540: FFTW's estimate plans for factors
# 3 and 5 are poor), and 0.6-1.7x from 1024 to 1536. Its bits depend neither on the thread count nor on the
# batch (tests/test_fft.py), and it has no planner whose choice could change them.
POCKETFFT_LARGEST = 1000


def _pocketfft(shape: tuple[int, int]) -> bool:
    return max(shape) <= POCKETFFT_LARGEST


def live_columns_pay(shape: tuple[int, int], cols: int) -> bool:
    """Whether irfft2 of a (M_i, M_j) = shape result is faster handed only the C = cols live columns of its half
    spectra (the rest zero) than all M_j // 2 + 1: always with pocketfft, whose pass along i then runs on the
    live columns alone (at zoom 2, 270^2 to 540^2: 19-27 % less time for the whole inverse, the same bits);
    with FFTW's two 1D plans only from zoom 3 (at zoom ~2 they cost what one 2D plan does: 0.7-1.05x at 520^2,
    1.7-2.4x at 1080^2)."""
    return _pocketfft(shape) or 3 * cols <= shape[1] // 2 + 1


@_one_at_a_time
def irfft2(spectra: np.ndarray, shape: tuple[int, int], out: np.ndarray | None = None) -> np.ndarray:
    """Inverse real 2D FFT over the last two axes (normalised by 1/(M_i M_j)), batched over the first.

    spectra : (..., M_i, C) complex half spectra, C <= M_j // 2 + 1; shape : (M_i, M_j) of the real result.
    C < M_j // 2 + 1: the columns C.. are zero (a zero-padded spectrum). The inverse is then two 1D
    passes, along i on the C live columns only, then along j. `spectra` may be overwritten (FFTW's
    inverse real transforms destroy their input).
    out : (..., M_i, M_j) real array of the spectra's precision, C-contiguous, written into straight from the
        transform (at S3's 1080^2 a copy out of a plan's buffer was a fifth of the zoom's time; a fresh array per
        call, its pages first touched there, made the S2 frame's transforms 1.7x slower); a new one if None.
        Returned.
    """
    m_i, m_j = (int(s) for s in shape)
    real_type = np.finfo(spectra.dtype).dtype
    if spectra.ndim < 2 or spectra.shape[-2] != m_i or spectra.shape[-1] > m_j // 2 + 1:
        raise ValueError(f"irfft2's spectra must be (..., {m_i}, at most {m_j // 2 + 1}) for a {m_i}x{m_j} result "
                         f"(got {spectra.shape})")
    if out is None:
        out = np.empty((*spectra.shape[:-1], m_j), dtype=real_type)
    elif out.shape != (*spectra.shape[:-1], m_j) or out.dtype != real_type or not out.flags.c_contiguous:
        # as FFTW's plans refuse them: a reshaped copy of such an array would take the result and lose it
        raise ValueError(f"irfft2's out must be C-contiguous {real_type} of shape {(*spectra.shape[:-1], m_j)} "
                         f"(got {out.dtype} of shape {out.shape}, C-contiguous: {out.flags.c_contiguous})")
    if _pocketfft((m_i, m_j)):
        batch = spectra.reshape(-1, m_i, spectra.shape[-1])
        columns, real = _pocket_along_i(batch, m_j), out.reshape(-1, m_i, m_j)
        _in_parts(lambda part: np.fft.irfft(columns[part], m_j, axis=-1, out=real[part]), len(batch), m_i * m_j)
        return out
    if spectra.shape[-1] < m_j // 2 + 1:
        return _pruned_plan(spectra.shape, spectra.dtype, m_j)(spectra, out)
    axes = (spectra.ndim - 2, spectra.ndim - 1)
    # every call names its output: a plan keeps the arrays of its last call, so the next one that did
    # not would write into this caller's array
    return _plan("irfftn", spectra, (m_i, m_j), axes)(spectra, output_array=out)


def _pocket_along_i(batch: np.ndarray, m_j: int) -> np.ndarray:
    """pocketfft's c2c pass along i (normalised by 1/M_i) of (S, M_i, C) half spectra, on their C columns alone,
    into the first C columns of a kept (S, M_i, M_j // 2 + 1) buffer whose others stay zero (returned; overwritten
    by the next call of that shape). The pass along j then reads whole rows: numpy's c2r padding a narrow row
    itself took 1.2-1.5x the time of the whole pass."""
    slices, m_i, cols = batch.shape
    columns = _buffer((slices, m_i, m_j // 2 + 1), batch.dtype, cols)
    _in_parts(lambda part: np.fft.ifft(batch[part], axis=-2, out=columns[part, :, :cols]), slices, m_i * m_j)
    return columns


# pocketfft's c2c output, one array per shape and live width (the most recent few): reused, so its pages are
# touched once, and its columns from the live width on are zeroed once
_buffers: OrderedDict[tuple, np.ndarray] = OrderedDict()


def _buffer(shape: tuple[int, ...], dtype: np.dtype, cols: int) -> np.ndarray:
    key = (tuple(shape), np.dtype(dtype).str, cols)
    array = _buffers.get(key)
    if array is None:
        array = _buffers[key] = np.zeros(shape, dtype=dtype)
        while len(_buffers) > _MAX_PLANS:
            _buffers.popitem(last=False)
    _buffers.move_to_end(key)
    return array


def _in_parts(transform, slices: int, points: int) -> None:
    """transform(part) over the slices 0..slices-1 in threads_for(points) threads (parallel.split): numpy's
    transforms release the GIL, and each slice's transform is the same whichever part it is in."""
    parallel.split(transform, slices, threads_for(points))


def fft_columns(columns: np.ndarray, inverse: bool = False) -> np.ndarray:
    """Complex 1D FFT along axis 0 of a (L, C) array, batched over its C columns; inverse: normalised by 1/L.

    The result is the plan's own output buffer (overwritten by the next call of that shape): copy
    what is kept.
    """
    kind = "ifftn" if inverse else "fftn"
    # threads by the work of the whole call: the columns share out evenly
    threads = threads_for(columns.size // 8)
    key = (kind, columns.shape, columns.dtype.str, None, (0,), threads)
    plan = _plans.get(key)
    if plan is None:
        template = pyfftw.empty_aligned(columns.shape, dtype=columns.dtype)
        plan = getattr(pyfftw.builders, kind)(template, axes=(0,), planner_effort=PLANNER_EFFORT,
                                              threads=threads, avoid_copy=False)
        _plans[key] = plan
        while len(_plans) > _MAX_PLANS:
            _plans.popitem(last=False)
    _plans.move_to_end(key)
    return plan(columns)


def threads_for(points: int) -> int:
    """The threads a transform of `points` samples takes now (thread_limit's bound, else every core from
    _THREADED_MIN_POINTS on)."""
    threads = THREADS if points >= _THREADED_MIN_POINTS else 1
    return threads if _limit is None else min(threads, _limit)


_limit: int | None = None  # thread_limit's, while one is in force


@contextlib.contextmanager
def thread_limit(threads: int):
    """At most `threads` threads for the transforms inside, FFTW's (its plans are kept per thread count) and
    pocketfft's: a frame that composites in a thread of its own leaves that thread a core (pipeline._Compositor)."""
    global _limit
    previous, _limit = _limit, max(1, int(threads))
    try:
        yield
    finally:
        _limit = previous


class _PrunedInverse:
    """irfft2 of (S, M_i, C) half spectra zero beyond column C: c2c along i on C columns, c2r along j.

    The c2c pass writes straight into the live columns of the c2r pass's input, whose other columns
    are zeroed once; a rank-1 c2r plan preserves its input (pyfftw asks FFTW to), so they stay zero.
    """

    def __init__(self, shape: tuple[int, ...], dtype: np.dtype, m_j: int):
        *batch, m_i, cols = shape
        real = np.finfo(dtype).dtype
        half = pyfftw.zeros_aligned((*batch, m_i, m_j // 2 + 1), dtype=dtype)
        self.columns = pyfftw.empty_aligned(shape, dtype=dtype)
        axis_i, axis_j = len(batch), len(batch) + 1
        # threads by the work of the whole call: a batch of 1D transforms shares out evenly
        self.along_i = pyfftw.FFTW(self.columns, half[..., :cols], axes=(axis_i,), direction="FFTW_BACKWARD",
                                   flags=(PLANNER_EFFORT,), threads=threads_for(int(np.prod(shape)) // 8))
        self.along_j = pyfftw.FFTW(half, pyfftw.empty_aligned((*batch, m_i, m_j), dtype=real), axes=(axis_j,),
                                   direction="FFTW_BACKWARD", flags=(PLANNER_EFFORT,),
                                   threads=threads_for(int(np.prod(batch)) * m_i * m_j // 8))

    def __call__(self, spectra: np.ndarray, out: np.ndarray) -> np.ndarray:
        self.columns[...] = spectra
        self.along_i()  # normalised by 1/M_i
        self.along_j(None, out)  # and by 1/M_j, straight into the caller's array
        return out


def _pruned_plan(shape: tuple[int, ...], dtype: np.dtype, m_j: int) -> _PrunedInverse:
    key = ("pruned-irfft2", tuple(shape), np.dtype(dtype).str, m_j, _limit)
    plan = _plans.get(key)
    if plan is None:
        plan = _plans[key] = _PrunedInverse(tuple(shape), np.dtype(dtype), m_j)
        while len(_plans) > _MAX_PLANS:
            _plans.popitem(last=False)
    _plans.move_to_end(key)
    return plan


def next_fast_length(n: int) -> int:
    """The smallest 2^a 3^b 5^c 7^d >= n: FFT sizes with large prime factors are 3-7x slower."""
    best = 1 << max(0, (n - 1).bit_length())
    p7 = 1
    while p7 < best:
        p5 = p7
        while p5 < best:
            p3 = p5
            while p3 < best:
                m = p3
                while m < n:
                    m *= 2
                best = min(best, m)
                p3 *= 3
            p5 *= 5
        p7 *= 7
    return best


def wisdom() -> bytes:
    """FFTW's accumulated wisdom (double, single, long double) as one blob of plain data."""
    return b"".join(len(part).to_bytes(8, "little") + part for part in pyfftw.export_wisdom())


def restore_wisdom(blob: bytes) -> bool:
    """Teach FFTW what a `wisdom()` blob knows; False (and nothing learnt) if the blob is malformed."""
    parts, at = [], 0
    while at + 8 <= len(blob) and len(parts) < 3:
        size = int.from_bytes(blob[at:at + 8], "little")
        parts.append(blob[at + 8:at + 8 + size])
        at += 8 + size
    if len(parts) != 3 or at != len(blob):
        return False
    pyfftw.import_wisdom(tuple(parts))
    return True


# Rows per c2r call of irfft2_rows: every row goes through one plan of this batch, at the same place in an
# aligned buffer, so a row's bits do not depend on which other rows a frame computes.
ROWS_PER_CALL = 64


class _RowInverse:
    """irfft2_rows' two plans for (S, M_i, C) half spectra (zero beyond column C) and M_j real columns."""

    def __init__(self, shape: tuple[int, int, int], dtype: np.dtype, m_j: int):
        batch, m_i, cols = shape
        real = np.finfo(dtype).dtype
        self.spectra = pyfftw.empty_aligned(shape, dtype=dtype)
        self.columns = pyfftw.empty_aligned(shape, dtype=dtype)
        self.along_i = pyfftw.FFTW(self.spectra, self.columns, axes=(1,), direction="FFTW_BACKWARD",
                                   flags=(PLANNER_EFFORT,), threads=threads_for(batch * m_i * cols // 8))
        self.rows = pyfftw.zeros_aligned((ROWS_PER_CALL, m_j // 2 + 1), dtype=dtype)
        self.out = pyfftw.empty_aligned((ROWS_PER_CALL, m_j), dtype=real)
        self.along_j = pyfftw.FFTW(self.rows, self.out, axes=(1,), direction="FFTW_BACKWARD",
                                   flags=(PLANNER_EFFORT,),
                                   threads=threads_for(ROWS_PER_CALL * m_j // 8))
        self.cols = cols

    def __call__(self, spectra: np.ndarray, slices: np.ndarray, rows: np.ndarray, out: np.ndarray) -> None:
        self.spectra[...] = spectra
        self.along_i()  # normalised by 1/M_i
        for start in range(0, len(rows), ROWS_PER_CALL):
            s, r = slices[start:start + ROWS_PER_CALL], rows[start:start + ROWS_PER_CALL]
            self.rows[:len(r), :self.cols] = self.columns[s, r]
            self.along_j()  # and by 1/M_j
            out[s, r] = self.out[:len(r)]


@_one_at_a_time
def irfft2_rows(spectra: np.ndarray, m_j: int, slices: np.ndarray, rows: np.ndarray, out: np.ndarray) -> np.ndarray:
    """irfft2 of (S, M_i, C) half spectra (zero beyond column C <= M_j // 2 + 1) at the rows (slices[t], rows[t])
    of the (S, M_i, M_j) result only, written into `out` (its other rows are left as they are): a c2c pass along
    i on the C live columns, then c2r passes along j on the rows asked for (FFTW's ROWS_PER_CALL at a time). A
    row's bits are the same whichever rows are asked for with it, and (pocketfft's) the same as irfft2's."""
    slices, rows = np.asarray(slices), np.asarray(rows)
    if _pocketfft((spectra.shape[1], m_j)):
        columns = _pocket_along_i(spectra, m_j)
        out[slices, rows] = np.fft.irfft(columns[slices, rows], m_j, axis=-1)
        return out
    key = ("rows-irfft2", tuple(spectra.shape), np.dtype(spectra.dtype).str, m_j, _limit)
    plan = _plans.get(key)
    if plan is None:
        plan = _plans[key] = _RowInverse(tuple(spectra.shape), np.dtype(spectra.dtype), m_j)
        while len(_plans) > _MAX_PLANS:
            _plans.popitem(last=False)
    _plans.move_to_end(key)
    plan(spectra, slices, rows, out)
    return out
