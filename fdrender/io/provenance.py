"""What every output file records about how it was made: fdrender's version, the scene's hash, the method and settings.

The scene hash is a SHA-256 of a canonical JSON serialisation of the Scene as rendered, after ``--set``
and the defaults, with the camera of the frame (an orbit's frame f and a single render at that azimuth
hash alike). It covers every key of [volume], [camera], [render], [transfer_function], [lighting] and
output.bit_depth, range, encoding, colormap, colorbar and units (they change PNG pixels). It does not cover the scene file's own path,
output.path, [orbit] (the frame's camera stands for it) nor how the frame was computed (deterministic
mode, threads, cache, memory limit: they change no more than the last bits). A volume file is covered by
its bytes (SHA-256, the one the spectrum cache keys on) and its path relative to the scene file's folder,
so the same checkout in another folder or on another machine hashes the same; a phantom by its name.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from functools import lru_cache
from pathlib import Path

from fdrender.scene import CameraSpec, Scene, VolumeSpec
from fdrender.version import __version__

# The recorded keys that say what a frame shows; `fdrender diff` warns when two files differ in them.
# ("deterministic" is recorded but not among them: it changes no more than the last bits.)
SETTINGS = ("version", "scene_hash", "method", "mode", "size", "zoom", "azimuth", "elevation", "roll",
            "sampling_distance", "precision", "warp", "warp_oversampling")


# (section, key, default) of keys added after the hash's first files: omitted where they hold the default
# "point" is how every frame classified before transfer_function.integration (the default "auto" may pre-integrate: it
# is hashed, where the frame composites; see canonical_scene)
_LATER_KEYS = (("transfer_function", "integration", "point"), ("volume", "crop", None), ("render", "clip", []),
               ("camera", "keyframes", []), ("transfer_function", "colormap", None),
               ("camera", "projection", "orthographic"), ("camera", "distance", None),
               # "spectral" is how every frame's gradients were made before the key (the default "auto" may choose
               # otherwise: it is hashed, unless the frame needs no gradients; see canonical_scene)
               ("render", "gradients", "spectral"))
_LATER_OUTPUT_KEYS = (("encoding", "srgb"), ("colormap", "gray"), ("colorbar", False), ("units", ""))


def scene_hash(scene: Scene, camera: CameraSpec) -> str:
    """The SHA-256 (hex) of `canonical_scene(scene, camera)`."""
    text = json.dumps(canonical_scene(scene, camera), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def canonical_scene(scene: Scene, camera: CameraSpec) -> dict:
    """The scene as rendered with `camera`, as plain JSON data: what `scene_hash` hashes (see the module)."""
    sections = {name: _plain(getattr(scene, name)) for name in ("camera", "render", "transfer_function", "lighting")}
    sections["camera"] = _plain(camera)
    sections["volume"] = _plain(dataclasses.replace(scene.volume, path=None))
    # keys added since files recorded hashes hash as before at their default (resume and goldens stay valid)
    for section, key, default in _LATER_KEYS:
        if sections[section].get(key) == default:
            del sections[section][key]
    if "gradients" in sections["render"]:
        from fdrender.renderer.pipeline import needs_gradients  # noqa: PLC0415 - numpy, only for this

        if not needs_gradients(scene):  # how gradients would be made changes nothing that needs none
            del sections["render"]["gradients"]
    integration = scene.transfer_function.integration
    if scene.render.mode != "composite" or (integration == "auto"
                                            and scene.transfer_function.gradient_weight is not None):
        # only composite classifies along the ray; "auto" with gradient-weighted opacity is always the point rule
        sections["transfer_function"].pop("integration", None)
    sections["volume"].pop("allow_external_data", None)  # what may be read, not what is rendered
    if not sections["volume"].get("skip_unreadable"):  # at its default, hashed as before the key existed
        sections["volume"].pop("skip_unreadable", None)
    sections["volume"]["source"] = _volume_source(scene)
    sections["output"] = {"bit_depth": scene.output.bit_depth, "range": _plain(scene.output.range)}
    # the PNG keys added later change pixels too; at their defaults they hash as before
    for key, default in _LATER_OUTPUT_KEYS:
        if getattr(scene.output, key) != default:
            sections["output"][key] = _plain(getattr(scene.output, key))
    if scene.render.background is None:  # the default, once written (0, 0, 0, 0): its frames hash as before
        sections["render"]["background"] = [0.0, 0.0, 0.0, 0.0]
    elif scene.render.background == (0.0, 0.0, 0.0, 0.0):  # now a transparent PNG, which the default is not
        sections["output"]["png_background"] = "transparent"
    return sections


def frame_metadata(scene: Scene, frame: int, camera: CameraSpec, size: tuple[int, int], *,
                   deterministic: bool) -> dict[str, str]:
    """The metadata an output file of `frame` records (image.write_frame writes it as 'fdrender:<key>')."""
    render = scene.render
    recorded = {
        "version": __version__,
        "scene": str(scene.source),
        "scene_hash": scene_hash(scene, camera),
        "frame": str(frame),
        "method": render.method,
        "mode": render.mode,
        "size": f"{size[0]}x{size[1]}",
        "zoom": f"{camera.zoom:g}",
        "azimuth": f"{camera.azimuth:g}",
        "elevation": f"{camera.elevation:g}",
        "roll": f"{camera.roll:g}",
        "sampling_distance": f"{render.sampling_distance:g}",
        "precision": render.precision,
        "warp": render.warp,
        "warp_oversampling": f"{render.warp_oversampling:g}",
        "deterministic": "true" if deterministic else "false",
    }
    if render.mode == "iso":
        recorded["iso_value"] = f"{render.iso_value:g}"
    if render.mode == "composite":
        recorded["shading"] = "true" if render.shading else "false"
    return recorded


def differing_settings(a: dict[str, str], b: dict[str, str]) -> dict[str, tuple[str | None, str | None]]:
    """The SETTINGS keys whose recorded values differ between two files' metadata: {key: (a's, b's)}.

    A key neither file records is not a difference; one only one records is (the other's is None).
    """
    return {key: (a.get(key), b.get(key)) for key in SETTINGS
            if a.get(key) != b.get(key)}


def _plain(value):
    """Dataclasses, tuples and paths as JSON data (floats keep every bit: json writes their repr)."""
    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, Path):
        return value.as_posix()
    return value


def _volume_source(scene: Scene) -> dict:
    volume = scene.volume
    if volume.path is None:
        return {"phantom": volume.phantom}
    stat = os.stat(volume.path)
    digest = _volume_digest(volume, stat.st_size, stat.st_mtime_ns)
    base = scene.source.parent if scene.source is not None else Path.cwd()
    return {"file": Path(os.path.relpath(volume.path, base)).as_posix(), "sha256": digest}


@lru_cache(maxsize=8)
def _volume_digest(volume: VolumeSpec, size: int, mtime_ns: int) -> str:
    # the spectrum cache's digest of the file, computed once per file state (an orbit's frames share it)
    from fdrender.io.cache import key_material  # noqa: PLC0415 - cache imports numpy; scene hashing of phantoms does not need it

    return key_material(Scene(volume=volume))["source"]["sha256"]
