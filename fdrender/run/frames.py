"""An orbit's frames as files: which still need rendering (--skip-existing), one frame to its file, the run's summary.

Shared by the plain loop of `fdrender render` and the workers of fdrender.run.cluster, so a frame is rendered
and recorded the same way wherever it runs. Light to import (no numpy): fdrender.run.orbit imports it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
from dataclasses import dataclass, field
from pathlib import Path

from fdrender.errors import FdrenderError, OutputError, ResourceError, VolumeError
from fdrender.scene import Scene


@dataclass(frozen=True)
class Written:
    """One frame rendered and written: where, how long it took, and by whom."""

    frame: int
    path: Path
    seconds: float
    worker: str = "local"
    # True for the frame that mapped the spectrum on its worker (each worker maps it once, not per frame)
    mapped_spectrum: bool = False


@dataclass
class Summary:
    """What a run did with the frames it was asked for: each frame is counted once."""

    requested: int
    workers: str  # "1 process", "2 workers", ...
    written: list[Written] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    failed: dict[int, str] = field(default_factory=dict)
    # frames that were on a worker when it was lost, and so were rendered again by another
    rerun: list[int] = field(default_factory=list)
    # why `rerun` could not be counted (the scheduler did not answer), or None
    rerun_unknown: str | None = None
    # why the run ended before every frame came back (the cluster went away), or None
    stopped: str | None = None
    seconds: float = 0.0
    movie: Path | None = None  # output.movie, written once every frame of the orbit was there

    def line(self) -> str:
        rate = f" ({len(self.written) / self.seconds:.2f} frames/s)" if self.seconds > 0 and self.written else ""
        parts = [f"rendered {len(self.written)} of {self.requested} frames in {self.seconds:.2f} s{rate} "
                 f"on {self.workers}"]
        if self.skipped:
            parts.append(f"{len(self.skipped)} skipped (already written for this scene)")
        parts.append(f"{len(self.failed)} failed")
        if self.rerun:
            parts.append(f"{len(self.rerun)} rendered again after a lost worker "
                         f"(frame{'s' if len(self.rerun) > 1 else ''} {', '.join(map(str, sorted(self.rerun)))})")
        if self.rerun_unknown:
            parts.append(f"rendered again after a lost worker: unknown ({self.rerun_unknown})")
        return ", ".join(parts)


def write_movie(scene: Scene) -> Path | None:
    """output.movie from the orbit's PNG files, once all of them are there (a --frames run may leave some for
    later: then a warning says how many are missing and no movie is written). None without output.movie."""
    import warnings

    from fdrender.errors import FdrenderWarning

    if scene.output.movie is None:
        return None
    paths = [output_path(scene, f) for f in range(scene.orbit.frames)]
    missing = [f for f, p in zip(range(len(paths)), paths) if not p.exists()]
    if missing:
        warnings.warn(f"{scene.output.movie}: not written: {len(missing)} of the orbit's {len(paths)} frames are "
                      f"not there yet (frame {missing[0]} first); it is written by the run that completes them",
                      FdrenderWarning, stacklevel=2)
        return None
    from fdrender.io import movie

    make_parent(scene.output.movie)
    return movie.write_movie(scene.output.movie, movie.png_frames(paths), fps=scene.output.fps,
                             quality=scene.output.quality, loop=scene.output.loop)


def output_path(scene: Scene, frame: int) -> Path:
    """The file of `frame` (relative paths to the current directory: see `with_absolute_output`)."""
    return scene.output.frame_path(frame)


def check_outputs(scene: Scene, frames: list[int]) -> None:
    """Refuse, before anything is rendered, a frame whose file is the volume or a file the volume reads (a
    detached header's data file, a file of a DICOM series): writing it would destroy the input."""
    import os

    volume = scene.volume.path
    if volume is None:
        return
    from fdrender.io import formats

    volume = Path(volume)
    inputs = {os.path.realpath(volume): volume}
    try:
        with formats.external_data(scene.volume.allow_external_data):
            others = sorted(p for p in volume.iterdir() if p.is_file()) if volume.is_dir() else \
                formats.detached_files(volume)
    except OSError:
        others = []
    inputs.update({os.path.realpath(p): p for p in others})
    for frame in frames:
        path = output_path(scene, frame)
        hit = inputs.get(os.path.realpath(path))
        if hit is not None:
            raise OutputError(
                f"{path}: output.path: frame {frame} would overwrite the volume's file {hit} (got {path}; expected "
                "an output path that is not the volume or a file it reads)")


def with_absolute_output(scene: Scene) -> Scene:
    """The scene with output.path made absolute, for a worker whose current directory is another.

    The scene hash does not cover output.path, so the frames record what they would from here.
    """
    return dataclasses.replace(scene, output=dataclasses.replace(scene.output, path=scene.output.path.absolute()))


def reason_to_render(scene: Scene, frame: int) -> str | None:
    """None when the frame's file already holds this frame of this scene made by this fdrender (the scene
    hash it records is the one this scene records for that frame, provenance.scene_hash, and the version it
    records is this one: the hash does not cover the code, so an upgrade renders the orbit again rather
    than mixing frames of two versions) and decodes completely; else why it must be rendered."""
    from fdrender.io import image, provenance
    from fdrender.version import __version__

    path = output_path(scene, frame)
    try:
        path.stat()
    except OSError:  # missing, or a name no file system takes (write_frame then says why)
        return f"frame {frame}: {path} does not exist"
    try:
        recorded = image.read_metadata(path)
    except FdrenderError as err:
        return f"frame {frame}: {path} is unreadable, rendering it again ({err})"
    recorded_hash = recorded.get("scene_hash")
    if recorded_hash is None:
        return f"frame {frame}: {path} records no scene hash, rendering it again"
    expected = provenance.scene_hash(scene, scene.frame_camera(frame))
    if recorded_hash != expected:
        return (f"frame {frame}: {path} records another scene (hash {recorded_hash[:12]}; this scene's is "
                f"{expected[:12]}), rendering it again")
    version = recorded.get("version")
    if version != __version__:
        return (f"frame {frame}: {path} was made by another fdrender (version {version or '(none)'}; this is "
                f"{__version__}), rendering it again")
    # a frame cut short (a full disk) has a header and metadata that read fine: only one that decodes whole is kept
    broken = image.incomplete(path)
    if broken is not None:
        return f"frame {frame}: {path} does not decode completely, rendering it again ({broken})"
    return None


def render_to_file(scene: Scene, prepared, frame: int, *, deterministic: bool, progress=None,
                   temporary_tag: str | None = None, path: Path | None = None) -> Path:
    """Render orbit frame `frame` of the prepared volume and write it (atomically) with its metadata.

    temporary_tag : names the run in the temporary file's name (see remove_temporaries).
    path : where to write it; None: the frame's output path (output_path).
    """
    from fdrender.renderer import pipeline

    camera = scene.frame_camera(frame)
    with out_of_memory(scene):
        rendered = pipeline.render_frame(prepared, scene, camera, progress=progress)
    return write_to_file(scene, frame, camera, rendered, output_path(scene, frame) if path is None else path,
                         deterministic=deterministic, temporary_tag=temporary_tag)


def write_to_file(scene: Scene, frame: int, camera, rendered, path: Path, *, deterministic: bool,
                  bit_depth: int | None = None, value_range: tuple[float, float] | None = None,
                  temporary_tag: str | None = None, voxels_digest: str | None = None) -> Path:
    """Write a rendered frame of `scene` (atomically, its folder made) with the metadata every output records.

    bit_depth, value_range : PNG only; default the scene's output.bit_depth and value_range(scene, ...).
    voxels_digest : the sha256 of the voxels where the scene's volume is an array (it names no file): the
    recorded scene hash then covers them, so frames of two arrays never share one.
    """
    import numpy as np

    from fdrender.io import image, provenance

    path = Path(path)
    bad = int(rendered.rgba.size - np.count_nonzero(np.isfinite(rendered.rgba)))
    if bad:  # an overflow the volume's checks did not foresee: refused rather than written as black
        raise VolumeError(
            f"{scene.source or 'scene'}: frame {frame}: the rendered image holds non-finite values (got {bad} NaN or "
            f"infinite of {rendered.rgba.size}; expected finite pixels: rescale the volume's values)")
    make_parent(path)
    size = rendered.rgba.shape[1], rendered.rgba.shape[0]
    metadata = provenance.frame_metadata(scene, frame, camera, size, deterministic=deterministic)
    if voxels_digest is not None:
        metadata["scene"] = "<array>"
        metadata["scene_hash"] = hashlib.sha256((metadata["scene_hash"] + voxels_digest).encode()).hexdigest()
    used, rule = value_range_of(scene, rendered, value_range)
    if used is not None:  # what the PNG maps to 0 and 1, so the mapping can be recovered (fdrender info)
        metadata["range"] = f"{used[0]!r} {used[1]!r}"
        metadata["range_rule"] = rule
    output = scene.output
    image.write_frame(path, rendered, bit_depth=bit_depth or output.bit_depth, value_range=used, metadata=metadata,
                      temporary_tag=temporary_tag, background=png_background(scene), encoding=output.encoding,
                      colormap=output.colormap, colorbar=colorbar_units(scene) if output.colorbar else None)
    return path


def png_background(scene: Scene) -> tuple[float, float, float, float] | None:
    """What a PNG of the scene is composited over: render.background, else opaque black. A composite frame's
    rays were composited over a background the scene names already, so its PNG adds none."""
    from fdrender.io.image import DEFAULT_PNG_BACKGROUND

    background = scene.render.background
    if scene.render.mode == "composite":
        return DEFAULT_PNG_BACKGROUND if background is None else None
    return DEFAULT_PNG_BACKGROUND if background is None else background


def colorbar_units(scene: Scene) -> str:
    """The colour bar's unit label: output.units, else what the mode's values are."""
    if scene.output.units:
        return scene.output.units if scene.render.mode == "mip" else f"{scene.output.units} x voxel"
    return "value" if scene.render.mode == "mip" else "value x voxel"


def value_range_of(scene: Scene, rendered, value_range=None) -> tuple[tuple[float, float] | None, str]:
    """(the range a mip or xray frame's values map from, the rule that gave it); (None, "") in other modes.

    The rule, in order: `value_range` given by the caller; output.range; for an orbit (orbit.frames > 1) of a
    volume file or phantom, `steady_range`, one range for every frame; else the frame's own min..max.
    """
    if scene.render.mode not in ("mip", "xray"):
        return None, ""
    if value_range is not None:
        return tuple(value_range), "given"
    if scene.output.range is not None:
        return scene.output.range, "output.range"
    if scene.orbit.frames > 1 and (scene.volume.path is not None or scene.volume.phantom is not None):
        steady = steady_range(scene)
        if steady is not None:
            return steady, f"orbit: {scene.render.mode} bound from the volume"
    from fdrender.io import image

    return image.frame_range(rendered), "frame min..max"


def steady_range(scene: Scene) -> tuple[float, float] | None:
    """One range for all of an orbit's mip or xray frames, a bound that holds in every view (docs/scene.md).

    mip: [min, max] of the voxels (the sinc interpolant's overshoot between them clips).
    xray: [D min(v_min, 0), D max(v_max, 0)], D the box's diagonal in voxel units: no ray is longer.
    None where the bound is empty (a constant zero volume).
    """
    import math

    lo, hi = _voxel_range(scene.volume)
    if scene.render.mode == "xray":
        h = min(scene.volume.spacing)
        nx, ny, nz = _voxel_shape(scene.volume)
        diagonal = math.hypot(nx * scene.volume.spacing[0], ny * scene.volume.spacing[1],
                              nz * scene.volume.spacing[2]) / h
        lo, hi = diagonal * min(lo, 0.0), diagonal * max(hi, 0.0)
    return (lo, hi) if hi > lo else None


_ranges: dict = {}  # VolumeSpec -> ((nx, ny, nz), (min, max)): an orbit's frames read the voxels once


def _voxel_stats(volume):
    if volume not in _ranges:
        import numpy as np

        from fdrender.io import volume as volume_module

        data = volume_module.load_volume(volume)
        _ranges.clear()  # one volume at a time
        _ranges[volume] = (data.shape[::-1], (float(np.min(data)), float(np.max(data))))
    return _ranges[volume]


def _voxel_range(volume) -> tuple[float, float]:
    return _voxel_stats(volume)[1]


def _voxel_shape(volume) -> tuple[int, int, int]:
    return _voxel_stats(volume)[0]


def remove_temporaries(paths: list[Path], tag: str) -> None:
    """Remove what this run's killed writers left of these frames: image.write_frame's hidden temporary
    files named with `tag` (the run's temporary_tag), and no other run's, which may still be writing.

    Called once the run's frames are done (written or failed), by the run that owns them.
    """
    marker = f".{tag}-"
    by_folder: dict[Path, set[str]] = {}
    for path in paths:
        by_folder.setdefault(path.parent, set()).add(path.name)
    for folder, names in by_folder.items():
        try:
            entries = list(folder.iterdir())
        except OSError:
            continue
        for entry in entries:  # '.<name>.<tag>-<hex>.tmp<ext>'
            name, at = entry.name, entry.name.find(marker)
            frame_name = name[1:at] if name.startswith(".") and at > 0 else None
            if frame_name in names and name.endswith(f".tmp{Path(frame_name).suffix}"):
                with contextlib.suppress(OSError):
                    entry.unlink()


@contextlib.contextmanager
def out_of_memory(scene: Scene):
    """numpy failing to allocate is a resource problem of this scene, reported like the others."""
    try:
        yield
    except MemoryError as err:
        detail = str(err) or "an allocation failed"
        raise ResourceError(
            f"{scene.source or 'scene'}: out of memory ({detail}; reduce camera.zoom or camera.size, "
            "or use a smaller volume)") from err


def make_parent(path: Path) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"{path}: cannot create the output folder {path.parent} ({err.strerror or err})") from err

