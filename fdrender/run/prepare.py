"""A frame's view-independent half: the volume's spectrum (or filter coefficients) from the cache or computed."""

from __future__ import annotations

import warnings

import numpy as np

from fdrender.config import default_memory_limit
from fdrender.errors import FdrenderWarning, VolumeError
from fdrender.io import cache as cache_module
from fdrender.io import volume as volume_module
from fdrender.io.cache import SpectrumCache
from fdrender.renderer import bandlimit, methods, spectrum
from fdrender.renderer.pipeline import Prepared, check_memory
from fdrender.scene import Scene

# A spectrum's DC bin is the sum of all voxels; keep it (and what compositing adds up) finite, with a margin
# of a few hundred for the resampling's weights and the line integrals (float32's largest is 3.4e38,
# float64's 1.8e308).
_SAFE = {"float32": 1e36, "float64": 1e300}


def check_scene_memory(scene: Scene, shape_zyx: tuple[int, int, int], memory_limit: int | None = None) -> None:
    """Raise ResourceError if computing the spectrum of a (nz, ny, nx) volume cannot fit the limit.

    Needs only the shape, so a huge volume is refused before it is loaded.
    """
    _, need = spectrum.memory_needed(tuple(shape_zyx), scene.volume.boundary, scene.render.precision)
    helps = ["use a smaller volume"]
    if scene.volume.boundary != "periodic":
        helps.append('set volume.boundary = "periodic" (no extension)')
    if scene.render.precision != "float32":
        helps.append('set render.precision = "float32"')
    check_memory(need, "computing the spectrum of the volume", scene, ", or ".join(helps),
                 memory_limit if memory_limit is not None else default_memory_limit(),
                 ("volume.path", "volume.boundary", "render.precision", "volume.shape"))


def check_frames_memory(scene: Scene, shape_zyx: tuple[int, int, int], memory_limit: int | None = None) -> None:
    """Raise ResourceError where a frame of the scene's orbit would not fit the limit, as render_frame would
    before it allocates: the image, the intermediate image and one batch of slices (pipeline.plan_view and
    slab_costs), from the shape alone (validate runs it without a spectrum)."""
    from fdrender.renderer import modes, pipeline  # noqa: PLC0415

    limit = memory_limit if memory_limit is not None else default_memory_limit()
    padded = spectrum.extended_shape(tuple(shape_zyx), scene.volume.boundary)
    offset = tuple((p - n) // 2 if b == "zero" else 0 for n, p, b in
                   zip(shape_zyx, padded, spectrum.axis_boundaries(scene.volume.boundary), strict=True))
    complex_type = np.complex64 if scene.render.precision == "float32" else np.complex128
    stand_in = spectrum.Spectrum(data=np.empty((0, 0, 0), dtype=complex_type), padded_shape=padded, offset=offset,
                                 shape=tuple(shape_zyx))
    prepared = Prepared(spectrum=stand_in, spacing=scene.volume.spacing, memory_limit=limit)
    mode = modes.get(scene.render.mode)
    for frame in range(scene.orbit.frames):
        camera = scene.frame_camera(frame)
        rates = mode.bracket_rates(scene, camera) if hasattr(mode, "bracket_rates") else None
        plan = pipeline.plan_view(prepared, scene, camera, rates)
        if plan.grids is not None:
            fixed, per_slice = pipeline.slab_costs(prepared, scene, plan)
            check_memory(fixed + per_slice, "the intermediate image and one batch of slices of this view", scene,
                         "reduce camera.zoom or camera.size", limit,
                         ("camera.zoom", "camera.size", "render.warp_oversampling"))


def prepare(scene: Scene, volume: np.ndarray | None = None, *, cache: SpectrumCache | None = None,
            memory_limit: int | None = None) -> Prepared:
    """The volume's spectrum, from the cache when it holds it, else computed (and then stored).

    volume : the loaded (z, y, x) array, or None to load scene.volume only if the spectrum must be
    computed. A spectrum computed and stored is used from the cache's mapping, so frames do not hold
    it in memory.
    """
    limit = memory_limit if memory_limit is not None else default_memory_limit()
    if cache is None or not methods.get(scene.render.method).cached:  # spatial baselines: the extended volume, cheap
        return Prepared(spectrum=_compute(scene, volume, limit), spacing=scene.volume.spacing, memory_limit=limit)
    material = cache_module.key_material(scene)
    key = cache_module.key_of(material)
    data = cache.load(key, material)
    if data is None:
        with cache.lock(key):
            data = cache.load(key, material)  # another process may have computed it while we waited
            if data is None:
                computed = _compute(scene, volume, limit)
                data = (cache.store(key, computed, material) and cache.load(key, material)) or computed
    return Prepared(spectrum=data, spacing=scene.volume.spacing, memory_limit=limit)


def warn_if_ringing(scene: Scene, prepared: Prepared) -> None:
    """Warn where the sinc interpolant will ring (the runs call it once, after prepare): a fourier render of a volume whose
    spectrum is not band-limited (fdrender.renderer.bandlimit), with no window chosen. Not for phantoms:
    Marschner-Lobb is a test signal made to sit near the sampling rate, whose ringing the accuracy reports measure."""
    spec = getattr(prepared, "spectrum", None)
    if (scene.render.method != "fourier" or scene.volume.window != "none" or scene.volume.phantom is not None
            or not isinstance(spec, spectrum.Spectrum)):
        return
    message = bandlimit.ringing_warning(bandlimit.octave_energies(spec.data, spec.padded_shape),
                                        str(scene.volume.path or "volume"))
    if message:
        warnings.warn(message, FdrenderWarning, stacklevel=3)


def _compute(scene: Scene, volume: np.ndarray | None, limit: int):
    """Preprocess the volume and take its 3D FFT ('fourier') or its filter coefficients (the spatial
    methods), refusing before allocating what would not fit."""
    shape = volume.shape if volume is not None else volume_module.volume_shape(scene.volume)
    if shape is not None:  # refused before the volume is read
        check_scene_memory(scene, shape, limit)
    if volume is None:
        volume = volume_module.load_volume(scene.volume)
        if shape is None:  # .npz: the shape is known once loaded
            check_scene_memory(scene, volume.shape, limit)
    largest = float(np.max(np.abs(volume))) if volume.size else 0.0
    precision = scene.render.precision
    with np.errstate(over="ignore"):
        total = largest * volume.size
    if not total <= _SAFE.get(precision, _SAFE["float32"]):
        advice = 'set render.precision = "float64", or rescale the data' if precision == "float32" else "rescale the data"
        raise VolumeError(
            f"{scene.volume.path or scene.volume.phantom}: values up to {largest:.3g} over {volume.size} voxels "
            f"would overflow {precision} spectra ({advice})")
    return methods.get(scene.render.method).prepare(volume, scene.volume, scene.render.precision)
