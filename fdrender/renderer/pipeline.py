"""render one frame: calls the stages in order; its own arithmetic is bookkeeping (sizes, units, slabs)."""

from __future__ import annotations

import collections
import contextlib
import concurrent.futures
import math
import threading
import warnings
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from fdrender.backend import determinism, fft
from fdrender.config import available_memory, format_size
from fdrender.errors import FdrenderWarning, ResourceError
from fdrender.renderer import final_rays, fourier, methods, modes, optics, skip, spectrum, view
from fdrender.renderer import gradients as gradient_options
from fdrender.renderer.modes import composite
from fdrender.renderer.warp import MARGIN
from fdrender.scene import CameraSpec, Scene

# Beyond this a default image size (which fits the box from any direction) is surely a mistake.
MAX_DEFAULT_SIZE = 16384
# What the per-pixel arrays of a frame cost: ray origins, base-plane coordinates, warp coordinates
# and output (float64 in scipy), the RGBA frame.
_BYTES_PER_PIXEL = 160


@dataclass(frozen=True)
class Frame:
    """One rendered frame.

    rgba : (H, W, 4) float32. composite: premultiplied RGBA. mip/xray: the raw value in R, G and B,
    A = 1 where the ray crosses the volume's box, else 0.
    aovs : extra named (H, W) float32 channels (e.g. "Z", "N.X"); empty unless a mode adds them.
    """

    rgba: np.ndarray
    mode: str
    aovs: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Prepared:
    """What a frame needs that does not depend on the view: the volume's spectrum (in memory or mapped
    from the cache) and the memory budget the frames must keep to."""

    spectrum: spectrum.Spectrum
    spacing: tuple[float, float, float]
    memory_limit: int


def check_memory(need: int, what: str, scene: Scene, helps: str, limit: int, keys: tuple[str, ...] = ()) -> None:
    """Raise ResourceError, saying what would help, if `need` bytes for `what` exceed the memory limit.

    keys : the scene keys the size comes from; where the command line set one, the message names it."""
    if need > limit:
        given = [key for key in keys if key in scene.overridden]
        where = f"command line (--set {given[0]})" if given else (scene.source or "scene")
        raise ResourceError(
            f"{where}: {what} needs about {format_size(need)} of memory, but the limit is "
            f"{format_size(limit)} (the machine has {format_size(available_memory())} available; {helps}, "
            "or raise --memory-limit)")


def _grid(axis: int, spec: spectrum.Spectrum, spacing, samples_per_voxel_unit: float | None,
          needed: tuple[float, float], swept: tuple[float, float]) -> view.SliceGrid | None:
    """One axis of the intermediate image; samples_per_voxel_unit None: the slices' own voxel grid."""
    array_axis = 2 - axis
    padded = spec.padded_shape[array_axis]
    if samples_per_voxel_unit is None:
        # classic shear-warp: one sample per voxel (m = n', no zoom), on the voxel centres where a ray
        # does not move along this axis (the grid starts at a whole voxel)
        sample, length = 1.0, lambda _: padded
        needed, swept = (math.floor(needed[0]), needed[1]), (math.floor(swept[0]), swept[1])
    else:
        sample = view.voxel_unit(spacing) / samples_per_voxel_unit / spacing[axis]  # in voxels of this axis
        length = fft.next_fast_length
    return view.slice_grid(spec.shape[array_axis], padded, spec.offset[array_axis], sample, needed, swept, MARGIN,
                           length)


@dataclass(frozen=True)
class ViewPlan:
    """The geometry of one frame: the factorized view, its samples and the intermediate image."""

    size: tuple[int, int]
    fact: view.Factorization
    origins: np.ndarray  # (H, W, 3) index-space ray origins
    base: tuple[np.ndarray, np.ndarray]  # where each pixel's ray crosses k = k_ref, (i, j)
    positions: np.ndarray  # k of the slices, front to back
    cells: np.ndarray  # (slices, 2) the k interval each slice's samples stand for
    dk: float
    sampling_distance: float  # voxel units between samples along a ray ("standard": |v'|, one per slice)
    k_ref: float
    grids: tuple[view.SliceGrid, view.SliceGrid] | None  # None: the box is out of view
    forward: np.ndarray  # f, world
    region: view.Region | None = None  # what of the volume is rendered (volume.crop, render.clip); None: the box


def intermediate_origins(plan: ViewPlan) -> np.ndarray:
    """(G_i, G_j, 3) index-space origins (x, y, z) of the intermediate image's rays, on the plane k = k_ref."""
    grid_i, grid_j = plan.grids
    fact = plan.fact
    origins = np.zeros((grid_i.count, grid_j.count, 3))
    origins[..., fact.i] = (grid_i.start + np.arange(grid_i.count) * grid_i.delta)[:, None]
    origins[..., fact.j] = (grid_j.start + np.arange(grid_j.count) * grid_j.delta)[None, :]
    origins[..., fact.k] = plan.k_ref
    return origins


def plan_view(prepared: Prepared, scene: Scene, camera: CameraSpec,
              rates: tuple[float, float] | None = None) -> ViewPlan:
    """Factorize the view and lay out its slices and intermediate image (docs/design.md §2, step 3).

    rates: (samples per voxel unit across the rays, sampling distance along them) of a slice pass that
    only brackets (iso: Mode.bracket_rates), instead of the image's rate and render.sampling_distance."""
    spec, spacing, render = prepared.spectrum, prepared.spacing, scene.render
    shape_xyz = spec.shape[::-1]
    size = camera.size or view.default_size(shape_xyz, spacing, camera.zoom)
    if max(size) > MAX_DEFAULT_SIZE:
        raise ResourceError(f"{scene.source or 'scene'}: camera.zoom: the default image size {size[0]}x{size[1]} "
                            f"exceeds {MAX_DEFAULT_SIZE} pixels (set camera.size, or reduce camera.zoom)")
    check_memory(size[0] * size[1] * _BYTES_PER_PIXEL, f"a {size[0]}x{size[1]} image", scene,
                 "reduce camera.size or camera.zoom", prepared.memory_limit, ("camera.size", "camera.zoom"))
    fact = view.factorize(camera, spacing)
    origins = view.world_to_index(view.pixel_origins(camera, size, spacing), shape_xyz, spacing)
    n_k = shape_xyz[fact.k]
    k_ref = (n_k - 1) / 2
    base = view.base_plane(fact, origins, k_ref)
    standard = methods.get(render.method).voxel_slices  # the voxel slices themselves, whatever the scene's sampling
    sampling_distance = fact.step_length if standard else rates[1] if rates else render.sampling_distance
    if not standard:  # the method's spacing along k: the one asked for, or a little less where it resamples faster
        k_samples = methods.get(render.method).slice_spacing(spec, 2 - fact.k, sampling_distance / fact.step_length)
        sampling_distance = k_samples * fact.step_length
    lateral = None if standard else rates[0] if rates else camera.zoom * render.warp_oversampling
    slices = math.ceil(n_k * fact.step_length / sampling_distance)
    if slices > view.MAX_SLICES:
        where = "command line" if "render.sampling_distance" in scene.overridden else (scene.source or "scene")
        raise ResourceError(f"{where}: render.sampling_distance: this view would take {slices} slices (got "
                            f"{sampling_distance:g}; expected at least {n_k * fact.step_length / view.MAX_SLICES:.3g} "
                            f"voxel units, {view.MAX_SLICES} slices at most)")
    positions, cells, dk = view.ray_samples(n_k, fact.step_length, sampling_distance)
    if fact.front_to_back < 0:
        positions, cells = positions[::-1], cells[::-1]
    grids = []
    for axis, along, slope in ((fact.i, base[0], fact.slope[0]), (fact.j, base[1], fact.slope[1])):
        drift = slope * (cells.ravel() - k_ref)
        swept = (-0.5 - drift.max(), shape_xyz[axis] - 0.5 - drift.min())
        grids.append(_grid(axis, spec, spacing, lateral, (along.min(), along.max()), swept))
    region = view.kept_region(scene.volume.crop, scene.render.clip, shape_xyz, spacing, str(scene.source or "scene"))
    if region.cut:
        # the same samples, their cells cut to the crop box along k (those left with none dropped), and the
        # same intermediate grid, so the warp is the uncut frame's
        cells = np.clip(cells, region.low[fact.k], region.high[fact.k])
        kept = cells[:, 1] > cells[:, 0]
        positions, cells = positions[kept], cells[kept]
        if len(cells) == 0:
            grids = [None]
    return ViewPlan(size=size, fact=fact, origins=origins, base=base, positions=positions, cells=cells, dk=dk,
                    sampling_distance=sampling_distance, k_ref=k_ref, grids=None if None in grids else tuple(grids),
                    forward=view.camera_frame(camera)[0], region=region)


def frame_plan(prepared: Prepared, scene: Scene, camera: CameraSpec) -> ViewPlan:
    """The plan a frame renders: at the mode's rates (Mode.bracket_rates), or with its intermediate image raised to
    final_rays.MIN_RATE where a sharp composite needs it (final_rays.raised_rate) and the memory limit holds it;
    where it does not, the frame keeps its own rate, with a warning."""
    mode = modes.get(scene.render.mode)
    plan = plan_view(prepared, scene, camera, mode.bracket_rates(scene, camera))
    rate = final_rays.raised_rate(prepared, scene, plan)
    if rate is None:
        return plan
    raised = plan_view(prepared, scene, camera, (rate, scene.render.sampling_distance))
    fixed, per_slice = slab_costs(prepared, scene, raised)
    if fixed + per_slice <= prepared.memory_limit:
        return raised
    where = scene.source or "scene"
    warnings.warn(f"{where}: transfer_function: this frame's transfer function is sharper than its intermediate "
                  f"image resolves ({final_rays.image_rate(prepared, plan):.3g} samples per voxel unit), and its "
                  f"slices zoomed to the {rate:g} it needs would take {format_size(fixed + per_slice)}, over the "
                  f"memory limit ({format_size(prepared.memory_limit)}): warped at its own rate, less accurately "
                  "(--memory-limit raises the limit)", FdrenderWarning, stacklevel=3)
    return plan


def render_frame(prepared: Prepared, scene: Scene, camera: CameraSpec,
                 progress: Callable[[int, int], None] | None = None) -> Frame:
    """Render one view of the prepared volume (docs/design.md §2, steps 3-9); frames of one process render one at
    a time (their FFT plans are shared)."""
    with fft.ONE_AT_A_TIME:
        return _render_frame(prepared, scene, camera, progress)


def _render_frame(prepared: Prepared, scene: Scene, camera: CameraSpec,
                  progress: Callable[[int, int], None] | None) -> Frame:
    scene = composite.with_integration(prepared, scene)  # transfer_function.integration = "auto" decided once
    render = scene.render
    if camera.projection == "perspective":
        from fdrender.renderer import perspective  # noqa: PLC0415 - only perspective frames need it

        rgba, aovs = perspective.render(prepared, scene, camera, progress)
        return Frame(rgba=rgba, mode=render.mode, aovs=aovs)
    mode = modes.get(render.mode)
    plan = frame_plan(prepared, scene, camera)
    width, height = plan.size
    if plan.grids is None:
        channels = np.zeros((mode.channels, height, width), dtype=np.float32)
    else:
        grid_i, grid_j = plan.grids
        intermediate = intermediate_image(prepared, scene, plan, progress)
        rows, cols = (plan.base[0] - grid_i.start) / grid_i.delta, (plan.base[1] - grid_j.start) / grid_j.delta
        warp_filter = methods.get(render.method).warp_filter(render)
        channels = mode.on_final_rays(intermediate, rows, cols, warp_filter, prepared, scene, plan)

    def coverage() -> np.ndarray:
        if plan.region is not None and plan.region.cut:  # where the ray keeps some of its path
            step = np.asarray(plan.fact.direction) / plan.fact.direction[plan.fact.k]
            k_in, k_out = view.kept_span(plan.origins, step, plan.fact.k, plan.region)
            return k_in < k_out
        return view.box_coverage(plan.origins, plan.fact.direction, prepared.spectrum.shape[::-1])

    rgba, aovs = mode.frame(channels, scene, plan, _lights(scene, plan), coverage)
    return Frame(rgba=rgba, mode=render.mode, aovs=aovs)


def intermediate_image(prepared: Prepared, scene: Scene, plan: ViewPlan,
                       progress: Callable[[int, int], None] | None = None) -> np.ndarray:
    """Resample along k, zoom, shear and composite every slice, a batch at a time (steps 4-8).

    Returns the intermediate image's channels (see Mode.finish), on plan.grids.
    """
    spec, render, fact = prepared.spectrum, scene.render, plan.fact
    grid_i, grid_j = plan.grids
    positions, cells = plan.positions, plan.cells
    k_array = 2 - fact.k
    n_i, n_j = spec.padded_shape[2 - fact.i], spec.padded_shape[2 - fact.j]
    gradients = needs_gradients(scene)
    option = gradient_option(scene, plan)
    derived = gradient_options.streams(option)  # the derivative streams zoomed besides the values
    acc = modes.new_accumulator(
        render.mode, (grid_i.count, grid_j.count), np.dtype(render.precision), plan.sampling_distance,
        scene.transfer_function, lights=_lights(scene, plan), voxel_unit=view.voxel_unit(prepared.spacing),
        iso_value=render.iso_value or 0.0, step=np.asarray(fact.direction) / fact.direction[fact.k] * prepared.spacing,
        cut=plan.region is not None and plan.region.cut)
    modes.get(render.mode).bracket(acc, prepared, scene, plan)
    fixed, per_slice = slab_costs(prepared, scene, plan)
    check_memory(fixed + per_slice, "the intermediate image and one batch of slices of this view", scene,
                 "reduce camera.zoom or camera.size", prepared.memory_limit,
                 ("camera.zoom", "camera.size", "render.warp_oversampling"))
    region = plan.region if plan.region is not None and plan.region.cut else None
    bounds = [None, None] if region is None else [(region.low[a], region.high[a]) for a in (fact.i, fact.j)]
    windows = list(zip(view.slice_windows(grid_i, fact.slope[0], positions, cells, plan.k_ref, bounds[0]),
                       view.slice_windows(grid_j, fact.slope[1], positions, cells, plan.k_ref, bounds[1]), strict=True))
    # the clip planes' k interval on each intermediate ray: the samples' weights are cut to it
    spans = None if region is None else view.plane_spans(region, fact, plan.grids, plan.k_ref)
    bracketing = acc.bracket is not None  # iso's slice pass and the final rays cut each pixel's ray themselves
    total = len(positions)
    # as many slices per pass over the spectrum as the budget holds (up to view.SLAB_BYTES); the images
    # do not depend on it
    slab = max(1, min(total, min(view.SLAB_BYTES, prepared.memory_limit - fixed) // per_slice))
    # the frame's slices are one uniform grid along k: from fourier.CZT_MIN_LENGTH on, fourier resamples
    # it by chirp-z transforms in chunks aligned to the grid, so slabs of whole chunks compute none twice
    grid_origin = positions[0] + spec.offset[k_array]
    grid_step = plan.dk if fact.front_to_back > 0 else -plan.dk
    padded_k = spec.padded_shape[k_array]
    method = methods.get(render.method)
    chunk = method.resample_chunk(padded_k)
    if chunk <= slab < total:
        slab = slab // chunk * chunk
    elif slab < chunk <= (prepared.memory_limit - fixed) // per_slice:
        # a chirp-z chunk (up to 72 slices) is computed whole for every pass that asks for part of it: passes
        # shorter than one computed most chunks twice (a 512^3 frame's k-resampling, when chirp-z transforms
        # served its 525 samples, took 55 s in passes of 40, 20 s in passes of one chunk). So one chunk a pass
        # wherever the memory limit holds it, past SLAB_BYTES.
        slab = min(total, chunk)
    step = fourier.SLICES_PER_CALL
    remaining = view.reach_of_remaining((wi.first, wi.stop, wj.first, wj.stop) for wi, wj in windows)
    # skip.Pruning: None, every row of every zoomed slice; so too where gradients are differences of the
    # zoomed values, whose stencils read the rows and slices around each sample, and where the slices are
    # interpolated at the final rays (final_rays: its stencils reach beyond the rows the windows' rays need)
    prunable = (not gradients or option == "spectral") and acc.bracket is None
    pruning = skip.pruning(prepared, scene, plan, windows) if prunable else None

    differ = _Differences(scene, plan, prepared, option) if gradients and option != "spectral" else None

    def composite_batch(first_index: int, batch, real, by_axis, gradient_type) -> bool:
        """Composite one batch of zoomed slices, in order; False once nothing later can change the image."""
        if modes.finished(acc, remaining[first_index]):
            return False
        for s, (wi, wj) in enumerate(batch):
            if pruning is not None and s > 0:
                pruning.composited(first_index + s, acc)
            if wi.stop > wi.first and wj.stop > wj.first:
                index = first_index + s
                taps = _taps(wi.rows, wj.rows)
                gradient, largest = None, None
                if differ is not None:
                    gradient, largest = differ.gradient(index, wi, wj, real[s], by_axis, s, taps, gradient_type)
                elif gradients:  # one pass per stream, straight into the (3, ...) array
                    gradient = np.empty((3, wi.stop - wi.first, wj.stop - wj.first), dtype=gradient_type)
                    for axis in range(3):
                        np.divide(by_axis[axis][s][taps], prepared.spacing[axis], out=gradient[axis])
                path = None
                if bracketing:  # the final rays and iso's bracket weigh each pixel's own ray: these go unread
                    weights = 0.0
                elif spans is None:
                    weights, path = None, view.cell_path(cells[index], plan.dk, wi.inside, wj.inside,
                                                         plan.sampling_distance, real[s].dtype, modes.loaded_kernels())
                else:
                    weights = view.cell_weights(cells[index], plan.dk, wi.inside, wj.inside)
                    window = (slice(wi.first, wi.stop), slice(wj.first, wj.stop))
                    weights = view.clipped_weights(weights, cells[index], plan.dk, wi.inside, wj.inside,
                                                   spans[0][window], spans[1][window])
                    if weights is None:  # the planes keep nothing of this slice's samples
                        continue
                modes.accumulate(acc, real[s][taps], slice(wi.first, wi.stop), slice(wj.first, wj.stop),
                                 weights, gradient, positions[index], largest, path)
        if pruning is not None:
            pruning.composited(first_index + len(batch), acc)
        return True

    left = prepared.memory_limit - fixed - slab * per_slice
    # the spectrum's lines along k, which every pass transforms again unless kept (fourier: up to
    # fourier.KEPT_LINES_BYTES, the spectrum's size), where the memory limit leaves room for them: a mapped spectrum's
    # too (streaming them cost the memory bench's 256^3 frame 15 %). The same bits either way.
    # Where the slices are a grid of FFTs (fourier.grid_length) the frame keeps its samples instead, one array per
    # stream resampled along k (fourier.GRID_SAMPLES_BYTES each)
    grid_bytes = (fourier.grid_samples_bytes(spec.data, k_array, spec.padded_shape[k_array], n_j // 2 + 1, plan.dk)
                  if np.iscomplexobj(spec.data) else None)
    if grid_bytes is not None:  # kept or not, the same bits (computed again by each slab where not)
        kept_bytes = grid_bytes * (2 if "k" in derived else 1)
        keep_lines = grid_bytes <= fourier.GRID_SAMPLES_BYTES and kept_bytes <= left
    else:
        kept_bytes = spec.data.nbytes
        keep_lines = np.iscomplexobj(spec.data) and spec.data.nbytes <= min(left, fourier.KEPT_LINES_BYTES)
    left -= kept_bytes if keep_lines else 0
    cores = fft.THREADS  # the process's thread budget (FDRENDER_FFT_THREADS, else every core)
    # OpenBLAS's idle threads spin after a product, taking the compositing thread's core: BLAS gets the others
    # skip.Pruning prunes each slice with an opacity snapshot the compositing thread surely took, at most one batch
    # behind: one batch waits there, as its rule has it
    queued = 1 if pruning is not None else queued_batches(scene, plan, left)
    with _Compositor(composite_batch, queued) as compositor, determinism.blas_thread_limit(max(1, cores - 1)), \
            contextlib.ExitStack() as kept:
        kept.callback(fourier.forget_grid_samples)  # the next frame's grid is another
        if differ is not None and differ.along_ray:  # the slices before the first, for its differences along the ray
            differ.add_halo(-differ.half, method, spec, k_array, n_j, (n_i, n_j), (grid_i.m, grid_j.m), positions,
                            grid_origin, grid_step, keep_lines)
        for start, stop in _slabs(total, slab, chunk):
            if compositor.finished:
                break
            ks = positions[start:stop] + spec.offset[k_array]
            grid = (grid_origin, grid_step, start)
            slices = method.resample_along_k(spec, k_array, ks, n_j, grid, derivative=False, keep_lines=keep_lines)
            # the derivative theorem along k changes the kernel of the resampling
            along_k = (method.resample_along_k(spec, k_array, ks, n_j, grid, derivative=True, keep_lines=keep_lines)
                       if "k" in derived else None)
            for first in range(0, len(ks), step):
                if compositor.finished:
                    break
                batch = windows[start + first:start + min(len(ks), first + step)]
                shifts = np.array([[wi.shift, wj.shift] for wi, wj in batch])
                unit = slice(first, first + step)
                zoomed = (n_i, n_j), (grid_i.m, grid_j.m), shifts
                # skip.Pruning: only the rows that may add something (the others hold values that add nothing)
                zoom = method.zoom_shift if pruning is None else pruning.zoom(start + first, len(batch))
                # the transforms take every core while the compositing thread waits for work, and leave it
                # its core while it is the slower (three threads on two cores made S1 ~1.5-3x slower); the
                # thread count changes no bits (FFTW's plans, pocketfft's parts alike)
                with fft.thread_limit(cores if compositor.idle else cores - 1):
                    real = zoom(slices[unit], *zoomed)
                    by_axis, gradient_type = None, None
                    if gradients:  # index derivatives per voxel of each axis; world gradient (x, y, z) later
                        by_axis = {}
                        zoom = zoom if pruning is None else pruning.zoom(start + first, len(batch), fill=0.0)
                        if "i" in derived:
                            by_axis[fact.i] = zoom(slices[unit], *zoomed, derivative=0)
                            by_axis[fact.j] = zoom(slices[unit], *zoomed, derivative=1)
                        if "k" in derived:
                            by_axis[fact.k] = zoom(along_k[unit], *zoomed)
                        # the type np.stack of the quotients had: NumPy's promotion of each stream with its spacing
                        gradient_type = np.result_type(*(np.result_type(by_axis.get(axis, real), prepared.spacing[axis])
                                                         for axis in range(3)))
                if differ is not None and differ.along_ray:  # composited once its later neighbours are zoomed
                    differ.hold(compositor, start + first, batch, real, by_axis, gradient_type)
                else:
                    compositor.submit(start + first, batch, real, by_axis, gradient_type)
            if progress is not None:
                progress(stop, total)
        if differ is not None and differ.along_ray and not compositor.finished:
            differ.add_halo(total, method, spec, k_array, n_j, (n_i, n_j), (grid_i.m, grid_j.m), positions,
                            grid_origin, grid_step, keep_lines)
            differ.release(compositor, final=True)
    return modes.finish(acc)


# Batches that may wait for the compositing thread while the next is made, where the memory limit leaves room
# (queued_batches). With one, the thread stood idle whenever the frame's thread resampled a slab along k (one
# product for the whole slab's slices): 0.42 s of S2's 2.1 s frame, 0.36 s of it during those products, 0.24 s of
# the CT head's 2.0 s. With 8 ahead it works through them meanwhile: S2's thread idle 0.07 s, its frame 0.84-0.90x
# (docs/speed.md).
QUEUED_BATCHES = 8


def _slabs(total: int, slab: int, chunk: int) -> list[tuple[int, int]]:
    """The frame's passes over the spectrum, (start, stop) of its slices: one grid chunk first, then each twice the
    last up to `slab` slices. The compositing thread waits for the first batch until the first pass is resampled,
    and works through the queued batches while the frame's thread resamples each next one: S1's whole frame in
    one pass left that thread idle for 0.08 s of a 0.48 s frame. The passes do not change the image."""
    passes, start, size = [], 0, max(1, min(slab, chunk))
    while start < total:
        stop = min(total, start + size)
        passes.append((start, stop))
        start, size = stop, min(slab, 2 * size)
    return passes


class _Compositor:
    """Composites batches in one worker thread while the caller makes the next batches: the kernels, numpy's
    ufuncs, the FFTs and BLAS all release the GIL, so compositing overlaps the FFTs on the second core.

    Batches are composited in submission order, one at a time, and each decides on the accumulator as the
    previous ones left it whether the image is finished, so the image is the same bits as compositing in
    line, however many wait. Up to `queued` wait while the next is made (queued_batches); the caller stops making
    batches once `finished`, at most that many batches late. A caller that waits for the
    worker takes the pieces of its windows' work the worker offers (modes.in_parts: other rows of the same
    window), so both cores composite while the worker is the slower.
    """

    def __init__(self, composite_batch: Callable[..., bool], queued: int | None = None):
        self._composite_batch = composite_batch
        self._queued = QUEUED_BATCHES if queued is None else queued
        # (the batch's first slice, its future), oldest first
        self._pending: collections.deque[tuple[int, concurrent.futures.Future]] = collections.deque()
        self._executor = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="fdrender-composite")
        self._offered: collections.deque[_Piece] = collections.deque()  # pieces the waiting caller may take
        self._changed = threading.Condition()  # a piece offered, or a pending batch done
        self.finished = False
        self.idle = True

    def submit(self, first: int, *batch) -> None:
        """Composite the batch whose first slice is `first` after those submitted before it."""
        # idle: every batch before was done before this one was made, so the caller is the slower
        self.idle = all(future.done() for _, future in self._pending)
        while len(self._pending) >= self._queued:
            self._wait()
        if not self.finished:
            future = self._executor.submit(self._run, (first, *batch))
            future.add_done_callback(lambda _: self._notify())
            self._pending.append((first, future))

    def oldest(self) -> int | None:
        """The first slice of the oldest batch not yet composited (None: none is): what it reads must stay."""
        return next((first for first, future in self._pending if not future.done()), None)

    def _run(self, batch) -> None:
        modes._sharing.offer = self._offer
        try:
            if not self._composite_batch(*batch):
                self.finished = True
        finally:
            modes._sharing.offer = None

    def _offer(self, parts) -> None:
        """In the worker: run the first part, and the others unless the waiting caller took them first."""
        pieces = [_Piece(part) for part in parts[1:]]
        with self._changed:
            self._offered.extend(pieces)
            self._changed.notify_all()
        try:
            parts[0]()
        finally:
            for piece in pieces:
                piece.run_unless_taken()
            with self._changed:  # none stays offered: the caller must not find a piece of a finished call
                for piece in pieces:
                    if piece in self._offered:
                        self._offered.remove(piece)
            for piece in pieces:
                piece.wait()
        for piece in pieces:
            piece.reraise()

    def _notify(self) -> None:
        with self._changed:
            self._changed.notify_all()

    def _wait(self) -> None:
        """Until the oldest pending batch is done, taking the pieces the worker offers meanwhile."""
        if not self._pending:
            return
        _, pending = self._pending.popleft()
        while True:
            with self._changed:
                while not self._offered and not pending.done():
                    self._changed.wait()
                piece = self._offered.popleft() if self._offered else None
            if piece is not None:
                piece.run_unless_taken()
            elif pending.done():
                break
        pending.result()  # re-raises the worker's error here

    def __enter__(self) -> _Compositor:
        return self

    def __exit__(self, *exc_info) -> None:
        try:
            if exc_info[0] is None:
                while self._pending:
                    self._wait()
        finally:
            self._executor.shutdown(wait=True, cancel_futures=True)


class _Piece:
    """One piece of a window's work that the worker offers: run once, by whichever thread takes it first."""

    def __init__(self, part: Callable[[], None]):
        self._part = part
        self._taken = threading.Lock()
        self._done = threading.Event()
        self._error: BaseException | None = None

    def run_unless_taken(self) -> None:
        """Run the piece here, unless another thread has taken it."""
        if not self._taken.acquire(blocking=False):
            return
        try:
            self._part()
        except BaseException as err:  # noqa: BLE001 - handed to the worker, which re-raises it
            self._error = err
        finally:
            self._done.set()

    def wait(self) -> None:
        self._done.wait()

    def reraise(self) -> None:
        if self._error is not None:
            raise self._error


class _Differences:
    """The gradients of render.gradients = "slice" or "differences" (fdrender.renderer.gradients), and for
    "differences" the zoomed slices each batch's stencils along the ray read: a batch is composited once the
    p slices after it are zoomed (the last one with p halo slices past the end, as the first has p before it).
    The halo slices are made once per frame by the same calls as any other, so the gradients do not depend on
    the slab budget or the batch a slice falls in."""

    def __init__(self, scene: Scene, plan: ViewPlan, prepared: Prepared, option: str):
        fact, (grid_i, grid_j) = plan.fact, plan.grids
        spec = prepared.spectrum
        self.along_ray = option == "differences"
        self.coefficients = gradient_options.coefficients()
        self.half = len(self.coefficients) if self.along_ray else 0
        n_i, n_j = spec.padded_shape[2 - fact.i], spec.padded_shape[2 - fact.j]
        self.m = (grid_i.m, grid_j.m)
        self.scale = (grid_i.m / n_i, grid_j.m / n_j)
        self.slopes = (float(fact.slope[0]), float(fact.slope[1]))
        self.axes = np.array([fact.i, fact.j, fact.k], dtype=np.int64)
        self.inverse_spacing = 1.0 / np.asarray(prepared.spacing, dtype=np.float64)
        self.visible = gradient_options.visible_range(scene, plan.sampling_distance)
        positions, p = plan.positions, self.half
        step = plan.dk if fact.front_to_back > 0 else -plan.dk  # as intermediate_image's grid_step
        self.per_k = 1.0 / step
        # the view k of every slice, p halo slices before and after
        ks = np.concatenate([positions[0] + np.arange(-p, 0) * step, positions,
                             positions[-1] + np.arange(1, p + 1) * step])
        self.whole_i, self.shift_i = gradient_options.whole_and_shift(grid_i.start, grid_i.offset, grid_i.delta,
                                                                      fact.slope[0], ks, plan.k_ref)
        self.whole_j, self.shift_j = gradient_options.whole_and_shift(grid_j.start, grid_j.offset, grid_j.delta,
                                                                      fact.slope[1], ks, plan.k_ref)
        self.ring = gradient_options.Ring()
        self.pending: list[tuple] = []

    def add_halo(self, first: int, method, spec, k_array: int, n_j: int, n, m, positions, grid_origin, grid_step,
                 keep_lines: bool):
        """Zoom the p halo slices first.. (first = -p before the frame, len(positions) after it)."""
        p = self.half
        index = np.arange(first, first + p)
        ks = grid_origin + index * grid_step
        slices = method.resample_along_k(spec, k_array, ks, n_j, (grid_origin, grid_step, first), derivative=False,
                                         keep_lines=keep_lines)
        shifts = np.stack([self.shift_i[index + p], self.shift_j[index + p]], axis=1)
        with fft.thread_limit(fft.THREADS):
            self.ring.add(first, method.zoom_shift(slices, n, m, shifts))

    def hold(self, compositor, first, batch, real, by_axis, gradient_type) -> None:
        self.ring.add(first, real)
        self.pending.append((first, batch, real, by_axis, gradient_type))
        self.release(compositor)

    def release(self, compositor, final: bool = False) -> None:
        """Submit the held batches whose stencils are all zoomed (all of them when final)."""
        while self.pending and (final or self.pending[0][0] + len(self.pending[0][1]) + self.half
                                <= self.ring.reaches()):
            first, *rest = self.pending.pop(0)
            compositor.submit(first, *rest)
            # the batches still to be composited read from p slices before their first on
            oldest = compositor.oldest()
            self.ring.drop_before((first if oldest is None else min(first, oldest)) - self.half)

    def gradient(self, index: int, wi, wj, real_slice, by_axis, s: int, taps,
                 gradient_type) -> tuple[np.ndarray, float]:
        """The window's world gradient (3, h, w) of slice `index` (s of its batch), and its largest norm."""
        p = self.half
        if self.along_ray:
            planes = tuple(self.ring.plane(index + t) for t in range(-p, p + 1))
        else:
            planes = (real_slice,)
        out = np.empty((3, wi.stop - wi.first, wj.stop - wj.first), dtype=gradient_type)
        k_values = (np.ascontiguousarray(by_axis[int(self.axes[2])][s][taps]) if not self.along_ray
                    else np.zeros((1, 1), dtype=real_slice.dtype))
        rows = slice(index, index + 2 * p + 1)
        whole_i, whole_j = self.whole_i[rows], self.whole_j[rows]
        # compiled always: numpy's reference (gradients.difference_gradient) gathers every stencil sample by index

        def rows_of(piece: slice) -> float:  # the window's rows `piece`, and their largest norm
            return modes.compiled_kernels().difference_gradient(
                planes, whole_i, whole_j, wi.first, wj.first, self.m[0], self.m[1], self.coefficients, self.scale[0],
                self.scale[1], self.along_ray, self.slopes[0], self.slopes[1], self.per_k, k_values,
                float(self.visible[0]), float(self.visible[1]), self.axes, self.inverse_spacing, piece.start,
                piece.stop, out)

        return out, modes.largest_in_row_halves(out.shape[1], rows_of)


def gradient_option(scene: Scene, plan: ViewPlan) -> str | None:
    """How this frame's gradients are made: render.gradients, or for "auto" the cheapest option whose normals the
    chart in docs/speed.md (Shading gradients) found as accurate as the derivative theorem's; None where the
    frame needs none. Classic shear-warp keeps its central differences at the voxels ("spectral": the method's own
    derivative streams)."""
    if not needs_gradients(scene):
        return None
    if methods.get(scene.render.method).voxel_slices:
        return "spectral"
    if scene.render.gradients != "auto":
        return scene.render.gradients
    return gradient_options.choose(max(grid.delta for grid in plan.grids), plan.dk)


def needs_gradients(scene: Scene) -> bool:
    """Gradients cost three more slice streams: only the modes that shade or weigh by them pay."""
    return modes.get(scene.render.mode).needs_gradients(scene)


def _lights(scene: Scene, plan: ViewPlan) -> optics.Lights | None:
    if modes.get(scene.render.mode).needs_lights(scene):
        return optics.frame_lights(scene.lighting, plan.forward)
    return None


def queued_batches(scene: Scene, plan: ViewPlan, left: int) -> int:
    """How many batches may wait for compositing (up to QUEUED_BATCHES; one, which slab_costs counts, at least) in
    the `left` bytes of the memory limit: each holds its zoomed streams."""
    grid_i, grid_j = plan.grids
    batch = (fourier.SLICES_PER_CALL * np.dtype(scene.render.precision).itemsize * _zoomed_streams(scene, plan)
             * grid_i.m * grid_j.m)
    return 1 + int(min(QUEUED_BATCHES - 1, max(0, left // batch)))


def _zoomed_streams(scene: Scene, plan: ViewPlan) -> int:
    """Zoomed slices a batch holds per slice: the value and the derivative streams; "differences" holds a batch and
    its neighbours' slices instead."""
    derived = gradient_options.streams(gradient_option(scene, plan))
    return 1 + len(derived) + (2 if needs_gradients(scene) and not derived else 0)


def slab_costs(prepared: Prepared, scene: Scene, plan: ViewPlan) -> tuple[int, int]:
    """(bytes a frame needs whatever its slab, bytes per slice of the slab) for a planned view.

    The slab holds slices resampled along k (still spectral in i, j); zooming, the FFTs and
    compositing go fourier.SLICES_PER_CALL slices at a time, beside the intermediate and final images;
    one batch's zoomed streams wait for compositing while the next batch's are made (_Compositor; more wait where
    the memory left holds them: queued_batches).
    """
    spec, grid_i, grid_j = prepared.spectrum, *plan.grids
    complex_size = spec.data.dtype.itemsize
    real_size = np.dtype(scene.render.precision).itemsize
    n_i, n_j = spec.padded_shape[2 - plan.fact.i], spec.padded_shape[2 - plan.fact.j]
    derived = gradient_options.streams(gradient_option(scene, plan))
    streams = _zoomed_streams(scene, plan)
    zoomed = fourier.SLICES_PER_CALL * (complex_size * 3 * grid_i.m * (grid_j.m // 2 + 1)
                                        + real_size * (1 + 2 * streams) * grid_i.m * grid_j.m)
    images = real_size * grid_i.count * grid_j.count * (8 + 4 * streams) + plan.size[0] * plan.size[1] * _BYTES_PER_PIXEL
    return zoomed + images, complex_size * 3 * n_i * n_j * (2 if "k" in derived else 1)


def _taps(rows_i: np.ndarray, rows_j: np.ndarray):
    """The index of a window's samples in its zoomed slice: basic slices (a view, no copy) along each axis
    whose rows are one ascending run, as they are unless the window wraps around the period m."""
    taps = tuple(slice(int(r[0]), int(r[-1]) + 1) if int(r[-1]) - int(r[0]) == len(r) - 1 else r
                 for r in (rows_i, rows_j))
    if isinstance(taps[0], np.ndarray) and isinstance(taps[1], np.ndarray):
        return np.ix_(*taps)
    return taps  # at most one index array: a[slice, array] and a[array, slice] take the outer product too
