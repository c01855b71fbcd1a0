"""Spatial-domain resampling filters: the fourier_* operations' twins, the baselines sinc is measured against.

Möller et al.'s naming, D<derivative> C<continuity> <n>EF, n the error order: the filter reproduces
polynomials of degree < n exactly, sum_k w(t - k) (t - k)^m = delta_m0 for m < n (its Taylor-series error
coefficients a_1 ... a_{n-1} vanish). 'linear' (D0 C0; it reproduces ramps, so 2EF by this count, which
the issue wrote as 1EF), 'catmull-rom' (D0 C1 3EF), 'bspline' (the approximating cubic B-spline, DN C2
2EF), 'cubic' (the interpolating cubic B-spline: the B-spline kernel on prefiltered coefficients) and
'd0c3-4ef' (D0 C3 4EF, the filter the paper warps with). Signals are periodic in their sample count, as
the frequency-domain path sees them, so both work on the same extended (padded or mirrored) volume.

The D0 C3 4EF kernel is derived here from its definition, not transcribed from Möller et al. (whose
coefficients we do not have): the symmetric piecewise polynomial w on integer pieces, support [-3, 3],
interpolating (w(0) = 1, w(±1) = w(±2) = 0), C3 everywhere (also at 0 and where it meets 0 at ±3), and
4EF (it reproduces cubics). Conditions and unknowns are linear, so solving them exactly (rationals) says:
support [-2, 2] is infeasible at any degree (its 4 taps are then the cubic Lagrange weights, only C0),
support [-3, 3] is infeasible up to degree 5, has exactly one solution at degree 6 (D0C3_4EF_PIECES),
and free parameters from degree 7 on (tests/test_spatial.py solves them again). Support [-4, 4] has
another unique one, of degree 5: had Möller et al. chosen another support or degree, theirs is another
kernel of the same name. It interpolates, so it samples the samples themselves: no prefilter.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np

FILTERS = ("linear", "catmull-rom", "bspline", "cubic", "d0c3-4ef")

# w(p + u) = sum_e D0C3_4EF_PIECES[p][e] u^e for |x| = p + u in [p, p + 1], u in [0, 1]; exact, so tests
# can check the definition without rounding (see the module docstring for where these come from).
D0C3_4EF_PIECES = tuple(tuple(Fraction(c) for c in piece) for piece in (
    (1, 0, "-17/8", 0, "7/3", "-3/2", "7/24"),
    (0, "-2/3", "5/4", "1/6", "-31/16", "13/8", "-7/16"),
    (0, "1/12", "-3/16", "-1/12", "13/24", "-1/2", "7/48"),
))
_D0C3_4EF = np.array(D0C3_4EF_PIECES, dtype=np.float64)  # (piece, power)
_D0C3_4EF_SLOPE = _D0C3_4EF[:, 1:] * np.arange(1, _D0C3_4EF.shape[1])  # dw/du, per piece


def kernel_taps(filter: str, t: np.ndarray, derivative: bool = False) -> tuple[range, list[np.ndarray]]:
    """(tap offsets, weights per offset) for fractional positions t in [0, 1) past a sample.

    derivative : the weights of the kernel's derivative (per sample) instead.
    """
    t = np.asarray(t, dtype=np.float64)
    if filter == "linear":
        return range(0, 2), ([-np.ones_like(t), np.ones_like(t)] if derivative else [1 - t, t])
    if filter == "d0c3-4ef":
        # offset k weighs w(t - k): |t - k| = t + |k| (piece -k, u = t) for k <= 0, k - t (piece k - 1,
        # u = 1 - t) for k >= 1, where d/dt = -d/du
        polyval = np.polynomial.polynomial.polyval
        if derivative:
            return range(-2, 4), ([polyval(t, _D0C3_4EF_SLOPE[p]) for p in (2, 1, 0)]
                                  + [-polyval(1 - t, _D0C3_4EF_SLOPE[p]) for p in (0, 1, 2)])
        return range(-2, 4), ([polyval(t, _D0C3_4EF[p]) for p in (2, 1, 0)]
                              + [polyval(1 - t, _D0C3_4EF[p]) for p in (0, 1, 2)])
    t2, t3 = t * t, t * t * t
    if filter == "catmull-rom":
        if derivative:
            return range(-1, 3), [(-3 * t2 + 4 * t - 1) / 2, (9 * t2 - 10 * t) / 2, (-9 * t2 + 8 * t + 1) / 2,
                                  (3 * t2 - 2 * t) / 2]
        return range(-1, 3), [(-t3 + 2 * t2 - t) / 2, (3 * t3 - 5 * t2 + 2) / 2, (-3 * t3 + 4 * t2 + t) / 2,
                              (t3 - t2) / 2]
    if filter in ("bspline", "cubic"):
        if derivative:
            return range(-1, 3), [-(1 - t) ** 2 / 2, (3 * t2 - 4 * t) / 2, (-3 * t2 + 2 * t + 1) / 2, t2 / 2]
        return range(-1, 3), [(1 - t) ** 3 / 6, (3 * t3 - 6 * t2 + 4) / 6, (-3 * t3 + 3 * t2 + 3 * t + 1) / 6,
                              t3 / 6]
    raise ValueError(f"unknown spatial filter {filter!r}")


@dataclass(frozen=True)
class Coefficients:
    """What the spatial filters sample: the extended volume (or its B-spline coefficients, 'cubic').

    The same layout as spectrum.Spectrum, so the pipeline treats both alike: data (n'z, n'y, n'x) real,
    padded_shape, offset of the original voxel (0, 0, 0), shape of the original volume.
    """

    data: np.ndarray
    padded_shape: tuple[int, int, int]
    offset: tuple[int, int, int]
    shape: tuple[int, int, int]


def prefilter(extended: np.ndarray, filter: str) -> np.ndarray:
    """The coefficients `filter` samples: for 'cubic' the periodic cubic B-spline coefficients (so the
    B-spline interpolates the samples), else the samples themselves."""
    if filter != "cubic":
        return extended
    from scipy import ndimage  # noqa: PLC0415 - only 'cubic' prefilters; scipy loads with the first frame

    return ndimage.spline_filter(extended, order=3, mode="grid-wrap", output=extended.dtype)


def spatial_resample_axis(data: np.ndarray, axis: int, positions: np.ndarray, filter: str,
                          derivative: bool = False) -> np.ndarray:
    """The filter's reconstruction along `axis` at `positions` (in samples; periodic), the twin of
    fourier.fourier_resample_axis. Returns (len(positions), *remaining axes), real."""
    n = data.shape[axis]
    positions = np.asarray(positions, dtype=np.float64)
    base = np.floor(positions)
    offsets, weights = kernel_taps(filter, positions - base, derivative)
    moved = np.moveaxis(data, axis, 0)
    out = np.zeros((len(positions),) + moved.shape[1:], dtype=data.dtype)
    for offset, weight in zip(offsets, weights, strict=True):
        taps = (base.astype(np.int64) + offset) % n
        out += weight.astype(data.dtype).reshape((-1,) + (1,) * (moved.ndim - 1)) * moved[taps]
    return out


def spatial_zoom_shift(slices: np.ndarray, out_shape: tuple[int, int], shift: np.ndarray, filter: str,
                       derivative: int | None = None) -> np.ndarray:
    """Sample real periodic slices (S, n_i, n_j) at (m + shift) * n / M with the filter, the twin of
    fourier.fourier_zoom_shift. derivative : {None, 0, 1}, the derivative along i or j (per sample)."""
    shift = np.asarray(shift, dtype=np.float64).reshape(-1, 2)
    out = slices
    for axis, m in ((1, out_shape[0]), (2, out_shape[1])):
        n = out.shape[axis]
        positions = (np.arange(m)[None, :] + shift[:, axis - 1, None]) * (n / m)  # (S, m)
        base = np.floor(positions)
        offsets, weights = kernel_taps(filter, positions - base, derivative == axis - 1)
        moved = np.moveaxis(out, axis, 1)  # (S, n, other)
        result = np.zeros((moved.shape[0], m) + moved.shape[2:], dtype=slices.dtype)
        rows = np.arange(moved.shape[0])[:, None]
        for offset, weight in zip(offsets, weights, strict=True):
            taps = (base.astype(np.int64) + offset) % n
            result += weight.astype(slices.dtype)[:, :, None] * moved[rows, taps]
        out = np.moveaxis(result, 1, axis)
    return out


def tap_matrix(n: int, positions: np.ndarray, filter: str, derivative: bool = False) -> np.ndarray:
    """W with (W @ x)[s] = the filter's reconstruction of the periodic samples x (n) at positions[s]."""
    positions = np.asarray(positions, dtype=np.float64)
    base = np.floor(positions)
    offsets, weights = kernel_taps(filter, positions - base, derivative)
    matrix = np.zeros((len(positions), n))
    rows = np.arange(len(positions))
    for offset, weight in zip(offsets, weights, strict=True):
        np.add.at(matrix, (rows, (base.astype(np.int64) + offset) % n), weight)
    return matrix


def spatial_sample_slice(slice_: np.ndarray, rows: np.ndarray, cols: np.ndarray, filter: str,
                         derivative: int | None = None) -> np.ndarray:
    """The filter's reconstruction of a real periodic slice (n_i, n_j) on the grid rows x cols (any positions, in
    samples): W_rows @ slice @ W_colsᵀ, the twin of fourier.fourier_sample_slice (the perspective shear-warp's
    per-slice scale). derivative : {None, 0, 1}, along i or j (per sample)."""
    n_i, n_j = slice_.shape
    w_rows = tap_matrix(n_i, rows, filter, derivative == 0).astype(slice_.dtype)
    w_cols = tap_matrix(n_j, cols, filter, derivative == 1).astype(slice_.dtype)
    return (w_rows @ slice_) @ w_cols.T
