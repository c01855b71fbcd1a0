"""Fourier series at scattered points (type-2 non-uniform FFT): the only module that imports finufft."""

from __future__ import annotations

import numpy as np

from fdrender.errors import FdrenderError

# Tolerance of the transform per render.precision: float32 coefficients carry ~1e-7 relative rounding, so
# asking more of the transform buys nothing; float64 gets what a double transform gives without 2x cost.
EPS = {"float32": 1e-7, "float64": 1e-12}
# Below this many points a call is cheaper at upsampling 1.25 on one thread (a small FFT grid) than at 2
# (measured, 81 x 81 x 41 modes: 10 points 0.02 s against 0.18 s; 2e5 points 0.45 s against 0.26 s).
_MANY_POINTS = 20_000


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
    FFT and kernel set-up) is made once and reused; each call spreads its points once for all its sets."""

    def __init__(self, modes: tuple[int, int, int], eps: float, threads: int):
        self._args = {"n_modes_or_dim": modes, "n_trans": 1, "eps": eps, "isign": 1, "dtype": "complex128"}
        self._threads = threads
        self._plans = {}

    def _plan(self, count: int):
        """finufft picks its upsampling factor by thread count, and its spreading at factor 1.25 differs with
        the thread count in the last digits; factor 2 does not. So: few points on one thread at 1.25 (a small
        FFT grid), many on every thread at 2, a choice by point count that keeps a render the same bits
        whatever the threads (backend/determinism.py)."""
        few = count < _MANY_POINTS
        if few not in self._plans:
            self._plans[few] = _finufft().Plan(2, upsampfac=1.25 if few else 2.0,
                                               nthreads=1 if few else self._threads, **self._args)
        return self._plans[few]

    def evaluate(self, points: np.ndarray, coefficient_sets) -> list[np.ndarray]:
        """sum_k c_k exp(+i k . x) at the (M, 3) points x (array axis order, any real value: periodic in 2 pi)
        for each set c, k from -N/2 to (N - 1)/2 per axis (c in that order)."""
        wrapped = np.mod(np.asarray(points, dtype=np.float64) + np.pi, 2 * np.pi) - np.pi
        plan = self._plan(len(wrapped))
        plan.setpts(*(np.ascontiguousarray(wrapped[:, a]) for a in range(3)))
        return [plan.execute(np.ascontiguousarray(c, dtype=np.complex128)) for c in coefficient_sets]
