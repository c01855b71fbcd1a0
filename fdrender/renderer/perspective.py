"""Perspective projection (docs/design.md §1): the eye, each pixel's ray, and Lacroute's perspective shear-warp.

Index space as in renderer/view.py. The eye E sits outside the box along the principal axis k (its k lies
outside the box's k range), so every ray that meets the box crosses the slices in one order, and the ray
through intermediate sample (a, b) of the base plane k = k_ref is at E + (k - E_k) (Δi_a, Δj_b, 1) on slice k:
slice k is the base plane scaled by σ(k) = (k - E_k) / (k_ref - E_k) about the eye's projection. Each slice's
interpolant is evaluated exactly on its own scaled and shifted grid (Method.sample_slice: fourier's matrix
transform, fourier.fourier_sample_slice, or a spatial filter's taps), and the final pixels read the intermediate image where their rays cross the base plane (a projective map of the
pixel grid, computed per pixel).

Sampling rule along the diverging rays: the slices are one uniform grid Δk apart, Δk = sampling_distance /
L_max, L_max the largest path length per unit of k of any intermediate ray that meets the kept region, so no
ray's samples are further apart than sampling_distance; each sample is weighted by its own ray's path length
(Δk · L per whole cell, cut exactly to the box, crop and clip planes as in orthographic views), so a constant
integrates to every ray's exact path length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from fdrender.errors import ResourceError, SceneError
from fdrender.renderer import methods, modes, optics, view
from fdrender.renderer.warp import MARGIN
from fdrender.scene import CameraSpec, Scene

# Where a pixel's ray never reaches the slices: far outside the intermediate image, so the warp reads zeros.
_OUTSIDE = -1e6


def eye_point(camera: CameraSpec) -> np.ndarray:
    """E = target + distance e, world (docs/design.md §1)."""
    forward, _, _ = view.camera_frame(camera)
    return np.asarray(camera.target, dtype=np.float64) - camera.distance * forward


def pixel_rays(camera: CameraSpec, size: tuple[int, int], spacing) -> tuple[np.ndarray, np.ndarray]:
    """(E (3,), d (H, W, 3)): the eye and each pixel's unit world direction d = (Q - E) / |Q - E|, Q the point its
    orthographic ray starts from (view.pixel_origins)."""
    eye = eye_point(camera)
    towards = view.pixel_origins(camera, size, spacing) - eye
    return eye, towards / np.linalg.norm(towards, axis=-1, keepdims=True)


def ray_spans(origin: np.ndarray, direction: np.ndarray, region: view.Region) -> tuple[np.ndarray, np.ndarray]:
    """(t_in, t_out) of the rays origin + t direction (index space; origin (3,) or (..., 3), direction (..., 3))
    inside the region (the box cut to the crop box and the clip half-spaces), t >= 0: from the eye on."""
    direction = np.asarray(direction, dtype=np.float64)
    origin = np.broadcast_to(np.asarray(origin, dtype=np.float64), direction.shape)
    t_in = np.zeros(direction.shape[:-1])
    t_out = np.full(direction.shape[:-1], np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis in range(3):
            lo, hi, d, o = region.low[axis], region.high[axis], direction[..., axis], origin[..., axis]
            flat = np.abs(d) < 1e-15
            t0, t1 = (lo - o) / np.where(flat, 1, d), (hi - o) / np.where(flat, 1, d)
            outside = flat & ((o < lo) | (o >= hi))
            t_in = np.where(flat, t_in, np.maximum(t_in, np.minimum(t0, t1)))
            t_out = np.where(flat, t_out, np.minimum(t_out, np.maximum(t0, t1)))
            t_out = np.where(outside, -np.inf, t_out)
        for normal, c in region.planes:
            rate = direction @ np.asarray(normal)
            at_zero = origin @ np.asarray(normal) - c
            flat = np.abs(rate) < 1e-12 * math.sqrt(np.dot(normal, normal))
            crossing = -at_zero / np.where(flat, 1, rate)
            t_in = np.where(~flat & (rate > 0), np.maximum(t_in, crossing), t_in)
            t_out = np.where(~flat & (rate < 0), np.minimum(t_out, crossing), t_out)
            t_out = np.where(flat & (at_zero < 0), -np.inf, t_out)
    return t_in, t_out


def check_eye(camera: CameraSpec, shape_xyz, spacing, source: str) -> None:
    """SceneError naming camera.distance where the eye is not outside the volume's box."""
    half = np.asarray(shape_xyz, dtype=np.float64) * np.asarray(spacing, dtype=np.float64) / 2
    eye = eye_point(camera)
    if np.any(np.abs(eye) > half):
        return
    # the distances along e from the target at which the eye would be inside the box: (t0, t1)
    back = -view.camera_frame(camera)[0]
    target = np.asarray(camera.target, dtype=np.float64)
    box = view.Region(low=tuple(-half), high=tuple(half))
    t0, t1 = (float(v[0]) for v in ray_spans(target, back[None], box))
    rule = f"more than {t1:.6g}" if t0 <= 0 else f"less than {t0:.6g} or more than {t1:.6g}"
    raise SceneError(f"{source}: camera.distance: puts the eye inside the volume's box (got {camera.distance:g}; "
                     f"expected {rule} world units from camera.target in this view, an eye outside the box)")


def check_supported(scene: Scene, camera: CameraSpec) -> None:
    """SceneError naming camera.projection for what perspective cannot render yet."""
    source = str(scene.source or "scene")
    if camera.distance is None:
        raise SceneError(f'{source}: camera.distance: missing, required when camera.projection = "perspective" '
                         "(expected a number > 0, the world distance from the eye to camera.target)")
    if methods.get(scene.render.method).voxel_slices:
        raise SceneError(f'{source}: camera.projection: "perspective" needs a method that resamples its slices '
                         f'(got render.method = "{scene.render.method}"; expected "fourier" or a spatial filter, or '
                         'camera.projection = "orthographic")')
    if scene.render.mode not in ("xray", "mip", "composite", "iso"):
        raise SceneError(f'{source}: camera.projection: "perspective" renders render.mode = "xray", "mip", '
                         f'"composite" and "iso" (got render.mode = "{scene.render.mode}"; expected one of those, or '
                         'camera.projection = "orthographic")')


@dataclass(frozen=True)
class Grid:
    """One axis of the intermediate image: samples start + g delta (original index coordinates) of the base plane."""

    start: float
    delta: float
    count: int

    def positions(self) -> np.ndarray:
        return self.start + np.arange(self.count) * self.delta


@dataclass(frozen=True)
class PerspectivePlan:
    """The geometry of one perspective frame."""

    size: tuple[int, int]
    k: int
    i: int
    j: int
    eye: np.ndarray  # index space (x, y, z)
    k_ref: float
    positions: np.ndarray  # k of the slices, front to back
    cells: np.ndarray  # (slices, 2): the k interval each slice's samples stand for
    dk: float
    grids: tuple[Grid, Grid] | None  # None: nothing of the region is in view
    rows: np.ndarray  # (H, W) where each pixel's ray crosses the base plane, in intermediate samples
    cols: np.ndarray
    covered: np.ndarray  # (H, W) the pixel's ray keeps some of its path in the region
    region: view.Region
    forward: np.ndarray  # f, world: the lights' view direction
    slopes: tuple[np.ndarray, np.ndarray] | None = None  # (Δi (G_i,), Δj (G_j,)): ray displacement per unit of k
    lengths: np.ndarray | None = None  # (G_i, G_j) voxel units of path per unit of k of each intermediate ray
    directions: np.ndarray | None = None  # (H, W, 3) each pixel's direction in index space (d / spacing)
    sampling_distance: float = 0.5  # the longest ray's, voxel units

    @property
    def sign(self) -> int:
        """+1 where the rays run towards increasing k."""
        return 1 if self.eye[self.k] < self.k_ref else -1

    def pixel_spans(self) -> tuple[np.ndarray, np.ndarray]:
        """(k_in, k_out) of each pixel's ray (flat) inside the region, k_in <= k_out where it keeps some."""
        t_in, t_out = ray_spans(self.eye, self.directions, self.region)
        rate = self.directions[..., self.k]
        ends = self.eye[self.k] + np.stack([t_in, t_out]) * rate
        kept = t_in < t_out
        return (np.where(kept, ends.min(axis=0), np.inf).ravel(), np.where(kept, ends.max(axis=0), -np.inf).ravel())


def _principal_axis(eye: np.ndarray, forward_index: np.ndarray, shape_xyz) -> int:
    """The axis of the largest component of f in index space among those the eye is outside the box along."""
    outside = [a for a in range(3) if eye[a] < -0.5 or eye[a] > shape_xyz[a] - 0.5]
    return max(outside, key=lambda a: (abs(forward_index[a]), -a))


def plan_view(prepared, scene: Scene, camera: CameraSpec) -> PerspectivePlan:
    """Factorize a perspective view: principal axis, slices, the intermediate grid and each pixel's place on it.

    iso brackets at the data's rate (Mode.bracket_rates), each final pixel then solved on its own ray: its
    intermediate rays are at most the orthographic bracket's spacing apart on every slice, not the pixels'."""
    spec, spacing, render = prepared.spectrum, prepared.spacing, scene.render
    source = str(scene.source or "scene")
    check_supported(scene, camera)
    shape_xyz = spec.shape[::-1]
    check_eye(camera, shape_xyz, spacing, source)
    size = camera.size or view.default_size(shape_xyz, spacing, camera.zoom)
    forward = view.camera_frame(camera)[0]
    eye_world, directions = pixel_rays(camera, size, spacing)
    eye = view.world_to_index(eye_world, shape_xyz, spacing)
    d = directions / np.asarray(spacing)  # index space
    k = _principal_axis(eye, forward / np.asarray(spacing), shape_xyz)
    i, j = view._SLICE_AXES[k]
    n_k = shape_xyz[k]
    k_ref = (n_k - 1) / 2
    region = view.kept_region(scene.volume.crop, render.clip, shape_xyz, spacing, source)
    t_in, t_out = ray_spans(eye, d, region)
    covered = t_in < t_out
    toward = (k_ref - eye[k]) * d[..., k] > 0  # the ray runs towards the slices
    with np.errstate(divide="ignore", invalid="ignore"):
        t_base = np.where(toward, (k_ref - eye[k]) / d[..., k], np.nan)
    base_i, base_j = eye[i] + t_base * d[..., i], eye[j] + t_base * d[..., j]
    h = view.voxel_unit(spacing)
    empty = PerspectivePlan(size=size, k=k, i=i, j=j, eye=eye, k_ref=k_ref, positions=np.zeros(0),
                            cells=np.zeros((0, 2)), dk=1.0, grids=None, rows=np.zeros(size[::-1]),
                            cols=np.zeros(size[::-1]), covered=covered, region=region, forward=forward)
    if not covered.any():
        return empty
    # the intermediate sample spacing: the final rays' pitch on the base plane is at least the pixel's times the
    # ratio of its depth there to the target's, so the nearest crossing sets it
    depth = t_base[covered] * ((d[covered] * np.asarray(spacing)) @ forward)  # world depth of the crossing along f
    scale = min(1.0, float(depth.min()) / camera.distance)
    pixel = h / (camera.zoom * render.warp_oversampling) * scale
    # the base-plane positions any ray through the region reaches: the region's corners seen from the eye
    corners = np.array(np.meshgrid(*[(region.low[a], region.high[a]) for a in range(3)], indexing="ij")).reshape(3, -1).T
    reach = (k_ref - eye[k]) / (corners[:, k] - eye[k])
    rates = modes.get(render.mode).bracket_rates(scene, camera)
    sampling_distance = render.sampling_distance
    if rates is not None:  # on slice k the rays are σ(k) times the base plane's spacing apart: the farthest sets it
        pixel, sampling_distance = h / rates[0] * float(reach.min()), rates[1]
    grids = []
    for axis, along in ((i, base_i), (j, base_j)):
        swept = eye[axis] + reach * (corners[:, axis] - eye[axis])
        lo, hi = max(np.nanmin(along[covered]), swept.min()), min(np.nanmax(along[covered]), swept.max())
        delta = pixel / spacing[axis]
        if lo > hi:
            return empty
        grids.append(Grid(start=lo - MARGIN * delta, delta=delta, count=int(math.ceil((hi - lo) / delta)) + 2 * MARGIN + 1))
    count = grids[0].count * grids[1].count
    if count * 64 > prepared.memory_limit:
        raise ResourceError(f"{source}: camera.distance: this perspective view's intermediate image has {count} "
                            "samples, more than the memory limit holds (move the eye further, reduce camera.zoom, "
                            "or raise --memory-limit)")
    slope_i = (grids[0].positions() - eye[i]) / (k_ref - eye[k])
    slope_j = (grids[1].positions() - eye[j]) / (k_ref - eye[k])
    lengths = np.sqrt((slope_i[:, None] * spacing[i]) ** 2 + (slope_j[None, :] * spacing[j]) ** 2
                      + spacing[k] ** 2) / h
    # the longest path per k of an intermediate ray that meets the region sets the slices' spacing
    ray_dir = np.zeros((grids[0].count, grids[1].count, 3))
    ray_dir[..., i], ray_dir[..., j], ray_dir[..., k] = slope_i[:, None], slope_j[None, :], 1.0
    if (k_ref - eye[k]) < 0:
        ray_dir = -ray_dir
    r_in, r_out = ray_spans(eye, ray_dir, region)
    meets = r_in < r_out
    if not meets.any():
        return empty
    longest = float(lengths[meets].max())
    slices = math.ceil(n_k * longest / sampling_distance)
    if slices > view.MAX_SLICES:
        raise ResourceError(f"{source}: render.sampling_distance: this view would take {slices} slices (got "
                            f"{sampling_distance:g}; expected at least {n_k * longest / view.MAX_SLICES:.3g} voxel units, "
                            f"{view.MAX_SLICES} slices at most)")
    positions, cells, dk = view.ray_samples(n_k, longest, sampling_distance)
    if eye[k] > k_ref:
        positions, cells = positions[::-1], cells[::-1]
    if region.cut:
        cells = np.clip(cells, region.low[k], region.high[k])
        kept = cells[:, 1] > cells[:, 0]
        positions, cells = positions[kept], cells[kept]
    rows = np.where(toward, (base_i - grids[0].start) / grids[0].delta, _OUTSIDE)
    cols = np.where(toward, (base_j - grids[1].start) / grids[1].delta, _OUTSIDE)
    return PerspectivePlan(size=size, k=k, i=i, j=j, eye=eye, k_ref=k_ref, positions=positions, cells=cells, dk=dk,
                           grids=tuple(grids), rows=rows, cols=cols, covered=covered, region=region, forward=forward,
                           slopes=(slope_i, slope_j), lengths=lengths, directions=d, sampling_distance=sampling_distance)


def _inside(eye_axis: float, eye_k: float, slope: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """(G, 2): the k interval in which each intermediate ray eye + (k - eye_k) slope is in [lo, hi) on one axis."""
    flat = np.abs(slope) < 1e-12
    safe = np.where(flat, 1.0, slope)
    ends = np.sort(np.stack([(lo - eye_axis) / safe, (hi - eye_axis) / safe], axis=1), axis=1) + eye_k
    held = (eye_axis >= lo) & (eye_axis < hi)
    ends[flat] = [-np.inf, np.inf] if held else [np.inf, -np.inf]
    return ends


def _window(inside: np.ndarray, cell) -> tuple[int, int]:
    """[first, stop) of the rays that spend some of the cell inside along one axis."""
    overlap = np.minimum(inside[:, 1], cell[1]) - np.maximum(inside[:, 0], cell[0]) > 0
    hits = np.flatnonzero(overlap)
    return (int(hits[0]), int(hits[-1]) + 1) if len(hits) else (0, 0)


def render(prepared, scene: Scene, camera: CameraSpec,
           progress: Callable[[int, int], None] | None = None) -> tuple[np.ndarray, dict]:
    """(rgba, aovs) of one perspective frame (docs/design.md §1, §2)."""
    mode = modes.get(scene.render.mode)
    plan = plan_view(prepared, scene, camera)
    width, height = plan.size
    iso = scene.render.mode == "iso"
    if plan.grids is None or len(plan.positions) == 0:
        channels = np.zeros((mode.channels, height, width), dtype=np.float32)
    elif iso:
        channels = _refine(intermediate_image(prepared, scene, plan, progress), prepared, scene, plan)
    else:
        intermediate = intermediate_image(prepared, scene, plan, progress)
        channels = mode.warp(intermediate, plan.rows, plan.cols, methods.get(scene.render.method).warp_filter(scene.render))
    lights = optics.frame_lights(scene.lighting, plan.forward) if mode.needs_lights(scene) else None
    if iso:
        from fdrender.renderer.modes import iso as iso_mode  # noqa: PLC0415

        tf = scene.transfer_function
        color = tuple(optics.classify(np.array([scene.render.iso_value]), tf)[0][:, 0]) if tf.points else (1.0, 1.0, 1.0)
        # Z = (k - E_k) / (d_k / s_k): the world distance from the eye along the pixel's unit direction d
        rate = plan.directions[..., plan.k]
        return iso_mode.iso_frame(channels, np.float64(plan.eye[plan.k]), np.where(rate == 0, 1.0, rate), lights,
                                  color)
    return mode.frame(channels, scene, plan, lights, lambda: plan.covered)


def _iso_bracket(acc, prepared, scene: Scene, plan: PerspectivePlan) -> None:
    """The bracketing state of iso's slice pass (modes/iso.py's, on the perspective pixels' rows and cols: a
    pixel's ray is one intermediate ray, so it stays at one place of the intermediate image on every slice)."""
    from fdrender.renderer.modes import iso as iso_mode  # noqa: PLC0415

    rows, cols = plan.rows.ravel().copy(), plan.cols.ravel().copy()
    count = rows.size
    span = plan.pixel_spans() if plan.region.cut else (np.full(count, -np.inf), np.full(count, np.inf))
    acc.bracket = iso_mode.new_bracket(plan.dk * plan.sign, plan.rows.shape, rows, cols, span, prepared, scene)


def _refine(intermediate, prepared, scene: Scene, plan: PerspectivePlan) -> np.ndarray:
    """Each pixel's own ray E + t d, from its bracket to its hit (refine.py, with one step per ray)."""
    from fdrender.renderer import refine  # noqa: PLC0415
    from fdrender.renderer.modes import iso as iso_mode  # noqa: PLC0415

    evaluator = iso_mode._evaluator(prepared, scene)
    d = plan.directions.reshape(-1, 3)
    rate = d[:, plan.k]
    step = np.where((rate != 0)[:, None], d / np.where(rate == 0, 1.0, rate)[:, None], 0.0)
    rays = refine.Rays(np.broadcast_to(plan.eye, d.shape), step, plan.k, prepared.spectrum.offset, plan.sign)
    k_in, k_out = plan.pixel_spans()
    channels = iso_mode.solve_rays(intermediate, evaluator, scene, rays, plan.dk, k_in, k_out, prepared.spacing)
    return channels.reshape((5,) + plan.rows.shape)


def intermediate_image(prepared, scene: Scene, plan: PerspectivePlan,
                       progress: Callable[[int, int], None] | None = None) -> np.ndarray:
    """Resample along k, evaluate every slice on its own scaled grid, and composite, front to back."""
    from fdrender.renderer import fourier  # noqa: PLC0415 - with the first perspective frame

    spec, render = prepared.spectrum, scene.render
    k, i, j, eye = plan.k, plan.i, plan.j, plan.eye
    grid_i, grid_j = plan.grids
    k_array = 2 - k
    n_i, n_j = spec.padded_shape[2 - i], spec.padded_shape[2 - j]
    offset_i, offset_j = spec.offset[2 - i], spec.offset[2 - j]
    mode = modes.get(render.mode)
    gradients = mode.needs_gradients(scene)
    lights = optics.frame_lights(scene.lighting, plan.forward) if mode.needs_lights(scene) else None
    acc = modes.new_accumulator(render.mode, (grid_i.count, grid_j.count), np.dtype(render.precision),
                                plan.sampling_distance, scene.transfer_function, lights=lights,
                                voxel_unit=view.voxel_unit(prepared.spacing), iso_value=render.iso_value or 0.0,
                                cut=True)
    if render.mode == "iso":
        _iso_bracket(acc, prepared, scene, plan)
    bracketing = acc.bracket is not None
    region = plan.region
    slope_i, slope_j = plan.slopes
    inside_i = _inside(eye[i], eye[k], slope_i, region.low[i], region.high[i])
    inside_j = _inside(eye[j], eye[k], slope_j, region.low[j], region.high[j])
    spans = None
    if region.planes:  # the k interval each intermediate ray keeps of the clip half-spaces
        sign = 1.0 if eye[k] < plan.k_ref else -1.0  # the rays run towards the slices: k = eye_k + sign t
        ray_dir = np.zeros((grid_i.count, grid_j.count, 3))
        ray_dir[..., i], ray_dir[..., j], ray_dir[..., k] = sign * slope_i[:, None], sign * slope_j[None, :], sign
        planes_only = view.Region(low=(-np.inf,) * 3, high=(np.inf,) * 3, planes=region.planes, cut=True)
        t_in, t_out = ray_spans(eye, ray_dir, planes_only)
        ends = eye[k] + sign * np.stack([t_in, t_out])
        kept = t_in < t_out
        spans = (np.where(kept, ends.min(axis=0), np.inf), np.where(kept, ends.max(axis=0), -np.inf))
    # each sample weighs its ray's own path: a whole cell is dk L voxel units, sampling_distance for the longest
    lengths = (plan.lengths * (plan.dk / plan.sampling_distance)).astype(render.precision)
    positions, cells = plan.positions, plan.cells
    total = len(positions)
    per_slice = spec.data.dtype.itemsize * n_i * (n_j // 2 + 1) * (2 if gradients else 1)
    slab = max(1, min(total, min(view.SLAB_BYTES, prepared.memory_limit // 4) // per_slice))
    grid_origin = positions[0] + spec.offset[k_array]
    grid_step = plan.dk if eye[k] < plan.k_ref else -plan.dk
    method = methods.get(render.method)
    chunk = method.resample_chunk(spec.padded_shape[k_array])
    if chunk <= slab < total:
        slab = slab // chunk * chunk
    windows = [(_window(inside_i, cell), _window(inside_j, cell)) for cell in cells]
    reach = view.reach_of_remaining((a0, a1, b0, b1) for (a0, a1), (b0, b1) in windows)
    base_i, base_j = grid_i.positions(), grid_j.positions()
    for start in range(0, total, slab):
        ks = positions[start:start + slab] + spec.offset[k_array]
        grid = (grid_origin, grid_step, start)
        slices = method.resample_along_k(spec, k_array, ks, n_j, grid, derivative=False)
        along_k = method.resample_along_k(spec, k_array, ks, n_j, grid, derivative=True) if gradients else None
        for s in range(len(ks)):
            index = start + s
            if index % fourier.SLICES_PER_CALL == 0 and modes.finished(acc, reach[index]):
                return modes.finish(acc)
            (a0, a1), (b0, b1) = windows[index]
            if a1 <= a0 or b1 <= b0:
                continue
            kk = positions[index]
            scale = (kk - eye[k]) / (plan.k_ref - eye[k])  # σ(k): the slice is the base plane scaled about the eye
            rows_at = eye[i] + scale * (base_i[a0:a1] - eye[i]) + offset_i
            cols_at = eye[j] + scale * (base_j[b0:b1] - eye[j]) + offset_j
            step = (scale * grid_i.delta, scale * grid_j.delta)
            if gradients:
                values, along_i, along_j, along_k_values = method.sample_slice_gradient(
                    slices[s], along_k[s], (n_i, n_j), rows_at, cols_at, step)
            else:
                values = method.sample_slice(slices[s], (n_i, n_j), rows_at, cols_at, spacing=step)
            weights = view.cell_weights(cells[index], plan.dk, inside_i[a0:a1], inside_j[b0:b1])
            if spans is not None:
                weights = view.clipped_weights(np.broadcast_to(weights, (a1 - a0, b1 - b0)), cells[index], plan.dk,
                                               inside_i[a0:a1], inside_j[b0:b1], spans[0][a0:a1, b0:b1],
                                               spans[1][a0:a1, b0:b1])
                if weights is None:  # the planes keep nothing of this slice's samples
                    if not bracketing:
                        continue
                    weights = np.zeros((a1 - a0, b1 - b0))
            weights = weights * lengths[a0:a1, b0:b1]
            gradient = None
            if gradients:
                gradient = np.empty((3,) + values.shape, dtype=values.dtype)
                for axis, stream in ((i, along_i), (j, along_j), (k, along_k_values)):
                    gradient[axis] = stream / prepared.spacing[axis]
            modes.accumulate(acc, values.astype(render.precision, copy=False), slice(a0, a1), slice(b0, b1),
                             weights, gradient, kk)
        if progress is not None:
            progress(min(total, start + slab), total)
    return modes.finish(acc)
