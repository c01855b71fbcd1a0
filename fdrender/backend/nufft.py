"""Fourier series at scattered points (type-2 non-uniform FFT): the only module that imports finufft."""

from __future__ import annotations

import numpy as np

from fdrender.backend import fft
from fdrender.errors import FdrenderError

# Per render.precision: the transform's type, tolerance and upsampling factor for calls of few points.
# float32 scenes' coefficients carry ~1e-7 relative rounding, so 1e-7 of the series' l1 norm loses nothing
# their samples have. A single-precision transform would be 3x faster but is not enough: finufft narrows its
# kernel there (to keep its rounding in check), and hits then lie 2.5e-5 voxel off the surface on
# band-limited blobs, not 2e-7. float64 scenes get 1e-12, which needs factor 2 (at 1.25 finufft's kernel
# would need more than its 16 taps).
PRECISION = {"float32": ("complex128", 1e-7, 1.25), "float64": ("complex128", 1e-12, 2.0)}
# A call with many points upsamples by 2: its FFT grid is 4x larger, but its kernel is narrower, and the kernel
# is what each point pays for. Timed on S3's own hit points (135 x 135 x 68 modes, 2 threads): 0.75 us a point
# at 1.25 against 0.55 at 2 for 9.5e5 points, even at ~5e5 points, and 1.25 ahead below (its FFT 80 ms
# against 240). So the switch is at 0.4 points per mode. Chosen by the count, so a frame's bits do not vary.
_MANY_POINTS_UPSAMPLING = 2.0
_MANY_POINTS_PER_MODE = 0.4
EPS = {name: eps for name, (_, eps, _) in PRECISION.items()}

# Threads of every transform; deterministic mode pins one (backend/determinism.py): finufft's result
# depends on its thread count in the last digits (its FFT of the fine grid and its subproblems).
_pinned: list[int] = []


def pin_threads(threads: int | None) -> None:
    """Run every transform on `threads` threads from now on (None: as many as FFTW's)."""
    _pinned[:] = [] if threads is None else [int(threads)]


def threads() -> int:
    return _pinned[0] if _pinned else fft.THREADS


def _finufft():
    try:
        import finufft  # noqa: PLC0415 - only iso frames evaluate at scattered points
    except ImportError as error:  # pragma: no cover - the dependency is declared; this is a broken install
        raise FdrenderError("render.mode = \"iso\" needs the finufft package to evaluate the volume's Fourier "
                            f"series on each pixel's ray (got ImportError: {error}; expected `pip install finufft`)"
                            ) from error
    return finufft


class Series:
    """Fourier coefficient sets of one mode shape evaluated at changing point sets: the transform's plan (its
    kernel set-up) is made once per thread count and upsampling and reused; each call places its points once for all its
    sets. Every call pays for an FFT of the whole (upsampled) mode grid, so callers batch their points."""

    def __init__(self, modes: tuple[int, int, int], precision: str):
        self._dtype, self.eps, self._upsampling = PRECISION[precision]
        self._real = np.float32 if self._dtype == "complex64" else np.float64
        self._modes = modes
        self._plans = {}

    def _plan(self, points: int):
        many = points >= _MANY_POINTS_PER_MODE * int(np.prod(self._modes))
        key = (threads(), many)
        if key not in self._plans:
            upsampling = max(self._upsampling, _MANY_POINTS_UPSAMPLING) if many else self._upsampling
            self._plans[key] = _finufft().Plan(2, self._modes, n_trans=1, eps=self.eps, isign=1, dtype=self._dtype,
                                               upsampfac=upsampling, nthreads=key[0])
        return self._plans[key]

    def evaluate(self, points: np.ndarray, coefficient_sets) -> list[np.ndarray]:
        """sum_k c_k exp(+i k . x) at the (M, 3) points x (array axis order, any real value: periodic in 2 pi)
        for each set c, k from -N/2 to (N - 1)/2 per axis (c in that order)."""
        wrapped = np.mod(np.asarray(points, dtype=np.float64) + np.pi, 2 * np.pi) - np.pi
        plan = self._plan(len(wrapped))
        plan.setpts(*(np.ascontiguousarray(wrapped[:, a], dtype=self._real) for a in range(3)))
        return [plan.execute(np.ascontiguousarray(c, dtype=self._dtype)) for c in coefficient_sets]
