"""TOML scene files -> the scene model: each section's schema and the rules across sections, every problem with its key path."""

from __future__ import annotations

import sys
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from fdrender.errors import SceneError
from fdrender.scene.checks import (  # noqa: PLC2701 - the scene package's own
    _DTYPES,
    _FLOAT,
    _FRAME_RULE,
    _NOTHING,
    _background,
    _bool,
    _boundary,
    _choice,
    _did_you_mean,
    _direction,
    _frame_pattern_collision,
    _gradient_weight,
    _input_path,
    _integer,
    _Invalid,
    _join,
    _nan,
    _number,
    _output_path,
    _Report,
    _spacing,
    _string,
    _value_range,
    _vector,
)
from fdrender.scene.model import (
    COLORMAP_OPACITY,
    COLORMAP_POINTS,
    COLORMAPS,
    GRADIENTS,
    INTEGRATIONS,
    MAX_LIGHTS,
    METHODS,
    MODES,
    PHANTOMS,
    MOVIE_EXTENSIONS,
    PNG_BIT_DEPTHS,
    PNG_ENCODINGS,
    PRECISIONS,
    WARP_FILTERS,
    WINDOWS,
    CameraSpec,
    ClipPlane,
    Keyframe,
    LightingSpec,
    LightSpec,
    OrbitSpec,
    OutputSpec,
    RenderSpec,
    Scene,
    TFPoint,
    TransferFunction,
    VolumeSpec,
)
from fdrender.scene.overrides import apply_overrides

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

# A volume file's header may state the voxel spacing: the caller that may read files says how (io's reader).
HeaderSpacing = Callable[[VolumeSpec], "tuple[float, float, float] | None"]


# --- reading -------------------------------------------------------------------------------------


def load_scene(path: Path, overrides: Sequence[str] = (), *, header_spacing: HeaderSpacing | None = None) -> Scene:
    """Read the TOML scene file `path`, apply ``--set`` style `overrides`, validate, return the Scene.

    Each override is ``"dotted.key=VALUE"`` where VALUE is a TOML value (``camera.azimuth=30``,
    ``volume.spacing=[1,1,2]``, ``output.path="out/a.png"``); a VALUE that is not valid TOML is taken
    as a string (``render.mode=mip``). Raises SceneError listing every problem, one per line.
    header_spacing : reads the spacing a volume file's header states, the default of volume.spacing
    (fdrender.run.load passes io's reader; None: the spacing defaults to 1 whatever the file says).
    """
    path = Path(path)
    starter = (f"a volume file? `fdrender {path}` renders it with a starter scene, and `fdrender new {path} "
               f"-o scene.toml` writes that scene to edit")
    if path.is_dir():
        raise SceneError(f"{path}: is a folder, not a scene file (expected a TOML scene; {starter})")
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as err:
        raise SceneError(f"{path}: cannot read scene file ({err.strerror or err})") from err
    except UnicodeDecodeError as err:
        raise SceneError(f"{path}: not a scene file: not UTF-8 text ({err.reason} at byte {err.start}; expected a "
                         f"TOML scene; {starter})") from err
    return load_scene_text(text, path, overrides, header_spacing=header_spacing)


def load_scene_text(text: str, path: Path, overrides: Sequence[str] = (), *,
                    header_spacing: HeaderSpacing | None = None) -> Scene:
    """`load_scene` of a scene's TOML `text` (relative paths in it are taken from `path`'s folder)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"{path}: invalid TOML: {err}") from err
    except RecursionError:  # the parser recurses once per level of arrays and inline tables
        raise SceneError(f"{path}: invalid TOML: arrays or inline tables nested too deeply for the parser "
                         "(expected a scene: a few levels)") from None
    report = _Report(str(path))
    overridden = apply_overrides(data, overrides, report)
    return _parse(data, path, report, overridden, header_spacing, False)


def parse_scene(data: dict, source: Path | None = None, *, overridden: Collection[str] = (),
                header_spacing: HeaderSpacing | None = None, voxels_given: bool = False) -> Scene:
    """Validate the TOML-shaped dict `data` (as read from the scene file `source`) into a Scene.

    `overridden` names the dotted keys that came from the command line: their messages say so, and a
    relative ``volume.path`` among them is taken relative to the current directory, not the scene's.
    voxels_given : the caller holds the voxels (an array): the scene names neither volume.path nor
    volume.phantom.
    """
    return _parse(data, source, _Report("<scene>" if source is None else str(source)), set(overridden), header_spacing,
                  voxels_given)


def parse_camera(table: dict, source: str = "<camera>") -> CameraSpec:
    """Validate a TOML-shaped [camera] table alone (a camera for a scene already read); SceneError lists every
    problem, named `source`."""
    report = _Report(source)
    camera = _camera(report, table)
    report.raise_if_any()
    return camera


# --- sections ------------------------------------------------------------------------------------


def _build(report: _Report, prefix: str, table: dict, cls: type, converters: dict[str, Callable],
           checked_elsewhere: Sequence[str] = ()) -> Any:
    """``cls(**checked keys of table)``; unknown keys and bad values go to `report`, defaults stay.

    Keys in `checked_elsewhere` are known but left to the caller (arrays of tables, checked one by one).
    """
    report.unknown_keys(prefix, table, [*converters, *checked_elsewhere])
    kwargs = {}
    for key, conv in converters.items():
        if key in table:
            value = report.convert(_join(prefix, key), table[key], conv)
            if value is not _NOTHING:
                kwargs[key] = value
    return cls(**kwargs)


def _volume(report: _Report, table: dict, base: Path, header_spacing: HeaderSpacing | None,
            voxels_given: bool) -> VolumeSpec:
    spec = _build(report, "volume", table, VolumeSpec, {
        "path": _input_path(base),
        "phantom": _choice(PHANTOMS),
        "shape": _vector("nx, ny, nz", _integer(1)),
        "dtype": _choice(_DTYPES),
        "byte_order": _choice(("little", "big")),
        "array": _string,
        "spacing": _spacing,
        "boundary": _boundary,
        "pad_value": _FLOAT,
        "window": _choice(WINDOWS),
        "window_alpha": _number(0, 1),
        "index": _integer(0),
        "nan": _nan,
        "allow_external_data": _bool,
        "skip_unreadable": _bool,
        "crop": _crop,
    })
    if voxels_given:
        for key in ("path", "phantom"):
            if key in table:
                report.add(f"volume.{key}", "the voxels are given as an array", table[key],
                           f"no volume.{key} with an array")
    elif "path" in table and "phantom" in table:
        report.add("volume", "both path and phantom given", expected="exactly one of volume.path, volume.phantom")
    elif "path" not in table and "phantom" not in table:
        report.add("volume", "no volume given", expected='volume.path = "<file>" or volume.phantom = "marschner-lobb"')
    missing = spec.path is not None and _not_there(spec.path)
    if missing:
        relative = ("the current folder (a path given with --set is)" if "volume.path" in report.overridden
                    else "the scene file's folder")
        report.add("volume.path", f"{missing}: {spec.path}", table["path"], f"an existing file, relative to {relative}")
    is_raw = spec.path is not None and spec.path.suffix.lower() == ".raw"
    if (is_raw or "phantom" in table) and "shape" not in table:
        report.add("volume.shape", "missing", expected="[nx, ny, nz], required for .raw files and phantoms")
    if "phantom" in table and "index" in table:  # a phantom is one 3-D volume: an index would be ignored
        report.add("volume.index", "a phantom has no 4-D data to index", table["index"],
                   "volume.index only with a 4-D volume file")
    if "phantom" in table and spec.shape is not None and min(spec.shape) < 2:
        # a phantom is sampled on a lattice spanning [-1, 1]: one sample per axis spans nothing
        report.add("volume.shape", "too small for a phantom", table["shape"],
                   "[nx, ny, nz], each an integer >= 2 for a phantom")
    if is_raw and "dtype" not in table:
        report.add("volume.dtype", "missing", expected="one of " + ", ".join(_DTYPES) + ", required for .raw files")
    if (header_spacing is not None and "spacing" not in table and spec.path is not None and not missing
            and "phantom" not in table):
        stated = header_spacing(spec)
        if stated is not None:
            try:
                spec = replace(spec, spacing=_spacing(list(stated)))
            except _Invalid as err:
                report.add("volume.spacing", f"the file's header states an unusable spacing: {err.what}",
                           list(stated), f"{err.expected}; or set volume.spacing")
    return spec


_CAMERA_KEYS = {
    "azimuth": _FLOAT,
    "elevation": _number(-90, 90),
    "roll": _FLOAT,
    "zoom": _number(0, 64, low_open=True),
    "size": _vector("W, H", _integer(1, 16384)),
    "target": _vector("x, y, z", _FLOAT),
}


PROJECTIONS = ("orthographic", "perspective")


def _camera(report: _Report, table: dict) -> CameraSpec:
    # projection and distance hold for the whole path: keyframes do not take them
    spec = _build(report, "camera", table, CameraSpec,
                  {**_CAMERA_KEYS, "projection": _choice(PROJECTIONS), "distance": _number(0, low_open=True)},
                  checked_elsewhere=("keyframes",))
    if spec.projection == "perspective" and "distance" not in table:
        report.add("camera.distance", 'missing, required when camera.projection = "perspective"',
                   expected="a number > 0, the world distance from the eye to camera.target")
    elif (spec.projection == "orthographic" and "distance" in table
          and not {"camera.distance", "camera.projection"} & set(report.bad)):
        report.warn("camera.distance", 'ignored with camera.projection = "orthographic" (it places a perspective eye)')
    if "keyframes" not in table:
        return spec
    raw = table["keyframes"]
    if not isinstance(raw, list) or not raw or not all(isinstance(key, dict) for key in raw):
        report.add("camera.keyframes", "not an array of tables", raw,
                   "[[camera.keyframes]] tables, each with frame and camera keys")
        return spec
    keyframes = []
    for i, key in enumerate(raw):
        if "frame" not in key:
            report.add(f"camera.keyframes[{i}].frame", "missing", expected="an integer >= 0, the frame it is at")
        keyframes.append(_build(report, f"camera.keyframes[{i}]", key, Keyframe,
                                {"frame": _integer(0, 100000), **_CAMERA_KEYS}))
    for i in range(1, len(keyframes)):
        if "frame" in raw[i] and "frame" in raw[i - 1] and not keyframes[i].frame > keyframes[i - 1].frame:
            report.add(f"camera.keyframes[{i}].frame", "keyframes must be sorted by frame", raw[i]["frame"],
                       f"a frame > {keyframes[i - 1].frame}, the frame of keyframes[{i - 1}]")
    return replace(spec, keyframes=tuple(keyframes))


def _render(report: _Report, table: dict) -> RenderSpec:
    spec = _build(report, "render", table, RenderSpec, {
        "method": _choice(METHODS),
        "mode": _choice(MODES),
        "sampling_distance": _number(0, 8, low_open=True),
        "background": _background,
        "precision": _choice(PRECISIONS),
        "warp": _choice(WARP_FILTERS),
        "shading": _bool,
        "iso_value": _FLOAT,
        "gradients": _choice(GRADIENTS),
        "warp_oversampling": _number(1, 8),
    }, checked_elsewhere=("clip",))
    if "clip" not in table:
        return spec
    raw = table["clip"]
    if not isinstance(raw, list) or not raw or not all(isinstance(plane, dict) for plane in raw):
        report.add("render.clip", "not an array of tables", raw, "[[render.clip]] tables, each with point and normal")
        return spec
    planes = []
    for i, plane in enumerate(raw):
        if "normal" not in plane:
            report.add(f"render.clip[{i}].normal", "missing",
                       expected="[x, y, z], not all zero: the side of the plane that is kept")
        planes.append(_build(report, f"render.clip[{i}]", plane, ClipPlane, {
            "point": _vector("x, y, z", _FLOAT),
            "normal": _direction,
        }))
    return replace(spec, clip=tuple(planes))


_TF_SOURCES = ("points", "preset", "paraview", "colormap")


def _transfer_function(report: _Report, table: dict, base: Path) -> TransferFunction:
    report.unknown_keys("transfer_function", table,
                        ("points", "gradient_weight", "preset", "range", "paraview", "integration", "colormap"))
    tf = _transfer_function_points(report, table, base)
    if "integration" in table:
        integration = report.convert("transfer_function.integration", table["integration"], _choice(INTEGRATIONS))
        if integration is not _NOTHING:
            tf = replace(tf, integration=integration)
    return tf


def _transfer_function_points(report: _Report, table: dict, base: Path) -> TransferFunction:
    from fdrender.scene import presets  # plain data and json: no numpy

    weight = None
    if "gradient_weight" in table:
        weight = report.convert("transfer_function.gradient_weight", table["gradient_weight"], _gradient_weight)
        weight = None if weight is _NOTHING else weight
    given = [key for key in _TF_SOURCES if key in table]
    if len(given) > 1:
        report.add("transfer_function", "more than one source of points (" + ", ".join(given) + ")",
                   expected="one of points, preset, paraview, colormap")
        return TransferFunction(gradient_weight=weight)
    if "range" in table and "preset" not in table and "colormap" not in table:
        report.add("transfer_function.range", "only used with a preset or a colormap", table["range"],
                   "no range, or an MRI preset (mri-...) or a colormap with it")
    if "colormap" in table:
        name = report.convert("transfer_function.colormap", table["colormap"], _choice(COLORMAPS))
        if "range" not in table:
            report.add("transfer_function.range", "missing, required with transfer_function.colormap",
                       expected="[lo, hi], the data values the colour map spans (see fdrender info)")
            return TransferFunction(gradient_weight=weight)
        value_range = report.convert("transfer_function.range", table["range"], _value_range)
        if name is _NOTHING or value_range is _NOTHING:
            return TransferFunction(gradient_weight=weight)
        lo, hi = value_range
        steps = [i / (COLORMAP_POINTS - 1) for i in range(COLORMAP_POINTS)]
        # white placeholders: the renderer takes each point's colour from the map (optics.tf_tables)
        points = tuple(TFPoint(lo + t * (hi - lo), (1.0, 1.0, 1.0), t * COLORMAP_OPACITY) for t in steps)
        return TransferFunction(points, gradient_weight=weight, colormap=name)
    if "preset" in table:
        name = report.convert("transfer_function.preset", table["preset"], _choice(presets.PRESETS))
        value_range = None
        if "range" in table:
            value_range = report.convert("transfer_function.range", table["range"], _value_range)
        if name is _NOTHING or value_range is _NOTHING:
            return TransferFunction(gradient_weight=weight)
        try:
            points = presets.preset_points(name, value_range)
        except ValueError:
            if value_range is None:
                report.add("transfer_function.range", f"missing, required by preset {name!r}",
                           expected="[lo, hi], the data values its scale 0..1 spans (see fdrender info)")
            else:
                report.add("transfer_function.range", f"not used by preset {name!r}", table["range"],
                           "no range: CT presets are in Hounsfield units")
            return TransferFunction(gradient_weight=weight)
        return TransferFunction(tuple(TFPoint(v, c, o) for v, c, o in points), gradient_weight=weight)
    if "paraview" in table:
        path = report.convert("transfer_function.paraview", table["paraview"], _input_path(base))
        if path is _NOTHING:
            return TransferFunction(gradient_weight=weight)
        try:
            points = presets.paraview_points(path)
        except ValueError as err:
            report.add("transfer_function.paraview", f"{path}: {err}", table["paraview"],
                       "a ParaView colour-map JSON export with RGBPoints and Points")
            return TransferFunction(gradient_weight=weight)
        return TransferFunction(tuple(TFPoint(v, c, o) for v, c, o in points), gradient_weight=weight)
    if "points" not in table:
        return TransferFunction(gradient_weight=weight)
    raw = table["points"]
    if not isinstance(raw, list) or not all(isinstance(p, dict) for p in raw):
        report.add("transfer_function.points", "not an array of tables", raw,
                   "[[transfer_function.points]] tables with value, color, opacity")
        return TransferFunction(gradient_weight=weight)
    if not raw:
        report.add("transfer_function.points", "no points", raw, "at least one point")
    points = []
    for i, point in enumerate(raw):
        key = f"transfer_function.points[{i}]"
        if "value" not in point:
            report.add(f"{key}.value", "missing", expected="a number")
        points.append(_build(report, key, point, _PartialTFPoint, {
            "value": _FLOAT,
            "color": _vector("r, g, b", _number(0, 1)),
            "opacity": _number(0, 1),
        }))
    for i in range(1, len(points)):
        prev, this = points[i - 1].value, points[i].value
        if prev is not None and this is not None and not this > prev:
            report.add(f"transfer_function.points[{i}].value", "points must be sorted by value", raw[i]["value"],
                       f"a value > {prev:g}, the value of points[{i - 1}]")
    if any(p.value is None for p in points):
        return TransferFunction(gradient_weight=weight)
    return TransferFunction(tuple(TFPoint(p.value, p.color, p.opacity) for p in points), gradient_weight=weight)


@dataclass(frozen=True)
class _PartialTFPoint:
    """A TFPoint whose value may be missing while the rest of the point is still checked."""

    value: float | None = None
    color: tuple[float, float, float] = TFPoint.__dataclass_fields__["color"].default
    opacity: float = TFPoint.__dataclass_fields__["opacity"].default


def _lighting(report: _Report, table: dict) -> LightingSpec:
    spec = _build(report, "lighting", table, LightingSpec, {
        "ambient": _number(0, 4),
        "diffuse": _number(0, 4),
        "specular": _number(0, 4),
        "shininess": _number(1, 1024),
    }, checked_elsewhere=("lights",))
    if "lights" not in table:
        return spec
    raw = table["lights"]
    if not isinstance(raw, list) or not all(isinstance(light, dict) for light in raw):
        report.add("lighting.lights", "not an array of tables", raw,
                   "[[lighting.lights]] tables with direction, color, intensity")
        return replace(spec, lights=())
    if not raw:
        # an empty list would silently mean the headlight, which is not what "no lights" reads as
        report.add("lighting.lights", "no lights", raw,
                   "at least one [[lighting.lights]] table, or no lights key for the headlight")
    elif len(raw) > MAX_LIGHTS:
        report.add("lighting.lights", f"too many lights ({len(raw)})", expected=f"at most {MAX_LIGHTS} lights")
    lights = []
    for i, light in enumerate(raw):
        key = f"lighting.lights[{i}]"
        if "direction" not in light:
            report.add(f"{key}.direction", "missing", expected="[x, y, z], from the scene towards the light")
        lights.append(_build(report, key, light, LightSpec, {
            "direction": _direction,
            "color": _vector("r, g, b", _number(0, 1)),
            "intensity": _number(0, 100),
        }))
    return replace(spec, lights=tuple(lights))


def _output(report: _Report, table: dict) -> OutputSpec:
    return _build(report, "output", table, OutputSpec, {
        "path": _output_path,
        "bit_depth": _choice(PNG_BIT_DEPTHS),
        "range": _value_range,
        "encoding": _choice(PNG_ENCODINGS),
        "colormap": _choice(COLORMAPS),
        "colorbar": _bool,
        "units": _string,
        "movie": _movie_path,
        "fps": _number(0.1, 240),
        "quality": _integer(1, 10),
        "loop": _bool,
    })


def _movie_path(value: Any) -> Path:
    text = _string(value)
    if Path(text).suffix.lower() not in MOVIE_EXTENSIONS:
        raise _Invalid("unsupported movie extension", "a file name ending in " + " or ".join(MOVIE_EXTENSIONS))
    return Path(text)


def _orbit(report: _Report, table: dict) -> OrbitSpec:
    return _build(report, "orbit", table, OrbitSpec, {
        "frames": _integer(1, 100000),
        "degrees": _FLOAT,
        "axis": _axis,
        "elevation": _FLOAT,
    })


def _axis(value: Any) -> str | tuple[float, float, float]:
    """"x", "y", "z", or a vector [x, y, z], not all zero (returned normalised)."""
    if isinstance(value, str):
        return _choice(("x", "y", "z"))(value)
    try:
        return _direction(value)
    except _Invalid as err:
        raise _Invalid(err.what, '"x", "y", "z", or [x, y, z], not all zero') from None


def _crop(value: Any) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """{min = [x, y, z], max = [x, y, z]}, world units, min < max on every axis."""
    rule = "{min = [x, y, z], max = [x, y, z]} in world units, min < max on every axis"
    if not isinstance(value, dict) or set(value) != {"min", "max"}:
        raise _Invalid("not a table of min and max", rule)
    try:
        low, high = (_vector("x, y, z", _FLOAT)(value[key]) for key in ("min", "max"))
    except _Invalid as err:
        raise _Invalid(err.what, rule) from None
    for name, lo, hi in zip("xyz", low, high, strict=True):
        if not lo < hi:
            raise _Invalid(f"min >= max along {name}", rule)
    return low, high


_SECTIONS = ("volume", "camera", "render", "transfer_function", "lighting", "output", "orbit")
_SECTION_KEYS = {  # for "did you mean camera.zoom?" when a key is written outside its section
    "volume": VolumeSpec, "camera": CameraSpec, "render": RenderSpec, "lighting": LightingSpec,
    "output": OutputSpec, "orbit": OrbitSpec,
}


def _parse(data: dict, source: Path | None, report: _Report, overridden: Collection[str],
           header_spacing: HeaderSpacing | None, voxels_given: bool) -> Scene:
    report.overridden = overridden
    tables = {}
    for name, value in data.items():
        if name not in _SECTIONS:
            homes = [f"{s}.{name}" for s, cls in _SECTION_KEYS.items() if name in cls.__dataclass_fields__]
            hint = f', did you mean "{homes[0]}"?' if homes else _did_you_mean(name, _SECTIONS)
            report.add(name, "unknown section" + hint, expected="sections " + ", ".join(f"[{s}]" for s in _SECTIONS))
        elif not isinstance(value, dict):
            report.add(name, "not a table", value, f"a [{name}] section")
        else:
            tables[name] = value
    scene_dir = Path.cwd() if source is None else Path(source).absolute().parent
    base = Path.cwd() if "volume.path" in overridden else scene_dir

    def base_of(section: str) -> Path:
        return Path.cwd() if f"{section}.paraview" in overridden else scene_dir

    scene = Scene(
        source=source,
        volume=_volume(report, tables.get("volume", {}), base, header_spacing, voxels_given),
        camera=_camera(report, tables.get("camera", {})),
        render=_render(report, tables.get("render", {})),
        transfer_function=_transfer_function(report, tables.get("transfer_function", {}), base_of("transfer_function")),
        lighting=_lighting(report, tables.get("lighting", {})),
        output=_output(report, tables.get("output", {})),
        orbit=_orbit(report, tables.get("orbit", {})),
        overridden=frozenset(overridden),
    )
    if scene.camera.keyframes and "frames" not in tables.get("orbit", {}):
        # a path's frames run up to its last keyframe
        scene = replace(scene, orbit=replace(scene.orbit, frames=scene.camera.keyframes[-1].frame + 1))
    _check_across_sections(report, scene, tables)
    report.raise_if_any()
    return scene


def _not_there(path: Path) -> str | None:
    """Why `path` cannot be a volume file: 'file not found', or the system's reason (a name too long)."""
    try:
        path.stat()
    except (FileNotFoundError, NotADirectoryError):
        return "file not found"
    except OSError as err:
        return f"cannot be looked up ({err.strerror or err})"
    return None


def _check_across_sections(report: _Report, scene: Scene, tables: dict) -> None:
    """Rules that tie keys of different sections together (checked only when both keys are valid)."""
    tf = tables.get("transfer_function", {})
    render = tables.get("render", {})
    mode = None if "render.mode" in report.bad else scene.render.mode
    if mode == "composite" and not any(key in tf for key in _TF_SOURCES):
        report.add("transfer_function.points", 'missing, required when render.mode = "composite"',
                   expected="at least one [[transfer_function.points]] table {value, color, opacity}, "
                            "or transfer_function.preset, paraview or colormap")
    if mode == "iso" and "iso_value" not in render:
        report.add("render.iso_value", 'missing, required when render.mode = "iso"',
                   expected="a number, the value of the surface drawn")
    if mode not in (None, "iso") and "iso_value" in render and "render.iso_value" not in report.bad:
        report.add("render.iso_value", 'only used by mode = "iso"', render["iso_value"],
                   f'no iso_value with render.mode = "{mode}"')
    if mode in ("mip", "xray") and scene.render.shading:
        # iso is always shaded, so shading = true is accepted there and changes nothing
        report.add("render.shading", 'applies to render.mode = "composite" only', True,
                   f'shading = false with render.mode = "{mode}"')
    if (scene.transfer_function.integration == "preintegrated" and scene.transfer_function.gradient_weight is not None
            and "transfer_function.gradient_weight" not in report.bad):
        # a segment's table integrates a function of the scalar alone; the weight is a function of the gradient
        report.add("transfer_function.integration", "preintegrated cannot weigh opacity by the gradient",
                   "preintegrated", 'integration = "point" with gradient_weight, or no gradient_weight')
    # valid but without effect: a warning, so that `--set render.mode=...` on a composite scene still works
    if mode not in (None, "composite"):
        for key, table in (("transfer_function.gradient_weight", tf), ("transfer_function.integration", tf)):
            if key.split(".")[1] in table and key not in report.bad:
                report.warn(key, f'ignored with render.mode = "{mode}" (it applies to composite only)')
    _check_output_keys(report, scene, tables.get("output", {}), mode)
    # keys a method ignores (classic shear-warp's sampling and warp) change nothing: a warning
    if "render.method" not in report.bad:
        method = METHODS.entry(scene.render.method)
        for key in method.ignores:
            if key.split(".")[1] in render and key not in report.bad:
                report.warn(key, f'ignored with render.method = "{method.name}" ({method.ignores_because})')
    if scene.render.clip and mode == "iso" and "render.method" not in report.bad and \
            METHODS.entry(scene.render.method).name == "standard":
        # classic shear-warp finds its surface in the intermediate image, sample by sample, with no ray to cut
        report.add("render.clip", 'not with render.method = "standard" in render.mode = "iso"', expected=
                   'another render.method (iso then solves each pixel\'s ray, cut to the planes), or no clip planes')
    if scene.camera.projection == "perspective" and "render.method" not in report.bad and \
            METHODS.entry(scene.render.method).name == "standard":
        # classic shear-warp samples each voxel slice on its own grid: no slice of it is scaled about the eye
        report.add("camera.projection", '"perspective" needs a method that resamples its slices',
                   "perspective", 'render.method = "fourier" or a spatial filter, or camera.projection = '
                   '"orthographic"')
    keyframes, orbit = scene.camera.keyframes, tables.get("orbit", {})
    if keyframes:
        for key in ("degrees", "axis", "elevation"):
            if key in orbit:
                report.add(f"orbit.{key}", "an orbit's sweep and camera.keyframes both move the camera", orbit[key],
                           "either [orbit] degrees/axis/elevation or [[camera.keyframes]], not both")
    has_frame = "{frame" in str(scene.output.path).replace("{{", "")
    if scene.orbit.frames > 1 and not has_frame and "output.path" not in report.bad:
        report.add("output.path", f"no {{frame}} placeholder with orbit.frames = {scene.orbit.frames}",
                   str(scene.output.path), _FRAME_RULE)
    elif "output.path" not in report.bad and "orbit.frames" not in report.bad:
        # every frame its own file, checked before a frame is rendered ({frame:.0e} names 10 and 11 alike)
        try:
            clash = _frame_pattern_collision(scene.output.path, scene.orbit.frames)
        except _Invalid as err:
            report.add("output.path", err.what, str(scene.output.path), err.expected)
        else:
            if clash is not None:
                first, second, name = clash
                report.add("output.path", f"frames {first} and {second} map to one file, {name}",
                           str(scene.output.path), "a {frame} format that gives every frame its own name")


# output keys that only some frames use: ignored ones are warned of, one way for all of them
_SCALAR_ONLY = ("range", "colormap", "colorbar", "units")  # they map a mip or xray frame's raw values
_PNG_ONLY = ("bit_depth", "encoding", "range", "colormap", "colorbar")  # an EXR holds the linear float values


def _check_output_keys(report: _Report, scene: Scene, output: dict, mode: str | None) -> None:
    warned = set()
    if mode not in (None, "mip", "xray"):
        for key in _SCALAR_ONLY:
            if key in output and f"output.{key}" not in report.bad:
                report.warn(f"output.{key}", f'ignored with render.mode = "{mode}" (it applies to mip and xray only)')
                warned.add(key)
    suffix = Path(str(scene.output.path)).suffix.lower()
    if suffix == ".exr" and "output.path" not in report.bad:
        for key in _PNG_ONLY:
            if key in output and key not in warned and f"output.{key}" not in report.bad:
                report.warn(f"output.{key}", "ignored with an .exr output.path (it applies to PNG only; an EXR holds "
                            "the linear float values)")
    if scene.output.movie is None:
        for key in ("fps", "quality", "loop"):
            if key in output and f"output.{key}" not in report.bad:
                report.warn(f"output.{key}", "ignored without output.movie")
    else:
        if suffix != ".png" and "output.path" not in report.bad:
            report.add("output.movie", "needs PNG frames", str(scene.output.movie),
                       f'an output.path ending in .png (got {str(scene.output.path)!r})')
        if "loop" in output and scene.output.movie.suffix.lower() != ".gif":
            report.warn("output.loop", "ignored unless output.movie is a .gif (mp4 and webm players choose)")
