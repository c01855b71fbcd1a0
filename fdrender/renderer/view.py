"""The camera as docs/design.md §1 defines it, and its shear-warp factorization (Lacroute) in index space.

Vectors here are (x, y, z); `index` coordinates are continuous voxel indices of the original volume,
whose voxel centre (x, y, z) sits at world ((x - (nx-1)/2) sx, ...). The volume's box is
[-0.5, n - 0.5) along each axis: the cells around the voxel centres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fdrender.scene import CameraSpec


# Slices of one view at most (orthographic and perspective): a sampling distance that asks for more is refused
# before its sample arrays are made (1e-6 voxel units would take 10^8 slices and gigabytes before any memory
# check); 512 voxels along a diagonal at sampling 0.01 take 89,000.
MAX_SLICES = 200_000
# Per-frame work is done a batch of slices at a time so peak memory stays bounded whatever the sampling distance:
# bytes of one slab of slices at most.
SLAB_BYTES = 256 * 2**20


def camera_frame(camera: CameraSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(forward f, right r', up u') world unit vectors: f = -e, and the roll turns r, u counter-clockwise."""
    phi, theta, rho = (math.radians(a) for a in (camera.azimuth, camera.elevation, camera.roll))
    eye = np.array([math.cos(theta) * math.cos(phi), math.cos(theta) * math.sin(phi), math.sin(theta)])
    right = np.array([-math.sin(phi), math.cos(phi), 0.0])
    up = np.cross(eye, right)
    rolled_right = math.cos(rho) * right + math.sin(rho) * up
    rolled_up = -math.sin(rho) * right + math.cos(rho) * up
    # cos(90 deg) is 6e-17, not 0: snap such residues so axis-aligned views are exactly axis-aligned
    return tuple(np.where(np.abs(v) < 1e-15, 0.0, v) for v in (-eye, rolled_right, rolled_up))


def voxel_unit(spacing: tuple[float, float, float]) -> float:
    """h = min(sx, sy, sz): the unit of zoom, sampling distance and x-ray integrals."""
    return float(min(spacing))


def default_size(shape_xyz: tuple[int, int, int], spacing: tuple[float, float, float],
                 zoom: float) -> tuple[int, int]:
    """(W, H) in which the whole box fits from any direction: its diagonal, in pixels, plus a border."""
    diagonal = math.sqrt(sum((n * s) ** 2 for n, s in zip(shape_xyz, spacing, strict=True)))
    side = int(math.ceil(diagonal / voxel_unit(spacing) * zoom)) + 2
    return side, side


def pixel_origins(camera: CameraSpec, size: tuple[int, int], spacing: tuple[float, float, float]) -> np.ndarray:
    """(H, W, 3) world points P of the pixel rays P + t f; row 0 is the top row."""
    width, height = size
    _, right, up = camera_frame(camera)
    pixel = voxel_unit(spacing) / camera.zoom
    across = (np.arange(width) - (width - 1) / 2) * pixel
    down = ((height - 1) / 2 - np.arange(height)) * pixel
    return (np.asarray(camera.target, dtype=np.float64)
            + across[None, :, None] * right + down[:, None, None] * up)


def world_to_index(points: np.ndarray, shape_xyz: tuple[int, int, int],
                   spacing: tuple[float, float, float]) -> np.ndarray:
    """Continuous (x, y, z) voxel indices of world points (..., 3)."""
    centre = (np.asarray(shape_xyz, dtype=np.float64) - 1) / 2
    return points / np.asarray(spacing, dtype=np.float64) + centre


@dataclass(frozen=True)
class Factorization:
    """A view split into slices along the principal axis k and a 2D warp.

    k, i, j : (x, y, z) axis numbers; i, j are the remaining axes in array order, so a slice is the
        (i, j) plane of the a[z, y, x] array; j is the one stored as a half spectrum.
    direction : the ray direction in index space (S^-1 f).
    slope : (d_i / d_k, d_j / d_k): how far a ray moves within a slice per unit of k.
    step_length : voxel units of path length per unit of k along a ray.
    """

    k: int
    i: int
    j: int
    direction: tuple[float, float, float]
    slope: tuple[float, float]
    step_length: float

    @property
    def front_to_back(self) -> int:
        """+1 when rays travel towards increasing k, else -1."""
        return 1 if self.direction[self.k] > 0 else -1


_SLICE_AXES = {2: (1, 0), 1: (2, 0), 0: (2, 1)}  # k -> (i, j): array order, x (or y) halved


def factorize(camera: CameraSpec, spacing: tuple[float, float, float]) -> Factorization:
    """Principal axis, slopes and step length of a view (ties go to the lower-numbered axis)."""
    forward, _, _ = camera_frame(camera)
    direction = forward / np.asarray(spacing, dtype=np.float64)
    k = int(np.argmax(np.abs(direction)))
    i, j = _SLICE_AXES[k]
    per_k = direction / direction[k]
    step_length = float(np.linalg.norm(per_k * np.asarray(spacing)) / voxel_unit(spacing))
    return Factorization(k=k, i=i, j=j, direction=tuple(float(v) for v in direction),
                         slope=(float(per_k[i]), float(per_k[j])), step_length=step_length)


def base_plane(fact: Factorization, origins: np.ndarray, k_ref: float) -> tuple[np.ndarray, np.ndarray]:
    """Where each ray (index-space origins (..., 3)) crosses the plane k = k_ref: its (i, j) there."""
    d = np.asarray(fact.direction)
    t = (k_ref - origins[..., fact.k]) / d[fact.k]
    return origins[..., fact.i] + t * d[fact.i], origins[..., fact.j] + t * d[fact.j]


def ray_samples(n_k: int, step_length: float, sampling_distance: float) -> tuple[np.ndarray, np.ndarray, float]:
    """k positions of the samples (ascending, centred in the box), their cells, and the spacing dk.

    Samples are sampling_distance apart along every ray. Each sample stands for the interval of the
    ray around it, cut to the box at the k faces: cells (count, 2) holds [k0, k1] per sample, so the
    cells tile the box's k range exactly.
    """
    dk = sampling_distance / step_length
    count = max(1, int(math.ceil(n_k / dk - 1e-9)))
    positions = (n_k - 1) / 2 + (np.arange(count) - (count - 1) / 2) * dk
    cells = np.clip(np.stack([positions - dk / 2, positions + dk / 2], axis=1), -0.5, n_k - 0.5)
    return positions, cells, dk


def box_coverage(origins: np.ndarray, direction: tuple[float, float, float],
                 shape_xyz: tuple[int, int, int]) -> np.ndarray:
    """True where the line origins + t direction (index space) crosses the box [-0.5, n - 0.5)^3."""
    t_near = np.full(origins.shape[:-1], -np.inf)
    t_far = np.full(origins.shape[:-1], np.inf)
    inside = np.ones(origins.shape[:-1], dtype=bool)
    for axis in range(3):
        lo, hi, d = -0.5, shape_xyz[axis] - 0.5, direction[axis]
        o = origins[..., axis]
        if abs(d) < 1e-15:
            inside &= (o >= lo) & (o < hi)
            continue
        t0, t1 = (lo - o) / d, (hi - o) / d
        t_near = np.maximum(t_near, np.minimum(t0, t1))
        t_far = np.minimum(t_far, np.maximum(t0, t1))
    return inside & (t_near < t_far)


@dataclass(frozen=True)
class SliceGrid:
    """One in-slice axis of the intermediate image.

    The slice's n' samples (preprocessed volume) are zoomed to m (m > n': the band-limited interpolant;
    m < n': an ideal low-pass to the m/2 bins below the new Nyquist, when minifying); the intermediate
    image samples the axis at start + g * delta (original index coordinates), g = 0 .. count - 1.
    """

    n: int  # original voxels along the axis: the box is [-0.5, n - 0.5)
    padded: int  # n' of the preprocessed volume
    offset: int  # preprocessed index of original voxel 0
    m: int
    delta: float
    start: float
    count: int


def slice_grid(n: int, padded: int, offset: int, sample: float, needed: tuple[float, float],
               swept: tuple[float, float], margin: int, fast_length) -> SliceGrid | None:
    """The intermediate image along one in-slice axis, or None where nothing of the box is in view.

    sample : the wanted intermediate sample spacing, in voxels of this axis; the grid's delta = n' / m
        is at most that (m is an FFT-friendly length), and delta > 1 (m < n') only when sample > 1.
    needed : the range of base-plane positions of the image's rays; swept : the range any slice covers.
    margin : samples kept beyond what is needed (the warp filter's support).
    """
    wanted = max(1, math.ceil(padded / sample - 1e-9))
    m = fast_length(wanted)
    if m >= padded:
        # magnifying (or close to 1): zero-padding, never below n'; an even n' gets m > n' so its
        # Nyquist bin is split into two bins
        m = fast_length(max(wanted, padded + (padded % 2 == 0)))
    # else minifying: the slice spectra are truncated to m bins (an ideal low-pass at the new
    # Nyquist), so the intermediate image is at about the output's rate and nothing aliases
    delta = padded / m
    lo, hi = max(needed[0], swept[0]), min(needed[1], swept[1])
    if lo > hi:
        return None
    start = lo - margin * delta
    count = int(math.ceil((hi - lo) / delta)) + 2 * margin + 1
    return SliceGrid(n=n, padded=padded, offset=offset, m=m, delta=delta, start=start, count=count)


@dataclass(frozen=True)
class SliceWindow:
    """The intermediate samples [first, stop) whose rays spend part of one sample's cell in the box.

    shift : the sub-sample shift of the zoomed slice (a phase ramp); rows : the zoomed slice's samples
    (periodic in m) for those intermediate samples; inside : (stop - first, 2), the k interval in which
    each of those rays is inside the box along this axis.
    """

    first: int
    stop: int
    shift: float
    rows: np.ndarray
    inside: np.ndarray


def slice_window(grid: SliceGrid, slope: float, k: float, cell: tuple[float, float], k_ref: float) -> SliceWindow:
    """Where the slice at k lands on one axis of the intermediate image (the shear of its rays).

    The ray through intermediate sample g is at start + g delta + slope (k - k_ref) on this axis.
    """
    lo, hi = -0.5, grid.n - 0.5
    origin = grid.start + slope * (k - k_ref)
    u = (origin + grid.offset) / grid.delta
    whole = math.floor(u)
    if abs(slope) < 1e-12:  # the ray stays at one position along this axis: [lo, hi) holds it or not
        first = max(0, math.ceil((lo - origin) / grid.delta - 1e-9))
        stop = min(grid.count, math.ceil((hi - origin) / grid.delta - 1e-9))
    else:  # over the cell the ray moves by slope * (cell - k): it must overlap [lo, hi) by some length
        reach = sorted(slope * (c - k) for c in cell)
        first = max(0, math.floor((lo - reach[1] - origin) / grid.delta) + 1)
        stop = min(grid.count, math.ceil((hi - reach[0] - origin) / grid.delta))
    g = np.arange(first, max(first, stop))
    base = grid.start + g * grid.delta
    if abs(slope) < 1e-12:
        inside = np.tile([-np.inf, np.inf], (len(g), 1))
    else:
        ends = k_ref + (np.stack([lo - base, hi - base], axis=1)) / slope
        inside = np.sort(ends, axis=1)
    return SliceWindow(first=first, stop=max(first, stop), shift=u - whole, rows=(g + whole) % grid.m, inside=inside)


def slice_windows(grid: SliceGrid, slope: float, ks: np.ndarray, cells: np.ndarray,
                  k_ref: float, bounds: tuple[float, float] | None = None) -> list[SliceWindow]:
    """slice_window of every slice (ks (count,), cells (count, 2)) at once: the same windows, bit for bit.

    The per-slice scalars are computed as arrays, in the same order of operations; a ray's k interval
    inside the box depends only on its intermediate sample g, so every window's `inside` is a view of
    one table over the grid instead of a new array per slice. bounds : the kept (lo, hi) along this axis
    (a crop box's; None: the box's, [-0.5, n - 0.5)).
    """
    ks, cells = np.asarray(ks, dtype=np.float64), np.asarray(cells, dtype=np.float64).reshape(-1, 2)
    lo, hi = (-0.5, grid.n - 0.5) if bounds is None else bounds
    origin = grid.start + slope * (ks - k_ref)
    u = (origin + grid.offset) / grid.delta
    whole = np.floor(u)
    if abs(slope) < 1e-12:
        first = np.maximum(0, np.ceil((lo - origin) / grid.delta - 1e-9))
        stop = np.minimum(grid.count, np.ceil((hi - origin) / grid.delta - 1e-9))
        inside = np.tile([-np.inf, np.inf], (grid.count, 1))
    else:
        reach = slope * (cells - ks[:, None])
        first = np.maximum(0, np.floor((lo - reach.max(axis=1) - origin) / grid.delta) + 1)
        stop = np.minimum(grid.count, np.ceil((hi - reach.min(axis=1) - origin) / grid.delta))
        base = grid.start + np.arange(grid.count) * grid.delta
        inside = np.sort(k_ref + (np.stack([lo - base, hi - base], axis=1)) / slope, axis=1)
    windows = []
    for f, e, w, shift in zip(first.tolist(), stop.tolist(), whole.tolist(), (u - whole).tolist(), strict=True):
        f, e, w = int(f), int(max(f, e)), int(w)
        windows.append(SliceWindow(first=f, stop=e, shift=shift, rows=np.arange(f + w, e + w) % grid.m,
                                   inside=inside[f:e]))
    return windows


def reach_of_remaining(bounds) -> list[tuple[slice, slice]]:
    """For each slice, from its window's (i0, i1, j0, j1) and those after it, the intermediate samples it or any
    later slice reaches (their bounding box; empty windows reach nothing): where a frame's later slices can still
    change its image."""
    out, box = [], None
    for i0, i1, j0, j1 in reversed(list(bounds)):
        if i1 > i0 and j1 > j0:
            box = (i0, i1, j0, j1) if box is None else (min(box[0], i0), max(box[1], i1), min(box[2], j0),
                                                         max(box[3], j1))
        out.append((slice(0, 0), slice(0, 0)) if box is None else (slice(int(box[0]), int(box[1])),
                                                                   slice(int(box[2]), int(box[3]))))
    return out[::-1]


def cell_weights(cell: tuple[float, float], dk: float, inside_i: np.ndarray, inside_j: np.ndarray):
    """Quadrature weights of one slice's samples: the share of the cell each ray spends in the box.

    A scalar where every ray crosses the whole cell (the interior), else (len(inside_i), len(inside_j)).
    Exact lengths make a constant field integrate exactly, whichever face a ray leaves by.
    """
    c0, c1 = cell
    full = (c1 - c0) / dk
    cut_i = np.flatnonzero((inside_i[:, 0] > c0) | (inside_i[:, 1] < c1))
    cut_j = np.flatnonzero((inside_j[:, 0] > c0) | (inside_j[:, 1] < c1))
    if len(cut_i) == 0 and len(cut_j) == 0:
        return full

    def exact(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        start = np.maximum(np.maximum.outer(a[:, 0], b[:, 0]), c0)
        end = np.minimum(np.minimum.outer(a[:, 1], b[:, 1]), c1)
        return np.clip(end - start, 0, None) / dk

    weights = np.full((len(inside_i), len(inside_j)), full)
    weights[cut_i, :] = exact(inside_i[cut_i], inside_j)
    weights[:, cut_j] = exact(inside_i, inside_j[cut_j])
    return weights


def cell_path(cell: tuple[float, float], dk: float, inside_i: np.ndarray, inside_j: np.ndarray, distance: float,
              dtype, kernels=None) -> np.ndarray:
    """The path each sample stands for (modes.accumulate's: cell_weights in `dtype` times the sampling distance in
    `dtype`), 0-d where every ray crosses the whole cell; kernels (where the caller has them loaded): the cut
    windows' array in one compiled pass (kernels.cell_paths, the same bits), not a float64 weights array first."""
    dtype = np.dtype(dtype)
    if kernels is None:
        return np.asarray(cell_weights(cell, dk, inside_i, inside_j), dtype=dtype) * dtype.type(distance)
    c0, c1 = float(cell[0]), float(cell[1])
    if not kernels.cuts_cell(inside_i, inside_j, c0, c1):  # cell_weights' scalar
        return np.asarray((c1 - c0) / dk, dtype=dtype) * dtype.type(distance)
    out = np.empty((len(inside_i), len(inside_j)), dtype=dtype)
    kernels.cell_paths(inside_i, inside_j, c0, c1, float(dk), dtype.type(distance), out)
    return out


@dataclass(frozen=True)
class Region:
    """What of the volume is rendered, in index space: the box [-0.5, n - 0.5) cut to the crop box
    (low, high per axis (x, y, z)), and the clip half-spaces, each (normal, c) keeping normal . index >= c."""

    low: tuple[float, float, float]
    high: tuple[float, float, float]
    planes: tuple[tuple[tuple[float, float, float], float], ...] = ()
    cut: bool = False  # anything cut away from the box (crop or clip): False renders exactly as before them


def box_region(shape_xyz: tuple[int, int, int]) -> Region:
    return Region(low=(-0.5, -0.5, -0.5), high=tuple(n - 0.5 for n in shape_xyz))


def kept_region(crop, clips, shape_xyz: tuple[int, int, int], spacing: tuple[float, float, float],
                source: str = "scene") -> Region:
    """The Region of a scene's volume.crop (world ((min), (max)) or None) and render.clip planes (world point,
    normal): world p is index (p / s + (n - 1) / 2) (docs/design.md §1, world space). SceneError where the crop
    box misses the volume's box."""
    from fdrender.errors import SceneError  # noqa: PLC0415 - only a bad crop needs it

    box = box_region(shape_xyz)
    if crop is None and not clips:
        return box
    centre = [(n - 1) / 2 for n in shape_xyz]
    low, high = list(box.low), list(box.high)
    if crop is not None:
        for axis, name in enumerate("xyz"):
            low[axis] = max(low[axis], crop[0][axis] / spacing[axis] + centre[axis])
            high[axis] = min(high[axis], crop[1][axis] / spacing[axis] + centre[axis])
            if not low[axis] < high[axis]:
                half = [(n * s) / 2 for n, s in zip(shape_xyz, spacing, strict=True)]
                raise SceneError(
                    f"{source}: volume.crop: outside the volume along {name} (got min = {crop[0][axis]:g}, "
                    f"max = {crop[1][axis]:g}; expected a box that overlaps the volume's, "
                    f"{-half[axis]:g} .. {half[axis]:g} along {name} in world units)")
    planes = []
    for clip in clips:
        # (p - point) . normal = sum_a normal_a s_a (index_a - centre_a) - point . normal
        normal = tuple(float(clip.normal[a] * spacing[a]) for a in range(3))
        c = sum(normal[a] * centre[a] for a in range(3)) + sum(p * q for p, q in zip(clip.point, clip.normal, strict=True))
        planes.append((normal, float(c)))
    return Region(low=tuple(low), high=tuple(high), planes=tuple(planes), cut=True)


def kept_span(origins: np.ndarray, step: np.ndarray, k_axis: int, region: Region) -> tuple[np.ndarray, np.ndarray]:
    """(k_in, k_out) of each ray origin + (k - origin_k) step (index space) inside the region: the box cut to
    the crop box and to every clip half-space (empty: in >= out). The slice pass weighs its samples by it and
    iso solves each pixel's ray on it, so every mode renders the same part of each ray."""
    k_in = np.full(origins.shape[:-1], -np.inf)
    k_out = np.full(origins.shape[:-1], np.inf)
    for axis in range(3):
        lo, hi = region.low[axis], region.high[axis]
        o = origins[..., axis] - origins[..., k_axis] * step[axis]  # the ray at k = 0
        if abs(step[axis]) < 1e-15:
            outside = (o < lo) | (o >= hi)
            k_in, k_out = np.where(outside, np.inf, k_in), np.where(outside, -np.inf, k_out)
            continue
        t0, t1 = (lo - o) / step[axis], (hi - o) / step[axis]
        k_in, k_out = np.maximum(k_in, np.minimum(t0, t1)), np.minimum(k_out, np.maximum(t0, t1))
    for normal, c in region.planes:
        rate = float(np.dot(normal, step))  # d(normal . point) / dk along every ray
        at_zero = origins @ np.asarray(normal) - origins[..., k_axis] * rate - c
        if abs(rate) < 1e-12 * math.sqrt(np.dot(normal, normal)):
            k_in = np.where(at_zero < 0, np.inf, k_in)
            continue
        crossing = -at_zero / rate
        if rate > 0:
            k_in = np.maximum(k_in, crossing)
        else:
            k_out = np.minimum(k_out, crossing)
    return k_in, k_out


def plane_spans(region: Region, fact: Factorization, grids: tuple[SliceGrid, SliceGrid],
                k_ref: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(lo, hi) tables (G_i, G_j): the k interval each intermediate ray keeps of the clip half-spaces; None
    without clip planes."""
    if not region.planes:
        return None
    grid_i, grid_j = grids
    origins = np.zeros((grid_i.count, grid_j.count, 3))
    origins[..., fact.i] = (grid_i.start + np.arange(grid_i.count) * grid_i.delta)[:, None]
    origins[..., fact.j] = (grid_j.start + np.arange(grid_j.count) * grid_j.delta)[None, :]
    origins[..., fact.k] = k_ref
    step = np.asarray(fact.direction) / fact.direction[fact.k]
    planes_only = Region(low=(-np.inf,) * 3, high=(np.inf,) * 3, planes=region.planes, cut=True)
    return kept_span(origins, step, fact.k, planes_only)


def clipped_weights(weights, cell: tuple[float, float], dk: float, inside_i: np.ndarray, inside_j: np.ndarray,
                    lo: np.ndarray, hi: np.ndarray):
    """cell_weights cut to the clip planes' spans (lo, hi over the window): each ray's share of the cell inside
    the box and every half-space, exact. `weights` itself where no plane cuts this cell for any ray of the
    window; None where none of them keeps any of it."""
    c0, c1 = cell
    if lo.size == 0 or (lo.max() <= c0 and hi.min() >= c1):
        return weights
    if lo.min() >= c1 or hi.max() <= c0:
        return None
    start = np.maximum(np.maximum(np.maximum.outer(inside_i[:, 0], inside_j[:, 0]), c0), lo)
    end = np.minimum(np.minimum(np.minimum.outer(inside_i[:, 1], inside_j[:, 1]), c1), hi)
    return np.clip(end - start, 0, None) / dk
