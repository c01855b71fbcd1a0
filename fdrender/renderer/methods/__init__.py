"""render.method: how a frame's slices are resampled, one registered class per method (docs/design.md §2, steps 4-7).

A method owns what it samples (a spectrum, or a spatial filter's coefficients), the resampling along k, and
the zoom and shift of each slice to the intermediate grid; the pipeline asks only this interface. A new
method is one module here that registers itself.
"""

from __future__ import annotations

import importlib
import pkgutil
from typing import ClassVar

import numpy as np

from fdrender.scene import METHODS as NAMES
from fdrender.scene import RenderSpec, VolumeSpec
from fdrender.scene.vocabulary import Entry


class Method:
    """What the pipeline asks of a resampling method."""

    name: str
    summary: str
    position: float  # where listings and the docs put it
    # render keys that change nothing with this method (the scene warns when they are set)
    ignores: ClassVar[tuple[str, ...]] = ()
    ignores_because: ClassVar[str] = ""
    # its prepared data is the volume's spectrum, worth the on-disk cache (the spatial filters' is cheap)
    cached: ClassVar[bool] = False
    # classic shear-warp: one sample per voxel slice on the slices' own voxel grid (no sampling distance, no zoom)
    voxel_slices: ClassVar[bool] = False

    def prepare(self, volume: np.ndarray, spec: VolumeSpec, precision: str):
        """What frames sample: a spectrum.Spectrum, or a spatial.Coefficients of the same layout."""
        raise NotImplementedError

    def warp_filter(self, render: RenderSpec) -> str:
        """The filter of the final 2D warp."""
        return render.warp

    def resample_chunk(self, padded_k: int) -> int:
        """Slabs of whole chunks of this many slices compute no slice twice (1: any slab)."""
        return 1

    def slice_spacing(self, spec, k_array: int, spacing: float) -> float:
        """The spacing along array axis k_array (in samples) of a frame's slices asked for `spacing`: that, or a
        little less where the method resamples a grid of that spacing faster (fourier: n / M, one FFT of length M
        per line of its spectrum `spec`)."""
        return spacing

    def resample_along_k(self, spec, k_array: int, ks: np.ndarray, n_j: int, grid: tuple[float, float, int],
                         derivative: bool, keep_lines: bool | None = None):
        """The slab's slices at positions ks along array axis k_array (or their k derivatives); keep_lines: whether
        what every slab of the frame recomputes may be kept (fourier's lines; None: the method's default)."""
        raise NotImplementedError

    def zoom_shift(self, slices, n: tuple[int, int], out_shape: tuple[int, int], shifts: np.ndarray,
                   derivative: int | None = None) -> np.ndarray:
        """A batch of slices zoomed and shifted to the intermediate grid, real (derivative: along i (0) or j (1))."""
        raise NotImplementedError

    def sample_slice(self, slice_, n: tuple[int, int], rows: np.ndarray, cols: np.ndarray,
                     derivative: int | None = None, spacing: tuple[float, float] = (1.0, 1.0)) -> np.ndarray:
        """One slice (as resample_along_k returns it) on the grid rows x cols (any positions, in samples of the
        slice; spacing: the grid's, in samples): the perspective shear-warp's own scale for every slice."""
        raise NotImplementedError

    def sample_slice_gradient(self, slice_, along_k, n: tuple[int, int], rows: np.ndarray, cols: np.ndarray,
                              spacing: tuple[float, float] = (1.0, 1.0)) -> tuple[np.ndarray, ...]:
        """(value, d/di, d/dj, d/dk) of sample_slice at once, along_k the slice's k derivative (a method may share
        work between them)."""
        return (*(self.sample_slice(slice_, n, rows, cols, d, spacing) for d in (None, 0, 1)),
                self.sample_slice(along_k, n, rows, cols, None, spacing))


METHODS: dict[str, Method] = {}


def register(method: Method) -> Method:
    """Make `method` the one named method.name, and a value render.method accepts."""
    METHODS[method.name] = method
    NAMES.add(Entry(method.name, method.summary, method.position, method.ignores, method.ignores_because))
    return method


def get(name: str) -> Method:
    return METHODS[name]


# every module of this package registers its methods
for _module in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_module.name}")
