"""render.mode: one class per mode, each registered by name; the intermediate image a mode composites into.

A mode owns what the slices add to each ray (`accumulate`), when nothing more can change the image
(`finished`), the intermediate image's channels (`finish`), how they are warped, and the final frame.
The pipeline asks only this interface; a new mode is one module here that registers itself.
"""

from __future__ import annotations

import importlib
import pkgutil
import threading
from dataclasses import dataclass
from typing import Callable, ClassVar

import numpy as np

from fdrender.renderer import optics
from fdrender.scene import MODES as NAMES
from fdrender.scene import Scene, TransferFunction
from fdrender.scene.vocabulary import Entry


@dataclass
class Accumulator:
    """The intermediate image being composited, front to back, one slice after another.

    composite: `color` (3, G_i, G_j) premultiplied and `transmittance` (G_i, G_j).
    mip: `value` holds the maximum (-inf where no sample fell). xray: `value` holds the line integral.
    iso: the last sample of each ray (`value`, `gradient`, its k in `last_k`, NaN before the first) and
    the first crossing found (`hit`, its k in `hit_k`, the gradient there in `hit_gradient`).
    compiled: composite and iso through fdrender.renderer.kernels (True), numpy's formulas (False), or numpy
    until the kernels pay for their start-up (None; see kernels_pay).
    """

    mode: str
    sampling_distance: float
    tf: TransferFunction | None
    lights: optics.Lights | None = None
    voxel_unit: float = 1.0
    iso_value: float = 0.0
    step: np.ndarray | None = None  # world displacement along a ray per unit of k
    cut: bool = False  # a crop box or clip planes cut the rays: a sample of weight 0 is off its ray's kept segment
    value: np.ndarray | None = None
    color: np.ndarray | None = None
    transmittance: np.ndarray | None = None
    gradient: np.ndarray | None = None
    last_k: np.ndarray | None = None
    hit: np.ndarray | None = None
    hit_k: np.ndarray | None = None
    hit_gradient: np.ndarray | None = None
    compiled: bool | None = None
    bracket: object | None = None  # a mode's own state where its slice pass only brackets each pixel (iso)
    largest: float | None = None  # while a window is accumulated: max |gradient| over it, where its maker had it


class Mode:
    """What the pipeline asks of a mode (the defaults are those of a mode that writes one value per ray)."""

    name: ClassVar[str]
    summary: ClassVar[str]
    position: ClassVar[float]  # where listings and the docs put it
    channels: ClassVar[int] = 1  # of the intermediate image (see finish)
    # the frame's RGBA is premultiplied colour (PNG divides by A), not a raw value in R, G, B (PNG maps a range)
    premultiplied: ClassVar[bool] = False

    def needs_gradients(self, scene: Scene) -> bool:
        """Gradients cost three more slice streams: only modes that shade or weigh by them pay."""
        return False

    def needs_lights(self, scene: Scene) -> bool:
        return False

    def bracket_rates(self, scene: Scene, camera) -> tuple[float, float] | None:
        """(samples per voxel unit across the rays, sampling distance along them) of a slice pass that only
        brackets what each final pixel's own ray then solves (iso); None: the image's rates, the scene's
        sampling distance."""
        return None

    def bracket(self, acc: Accumulator, prepared, scene: Scene, plan) -> None:
        """Give `acc.bracket` the state of a bracketing slice pass (see bracket_rates); none by default."""

    def start(self, acc: Accumulator, shape: tuple[int, int], dtype) -> None:
        """Give `acc` the empty arrays this mode accumulates into."""
        raise NotImplementedError

    def accumulate(self, acc: Accumulator, values: np.ndarray, rows: slice, cols: slice, path,
                   gradient: np.ndarray | None, k: float) -> None:
        """Add one slice's samples at [rows, cols]; path: the voxel units of ray each sample stands for."""
        raise NotImplementedError

    def finished(self, acc: Accumulator, region: tuple[slice, slice]) -> bool:
        """Whether nothing later slices add in `region` can change the image."""
        return False

    def finish(self, acc: Accumulator) -> np.ndarray:
        """The intermediate image's channels (self.channels, G_i, G_j)."""
        return acc.value[None]

    def on_final_rays(self, intermediate: np.ndarray, rows: np.ndarray, cols: np.ndarray, filter: str, prepared,
                      scene: Scene, plan) -> np.ndarray:
        """The channels at the final pixels: the intermediate image warped, unless the mode solves each
        pixel's own ray from its bracket (iso)."""
        return self.warp(intermediate, rows, cols, filter)

    def warp(self, intermediate: np.ndarray, rows: np.ndarray, cols: np.ndarray, filter: str) -> np.ndarray:
        """The channels at the final pixels' positions in the intermediate image."""
        from fdrender.renderer.warp import warp  # noqa: PLC0415 - scipy loads with the first frame, not the scene

        return warp(intermediate, rows, cols, filter, loaded_kernels())

    def rgba(self, channels: np.ndarray, coverage: np.ndarray,
             background: tuple[float, float, float, float]) -> np.ndarray:
        """The final (H, W, 4) float32 frame: the value in R, G, B and the box coverage in A, the value 0
        where no ray crosses the box."""
        rgba = np.zeros(channels.shape[1:] + (4,), dtype=np.float32)
        rgba[..., :3] = np.where(coverage, channels[0], 0)[..., None]
        rgba[..., 3] = coverage
        return rgba

    def frame(self, channels: np.ndarray, scene: Scene, plan, lights: optics.Lights | None,
              coverage) -> tuple[np.ndarray, dict]:
        """(rgba, AOVs) of the final frame; coverage() is the share of each pixel's ray inside the box."""
        return self.rgba(channels, coverage(), scene.render.background), {}


MODES: dict[str, Mode] = {}


def register(cls: type[Mode]) -> type[Mode]:
    """Class decorator: make `cls` the mode named cls.name, and a value render.mode accepts."""
    MODES[cls.name] = cls()
    NAMES.add(Entry(cls.name, cls.summary, cls.position))
    return cls


def get(name: str) -> Mode:
    return MODES[name]


def new_accumulator(mode: str, shape: tuple[int, int], dtype, sampling_distance: float,
                    tf: TransferFunction | None = None, compiled: bool | None = None, **shading) -> Accumulator:
    """An empty intermediate image for `mode` (a name in MODES).

    compiled : {None, True, False} composite and iso with the compiled kernels once they pay for their
    start-up in this process (None), always (True), or never (False); see kernels_pay.
    shading : lights, voxel_unit, iso_value, step, cut (see Accumulator) where the mode uses them.
    """
    acc = Accumulator(mode=mode, sampling_distance=sampling_distance, tf=tf, compiled=compiled, **shading)
    MODES[mode].start(acc, shape, dtype)
    return acc


def accumulate(acc: Accumulator, values: np.ndarray, rows: slice, cols: slice, weights,
               gradient: np.ndarray | None = None, k: float = 0.0, largest: float | None = None,
               path: np.ndarray | None = None) -> None:
    """Add one slice's samples `values` at intermediate pixels [rows, cols].

    weights : the share of a sample's interval each ray spends in the box (1 inside; less where the
    ray enters or leaves), a scalar or an array of the values' shape.
    gradient : (3, ...) world gradient of the samples, where shading, gradient-weighted opacity or the
    iso mode need it. k : the slice's position along k (iso). largest : max |gradient| over the window, in float64
    (kernels.largest_gradient's value), where the gradients' maker computed it: shading's reference for a flat
    sample, which the mode otherwise computes from the gradient. path : weights in the values' type times the
    sampling distance in it, where the caller made it (view.cell_path; weights are then unread).
    """
    if path is None:
        path = np.asarray(weights, dtype=values.dtype) * values.dtype.type(acc.sampling_distance)
    acc.largest = largest
    try:
        MODES[acc.mode].accumulate(acc, values, rows, cols, path, gradient, k)
    finally:
        acc.largest = None


# the compositing thread's way to share a window's work (pipeline._Compositor sets `offer` in that thread)
_sharing = threading.local()

# Windows of fewer rows are composited in one piece: splitting costs a few microseconds a call.
SHARED_ROWS = 32


def in_parts(*parts) -> None:
    """Run the callables `parts`, independent pieces of one window's work (disjoint rows of the image): in this
    thread, or where it is the compositing thread of a frame whose own thread waits for it, the later pieces
    by whichever of the two is free first (pipeline._Compositor). Each ray's operations are the same whichever
    thread runs its piece, so are the bits."""
    offer = getattr(_sharing, "offer", None)
    if offer is None or len(parts) == 1:  # one piece: nothing to share, and no wake-up of the waiting thread
        for part in parts:
            part()
        return
    offer(parts)


def row_halves(height: int) -> list[slice]:
    """A window's rows in two pieces for in_parts, or in one below SHARED_ROWS."""
    if height < SHARED_ROWS:
        return [slice(0, height)]
    return [slice(0, height // 2), slice(height // 2, height)]


def largest_in_row_halves(height: int, work: Callable[[slice], float]) -> float:
    """work(rows) over the row_halves of a window `height` rows high, through in_parts, and the largest of what the
    pieces return: where each returns its rows' largest gradient norm, the window's, whoever ran which piece."""
    pieces = row_halves(height)
    largest = [0.0] * len(pieces)

    def piece(index: int, rows: slice) -> Callable[[], None]:
        def run() -> None:
            largest[index] = work(rows)
        return run

    in_parts(*(piece(index, rows) for index, rows in enumerate(pieces)))
    return max(largest)


def finished(acc: Accumulator, region: tuple[slice, slice]) -> bool:
    return MODES[acc.mode].finished(acc, region)


def finish(acc: Accumulator) -> np.ndarray:
    return MODES[acc.mode].finish(acc)


# numba's import and first dispatch cost a process ~0.6 s (with its cache warm; measured on the 2-core
# machine), more than a small frame spends compositing: the default scene's frame composites 11M samples,
# 0.35 s with numpy. So a process composites with numpy until it has done that much numpy work, then loads
# the kernels and keeps them (ski rental: never more than the start-up lost against the better choice).
# The work is estimated from sample counts, so where the switch falls is deterministic.
_KERNELS_START_UP = 0.6  # seconds
_NUMPY_SECONDS_PER_SAMPLE = {"composite": 35e-9, "shaded": 150e-9, "iso": 10e-9}  # measured, rounded
_numpy_seconds = 0.0  # numpy compositing done by this process before the kernels were loaded
_compiled_kernels = None


def kernels_pay(acc: Accumulator, samples: int) -> bool:
    """Whether these samples go through the compiled kernels (see _KERNELS_START_UP); False counts them as
    numpy work. The kernels repeat the modes' numpy formulas (their reference) sample by sample with the
    same bits (tests/test_composite.py): 3-6x faster unshaded, 8-9x shaded, 2-3x iso."""
    global _numpy_seconds
    if acc.compiled is not None:
        return acc.compiled
    if _compiled_kernels is not None or _numpy_seconds >= _KERNELS_START_UP:
        return True
    kind = "shaded" if acc.mode == "composite" and acc.lights is not None else acc.mode
    _numpy_seconds += samples * _NUMPY_SECONDS_PER_SAMPLE[kind]
    return False


def loaded_kernels():
    """fdrender.renderer.kernels if compiled_kernels has loaded it, else None (nothing is loaded)."""
    return _compiled_kernels


def compiled_kernels():
    """fdrender.renderer.kernels, imported on first use: numba takes ~0.2 s to import (and ~0.3 s more to
    start on the first call), and only frames that composite or find surfaces need it."""
    global _compiled_kernels
    if _compiled_kernels is None:
        from fdrender.renderer import kernels  # noqa: PLC0415

        _compiled_kernels = kernels
    return _compiled_kernels


# every module of this package is a mode that registers itself
for _module in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_module.name}")
