"""The Python API behind the package root: render a numpy array, a volume file or a scene to Frames that write themselves."""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fdrender.renderer import pipeline
from fdrender.run import load
from fdrender.scene import CameraSpec, LightingSpec, OutputSpec, RenderSpec, Scene, TransferFunction, VolumeSpec

_RENDER_KEYS = tuple(f.name for f in dataclasses.fields(RenderSpec))
_VOLUME_KEYS = tuple(f.name for f in dataclasses.fields(VolumeSpec) if f.name not in ("path", "phantom"))
_OUTPUT_KEYS = ("bit_depth", "range")


@dataclasses.dataclass(frozen=True)
class Frame(pipeline.Frame):
    """A rendered frame and what made it.

    rgba : (H, W, 4) float32: composite and iso premultiplied RGBA; mip and xray the raw value in R, G
    and B, A the share of the pixel's ray inside the volume's box (docs/design.md §1).
    aovs : extra named (H, W) float32 channels (iso: "Z", "N.X", "N.Y", "N.Z").
    scene, camera, frame : the scene, the camera and the orbit frame index it was rendered with.
    """

    scene: Scene | None = None
    camera: CameraSpec | None = None
    frame: int = 0
    voxels_digest: str | None = None  # sha256 of the voxels, for frames of an array (their scene names no file)

    def write(self, path: str | Path, *, bit_depth: int | None = None,
              value_range: tuple[float, float] | None = None) -> Path:
        """Write the frame to an EXR or PNG file (by its extension), atomically, with the metadata fdrender
        records in every output (version, scene hash, method, mode, camera, ...).

        bit_depth : {8, 16}, PNG only; default the scene's output.bit_depth.
        value_range : (lo, hi), PNG of mip or xray: the values written as 0 and 1; default the scene's
            output.range, else the frame's own minimum and maximum.
        Returns the path written. Raises OutputError where the file cannot be written.
        """
        from fdrender.run import frames  # noqa: PLC0415 - OpenImageIO loads when a file is written

        if self.scene is None:  # a Frame made by hand: no scene to record
            from fdrender.io import image  # noqa: PLC0415

            frames.make_parent(Path(path))
            image.write_frame(Path(path), self, bit_depth=bit_depth or OutputSpec().bit_depth, value_range=value_range)
            return Path(path)
        return frames.write_to_file(self.scene, self.frame, self.camera, self, path, deterministic=False,
                                    bit_depth=bit_depth, value_range=value_range, voxels_digest=self.voxels_digest)


def render(volume: np.ndarray | Scene | str | Path, *, camera: CameraSpec | Mapping | None = None,
           transfer_function: TransferFunction | Mapping | Sequence | None = None,
           lighting: LightingSpec | Mapping | None = None, frame: int = 0, **keys: Any) -> Frame:
    """Render one frame of a volume.

    Parameters
    ----------
    volume : ndarray, Scene, or path
        A (nz, ny, nx) array indexed a[z, y, x] (or 4-D with index=), a Scene, a scene file (.toml), or a
        volume file of any format fdrender reads.
    camera : CameraSpec or mapping of [camera] keys, optional
        e.g. ``{"azimuth": 30, "elevation": 20, "zoom": 2, "size": [256, 256]}``.
    transfer_function : TransferFunction, mapping of [transfer_function] keys, or sequence of points
        Points as ``(value, (r, g, b), opacity)`` tuples or ``{value, color, opacity}`` mappings; a mapping
        may name a ``preset`` instead. Required for mode "composite".
    lighting : LightingSpec or mapping of [lighting] keys, optional
    frame : int
        The orbit frame of a scene with [orbit] (its camera turned by that frame's azimuth).
    **keys
        Any [render] key (``mode``, ``method``, ``sampling_distance``, ``iso_value``, ``shading``,
        ``background``, ``precision``, ``warp``, ``warp_oversampling``), any [volume] key but path and
        phantom (``spacing``, ``boundary``, ``window``, ``pad_value``, ``index``, ``nan``, ...), and the
        [output] keys ``bit_depth`` and ``range`` (for Frame.write). With a Scene or a scene file they
        override its own.

    Returns
    -------
    Frame, which ``write(path)`` writes as EXR or PNG.

    Raises
    ------
    SceneError (every problem at once, with its key path), VolumeError, ResourceError: as the command line
    reports them. TypeError for a keyword that is no scene key.
    """
    scene, voxels = _scene_of(volume, camera, transfer_function, lighting, keys)
    from fdrender.run.prepare import prepare, warn_if_ringing  # noqa: PLC0415

    prepared = prepare(scene, voxels)
    warn_if_ringing(scene, prepared)
    return _render(prepared, scene, frame, _digest(voxels))


def render_orbit(volume: np.ndarray | Scene | str | Path, *, frames: Sequence[int] | None = None,
                 camera: CameraSpec | Mapping | None = None,
                 transfer_function: TransferFunction | Mapping | Sequence | None = None,
                 lighting: LightingSpec | Mapping | None = None, **keys: Any) -> Iterator[Frame]:
    """The frames of an orbit ([orbit] frames and degrees, as keys ``orbit={"frames": 36}`` or the scene's),
    one at a time; the volume's spectrum is computed once. frames : which indices (default all).
    Takes the arguments of `render`."""
    scene, voxels = _scene_of(volume, camera, transfer_function, lighting, keys)
    from fdrender.run.prepare import prepare, warn_if_ringing  # noqa: PLC0415

    prepared = prepare(scene, voxels)
    warn_if_ringing(scene, prepared)
    digest = _digest(voxels)
    for index in range(scene.orbit.frames) if frames is None else frames:
        yield _render(prepared, scene, index, digest)


def _digest(voxels: np.ndarray | None) -> str | None:
    """The sha256 of an array's voxels, which its frames' recorded scene hash covers (None: no array)."""
    return hashlib.sha256(np.ascontiguousarray(voxels).tobytes()).hexdigest() if voxels is not None else None


def _render(prepared, scene: Scene, frame: int, digest: str | None) -> Frame:
    from fdrender.run.frames import out_of_memory  # noqa: PLC0415

    camera = scene.frame_camera(frame)
    with out_of_memory(scene):
        rendered = pipeline.render_frame(prepared, scene, camera)
    return Frame(rgba=rendered.rgba, mode=rendered.mode, aovs=rendered.aovs, scene=scene, camera=camera, frame=frame,
                 voxels_digest=digest)


def _scene_of(volume, camera, transfer_function, lighting, keys: dict) -> tuple[Scene, np.ndarray | None]:
    """The Scene the arguments describe (validated as a scene file is), and the array's voxels if given."""
    if isinstance(volume, (str, Path)) and Path(volume).suffix.lower() == ".toml":
        volume = load.load_scene(Path(volume))
    if isinstance(volume, Scene):  # a scene seen from another camera; the rest is the scene's own
        if transfer_function is not None or lighting is not None or keys:
            raise TypeError("render() of a Scene takes camera= and frame= only (change the rest of the scene "
                            "with dataclasses.replace, or pass the volume and its keys)")
        if camera is not None and not isinstance(camera, CameraSpec):
            from fdrender.scene.parse import parse_camera  # noqa: PLC0415

            camera = parse_camera(_table(camera))
        return (volume if camera is None else dataclasses.replace(volume, camera=camera)), None
    data: dict[str, dict] = {"volume": {}, "render": {}, "output": {}}
    orbit = keys.pop("orbit", None)
    for key, value in keys.items():
        section = ("render" if key in _RENDER_KEYS else "volume" if key in _VOLUME_KEYS
                   else "output" if key in _OUTPUT_KEYS else None)
        if section is None:
            raise TypeError(f"render() got an unexpected keyword {key!r} (expected a [render] key: "
                            f"{', '.join(_RENDER_KEYS)}; a [volume] key: {', '.join(_VOLUME_KEYS)}; or "
                            f"{', '.join(_OUTPUT_KEYS)})")
        data[section][key] = _toml(value)
    for section, value in (("camera", camera), ("lighting", lighting), ("orbit", orbit)):
        if value is not None:
            data[section] = _table(value)
    if orbit is not None:  # the frames are returned, not written: a file name only Frame.write would use
        data["output"].setdefault("path", "frame_{frame:04d}.exr")
    if transfer_function is not None:
        data["transfer_function"] = (_table(transfer_function)
                                     if isinstance(transfer_function, (Mapping, TransferFunction))
                                     else {"points": [_point(p) for p in transfer_function]})
    if isinstance(volume, (str, Path)):
        data["volume"]["path"] = str(Path(volume).absolute())
        return load.parse_scene(_pruned(data)), None
    from fdrender.io.volume import from_array  # noqa: PLC0415

    layout = sorted(set(data["volume"]) & {"shape", "dtype", "byte_order", "array"})
    if layout:
        raise TypeError(f"render() of an array got {', '.join(layout)}, which describe a file's layout "
                        "(an array has its own shape and dtype)")
    scene = load.parse_scene(_pruned(data), voxels_given=True)
    voxels = from_array(volume, scene.volume)
    return dataclasses.replace(scene, volume=dataclasses.replace(scene.volume, shape=voxels.shape[::-1])), voxels


def _table(value) -> dict:
    if dataclasses.is_dataclass(value):
        return {f.name: _toml(getattr(value, f.name)) for f in dataclasses.fields(value)}
    return {key: _toml(item) for key, item in dict(value).items()}


def _point(point) -> dict:
    if isinstance(point, Mapping) or dataclasses.is_dataclass(point):
        return _table(point)
    value, color, opacity = point
    return {"value": _toml(value), "color": _toml(color), "opacity": _toml(opacity)}


def _toml(value):
    """Python values as the TOML reader gives them (lists for tuples and arrays, plain numbers, str paths)."""
    if dataclasses.is_dataclass(value):
        return _table(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (tuple, list)):
        return [_toml(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def _pruned(value):
    """Without the None values (TOML has no null: an unset key is absent)."""
    if isinstance(value, dict):
        return {k: _pruned(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_pruned(v) for v in value]
    return value
