"""render.gradients: how a shaded frame finds each sample's gradient from the zoomed slices (docs/speed.md, Shading gradients).

"spectral": the derivative theorem on every axis, three more zoomed streams per slice (and a second resampling
along k). "slice": d/di and d/dj by a central difference of the zoomed value slice, d/dk by the derivative theorem
(one more stream). "differences": d/di and d/dj as "slice", and the derivative along the ray by a central
difference of the neighbouring slices at the same intermediate pixel, d/dk = d/dray - slope_i d/di - slope_j d/dj
(no more streams). "auto", the default, chooses per frame from its grids (choose).

A zoomed slice is the band-limited interpolant sampled m/n times denser than the voxels, periodic in m, so a wide
central difference on it (and on the ray's samples, sampling_distance apart) is close to the exact derivative
wherever the data's spectrum is well below the grid's Nyquist. The differences are taken only where the value can
be seen (a point-sampled composite's transfer function gives it opacity); elsewhere the gradient is 0, which no
visible sample reads.
"""

from __future__ import annotations

import math

import numpy as np

# Half-width p of the central differences (order 2p): chosen in docs/speed.md's gradient chart.
HALF_WIDTH = 4


def coefficients(half_width: int | None = None) -> np.ndarray:
    """c_t, t = 1..p, of the order-2p central first difference f'(x) ~ sum_t c_t (f(x + t) - f(x - t));
    p = HALF_WIDTH unless given."""
    p = HALF_WIDTH if half_width is None else half_width
    return np.array([(-1) ** (t + 1) * math.factorial(p) ** 2 / (t * math.factorial(p - t) * math.factorial(p + t))
                     for t in range(1, p + 1)])


def streams(option: str | None) -> tuple[str, ...]:
    """The derivative streams an option zooms: ("i", "j", "k") spectral, ("k",) slice, () differences or none."""
    return {"spectral": ("i", "j", "k"), "slice": ("k",)}.get(option, ())


# "auto" takes differences across the slices where the intermediate image samples them at least this finely (in
# voxels), and along the rays where the slices are at most this far apart along k: there the chart's normals
# matched the derivative theorem's to float32's floor, coarser they were up to 60x further off (docs/speed.md)
FINE_ENOUGH = 0.5


def choose(delta: float, dk: float) -> str:
    """render.gradients = "auto" for a frame whose intermediate samples are `delta` voxels apart (the coarser axis)
    and whose slices `dk` voxels apart along k: "differences" where both are fine enough, "slice" where only the
    slices' grid is, else "spectral"."""
    if delta > FINE_ENOUGH * (1 + 1e-9):
        return "spectral"
    return "differences" if dk <= FINE_ENOUGH * (1 + 1e-9) else "slice"


def whole_and_shift(start: float, offset: int, delta: float, slope: float, ks: np.ndarray,
                    k_ref: float) -> tuple[np.ndarray, np.ndarray]:
    """(whole, shift) of each slice at view k `ks` along one axis: intermediate sample g reads row
    (g + whole) mod m of the slice zoomed with `shift` (view.slice_windows' formula, the same bits)."""
    origin = start + slope * (np.asarray(ks, dtype=np.float64) - k_ref)
    u = (origin + offset) / delta
    whole = np.floor(u)
    return whole.astype(np.int64), u - whole


def visible_range(scene, sampling_distance: float) -> tuple[float, float]:
    """[lo, hi] of the values whose samples can add to a composite: outside it a point-sampled transfer function
    gives every path length opacity 0, so no gradient there is ever read. (-inf, inf) where a gradient counts
    everywhere (pre-integrated segments, which span two samples; iso's crossings)."""
    if scene.render.mode != "composite" or scene.transfer_function.integration != "point":
        return -np.inf, np.inf
    from fdrender.renderer import optics  # noqa: PLC0415

    table = optics.classification_table(scene.transfer_function, np.dtype(scene.render.precision).type(sampling_distance))
    return table.visible_lo, table.visible_hi


class Ring:
    """The zoomed value slices of a frame by index along the rays (halo slices before the first and after the last
    included), for the differences along the ray: batches are added as they are made and dropped once no later
    slice's stencil reaches them."""

    def __init__(self):
        self._batches: dict[int, np.ndarray] = {}  # first index -> (S, m_i, m_j)

    def add(self, first: int, zoomed: np.ndarray) -> None:
        self._batches[first] = zoomed

    def plane(self, index: int) -> np.ndarray:
        for first, zoomed in list(self._batches.items()):  # a snapshot: the frame's thread adds and drops
            if first <= index < first + len(zoomed):
                return zoomed[index - first]
        raise KeyError(index)

    def reaches(self) -> int:
        """One past the last index held."""
        return max(first + len(zoomed) for first, zoomed in self._batches.items())

    def drop_before(self, index: int) -> None:
        for first in [f for f, z in self._batches.items() if f + len(z) <= index]:
            del self._batches[first]


def difference_gradient(planes, whole_i, whole_j, first_i: int, first_j: int, coefficients_: np.ndarray,
                        scale: tuple[float, float], along_ray: bool, slopes: tuple[float, float], per_k: float,
                        k_values, visible: tuple[float, float], axes: tuple[int, int, int], spacing,
                        out: np.ndarray) -> np.ndarray:
    """numpy's reference of kernels.difference_gradient: one slice window's world gradient (3, h, w) into `out`.

    planes : 2p + 1 zoomed slices (m_i, m_j), the window's slice in the middle and its neighbours along the rays
        (along_ray), or the window's slice alone. whole_i, whole_j : (2p + 1,) each plane's row offsets:
        intermediate sample (first_i + a, first_j + b) is plane q's sample ((first_i + a + whole_i[q]) mod m_i, ...).
    scale : zoomed samples per voxel along i and j (m / n). slopes : the ray's di/dk and dj/dk; per_k : 1 / the k
        step between neighbouring slices (signed). k_values : (h, w) d/dk per voxel where not along_ray.
    visible : values outside [lo, hi] get gradient 0. axes : the world axes of i, j, k. spacing : per world axis.
    """
    half = len(coefficients_)
    mid = len(planes) // 2
    m_i, m_j = planes[mid].shape
    h, w = out.shape[1:]
    a, b = np.arange(h), np.arange(w)
    # the arithmetic in the planes' type (float32 for float32 volumes), each constant rounded to it once, the sums
    # in this order: kernels.difference_gradient's, bit for bit. float32's rounding of the 8-term sums (~1e-7
    # relative) is far below the order-8 differences' own truncation error (1.9e-4 at a quarter of Nyquist)
    kind = planes[mid].dtype.type
    c = [kind(x) for x in coefficients_]
    inverse = 1.0 / np.asarray(spacing, dtype=np.float64)

    def at(q: int, di: int = 0, dj: int = 0) -> np.ndarray:
        rows = (first_i + a + whole_i[q] + di) % m_i
        cols = (first_j + b + whole_j[q] + dj) % m_j
        return planes[q][np.ix_(rows, cols)]

    def difference(pairs) -> np.ndarray:
        total = c[0] * (pairs[0][0] - pairs[0][1])
        for t in range(1, half):
            total = total + c[t] * (pairs[t][0] - pairs[t][1])
        return total

    d_i = difference([(at(mid, t, 0), at(mid, -t, 0)) for t in range(1, half + 1)])
    d_j = difference([(at(mid, 0, t), at(mid, 0, -t)) for t in range(1, half + 1)])
    if along_ray:
        d_r = difference([(at(mid + t), at(mid - t)) for t in range(1, half + 1)])
        d_k = d_r * kind(per_k) - kind(slopes[0] * scale[0]) * d_i - kind(slopes[1] * scale[1]) * d_j
    else:
        d_k = np.asarray(k_values) + kind(0)
    value = at(mid).astype(np.float64)  # compared exactly
    seen = (value >= visible[0]) & (value <= visible[1])
    to_world = (kind(scale[0] * inverse[axes[0]]), kind(scale[1] * inverse[axes[1]]), kind(inverse[axes[2]]))
    for axis, d, s in zip(axes, (d_i, d_j, d_k), to_world, strict=True):
        out[axis] = np.where(seen, d * s, 0)
    return out
