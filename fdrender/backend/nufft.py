"""Fourier series at scattered points (type-2 non-uniform FFT): the only module that imports finufft."""

from __future__ import annotations

import numpy as np

from fdrender.errors import FdrenderError

# Tolerance of the transform per render.precision: float32 coefficients carry ~1e-7 relative rounding, so
# asking more of the transform buys nothing; float64 gets what a double transform gives without 2x cost.
EPS = {"float32": 1e-7, "float64": 1e-12}


def _finufft():
    try:
        import finufft  # noqa: PLC0415 - only iso frames evaluate at scattered points
    except ImportError as error:  # pragma: no cover - the dependency is declared; this is a broken install
        raise FdrenderError("render.mode = \"iso\" needs the finufft package to evaluate the volume's Fourier "
                            f"series on each pixel's ray (got ImportError: {error}; expected `pip install finufft`)"
                            ) from error
    return finufft


class Points:
    """One set of points x in [-pi, pi)^3 (array axis order) at which several coefficient sets are evaluated:
    the points are spread once (the plan), each set is one execution."""

    def __init__(self, modes: tuple[int, int, int], points: np.ndarray, eps: float, threads: int):
        finufft = _finufft()
        # finufft picks its upsampling factor by thread count (1.25 or 2), which changes the result's last
        # digits: fixing it keeps a render the same bits whatever the threads (backend/determinism.py)
        self._plan = finufft.Plan(2, modes, n_trans=1, eps=eps, isign=1, dtype="complex128", nthreads=threads,
                                  upsampfac=2.0)
        wrapped = np.mod(np.asarray(points, dtype=np.float64) + np.pi, 2 * np.pi) - np.pi
        self._plan.setpts(*(np.ascontiguousarray(wrapped[:, a]) for a in range(3)))

    def evaluate(self, coefficients: np.ndarray) -> np.ndarray:
        """sum_k c_k exp(+i k . x) at the points, k from -N/2 to (N - 1)/2 per axis (c in that order)."""
        return self._plan.execute(np.ascontiguousarray(coefficients, dtype=np.complex128))
