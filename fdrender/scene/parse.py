"""TOML scene files -> the scene model, validated with the file and key path of every problem; ``--set`` overrides."""

from __future__ import annotations

import difflib
import json
import math
import os
import string
import sys
import warnings
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from fdrender.errors import FdrenderWarning, SceneError
from fdrender.scene.model import (
    BOUNDARIES,
    MAX_LIGHTS,
    METHODS,
    MODES,
    OUTPUT_EXTENSIONS,
    PHANTOMS,
    PNG_BIT_DEPTHS,
    PRECISIONS,
    SPACING_MAX_RATIO,
    SPACING_RANGE,
    WARP_FILTERS,
    WINDOWS,
    CameraSpec,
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
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as err:
        raise SceneError(f"{path}: cannot read scene file ({err.strerror or err})") from err
    except UnicodeDecodeError as err:
        raise SceneError(f"{path}: scene file is not UTF-8 text ({err.reason} at byte {err.start})") from err
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"{path}: invalid TOML: {err}") from err
    report = _Report(str(path))
    overridden = _apply_overrides(data, overrides, report)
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


# --- problems ------------------------------------------------------------------------------------

_NOTHING = object()  # "no value to show" / "no valid value", distinct from None


class _Invalid(Exception):
    """A converter's complaint: what is wrong and the rule the value should follow."""

    def __init__(self, what: str, expected: str):
        super().__init__(what)
        self.what, self.expected = what, expected


class _Report:
    """Collects every problem of one scene so that they are all reported at once."""

    def __init__(self, source: str):
        self.source = source
        self.lines: list[str] = []
        self.overridden: Collection[str] = ()
        self.bad: set[str] = set()  # keys whose value was rejected: cross-checks skip them

    def add(self, key: str, what: str, got: Any = _NOTHING, expected: str | None = None) -> None:
        where = "command line" if _under(key, self.overridden) else self.source
        detail = [] if got is _NOTHING else [f"got {_show(got)}"]
        detail += [] if expected is None else [f"expected {expected}"]
        self.lines.append(f"{where}: {key}: {what}" + (f" ({'; '.join(detail)})" if detail else ""))

    def convert(self, key: str, value: Any, conv: Callable[[Any], Any]) -> Any:
        """``conv(value)``, or _NOTHING after recording the problem."""
        try:
            return conv(value)
        except _Invalid as err:
            self.add(key, err.what, value, err.expected)
            self.bad.add(key)
            return _NOTHING

    def unknown_keys(self, prefix: str, table: dict, allowed: Collection[str]) -> None:
        for key in table:
            if key not in allowed:
                self.add(_join(prefix, key), "unknown key" + _did_you_mean(key, allowed),
                         expected="one of: " + ", ".join(allowed))

    def warn(self, key: str, what: str) -> None:
        where = "command line" if _under(key, self.overridden) else self.source
        warnings.warn(f"{where}: {key}: {what}", FdrenderWarning, stacklevel=2)

    def raise_if_any(self) -> None:
        if self.lines:
            raise SceneError("\n".join(self.lines))


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


def _under(key: str, prefixes: Collection[str]) -> bool:
    """Whether `key` is, lies under, or holds (a section made by --set) one of the dotted prefixes."""
    return any(key == p or key.startswith((p + ".", p + "[")) or p.startswith(key + ".") for p in prefixes)


def _did_you_mean(key: str, allowed: Collection[str]) -> str:
    close = difflib.get_close_matches(key, list(allowed), n=1)
    return f', did you mean "{close[0]}"?' if close else ""


def _show(value: Any) -> str:
    """`value` written the way the scene file writes it (TOML), shortened when long."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, (str, Path)):
        text = json.dumps(str(value), ensure_ascii=False)
    elif isinstance(value, (list, tuple)):
        text = "[" + ", ".join(_show(v) for v in value) + "]"
    elif isinstance(value, dict):
        text = "{" + ", ".join(f"{k} = {_show(v)}" for k, v in value.items()) + "}"
    else:
        text = str(value)
    return text if len(text) <= 80 else text[:77] + "..."


# --- converters: value -> checked value, or raise _Invalid ---------------------------------------


def _interval(kind: str, low: float | None, high: float | None, low_open: bool) -> str:
    if low is None and high is None:
        return kind
    if high is None:
        return f"{kind} {'>' if low_open else '>='} {low:g}"
    if low is None:
        return f"{kind} <= {high:g}"
    return f"{kind} in {'(' if low_open else '['}{low:g}, {high:g}]"


def _number(low: float | None = None, high: float | None = None, *, low_open: bool = False):
    """A finite int or float (never a bool) in the interval; returned as float."""
    rule = _interval("a number", low, high, low_open)

    def conv(value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _Invalid("not a number", rule)
        if not math.isfinite(value):
            raise _Invalid("not a finite number", rule)
        if (low is not None and (value < low or (low_open and value == low))) or (
            high is not None and value > high
        ):
            raise _Invalid("out of range", rule)
        return float(value)

    return conv


def _integer(low: int | None = None, high: int | None = None):
    """An int (not a float, not a bool) in low..high."""
    rule = f"an integer in {low}..{high}" if high is not None else _interval("an integer", low, None, False)

    def conv(value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _Invalid("not an integer", rule)
        if (low is not None and value < low) or (high is not None and value > high):
            raise _Invalid("out of range", rule)
        return value

    return conv


def _choice(allowed: Sequence[Any]):
    """One of `allowed` (strings, or ints for bit_depth), compared exactly."""
    rule = "one of " + ", ".join(_show(a) for a in allowed)

    def conv(value: Any) -> Any:
        if type(value) is not type(allowed[0]):  # also keeps true from passing as 1 and 8.0 as 8
            raise _Invalid("wrong type", rule)
        if value not in allowed:
            hint = _did_you_mean(value, allowed) if isinstance(value, str) else ""
            raise _Invalid("unknown value" + hint, rule)
        return value

    return conv


def _bool(value: Any) -> bool:
    if not isinstance(value, bool):  # 0 and 1 are not booleans in TOML, nor here
        raise _Invalid("not a boolean", "true or false")
    return value


def _string(value: Any) -> str:
    if not isinstance(value, str) or not value:
        raise _Invalid("not a non-empty string", "a string")
    return value


def _vector(names: str, item: Callable[[Any], Any], *, scalar_ok: bool = False):
    """A list of len(names.split(", ")) items, e.g. names = "x, y, z"; a single item if `scalar_ok`."""
    n = len(names.split(", "))

    def conv(value: Any) -> tuple:
        if scalar_ok and not isinstance(value, list):
            try:
                return (item(value),) * n
            except _Invalid as err:
                raise _Invalid(err.what, f"{err.expected}, or a list [{names}] of them") from None
        if not isinstance(value, list) or len(value) != n:
            what = "not a list" if not isinstance(value, list) else f"wrong length ({len(value)})"
            raise _Invalid(what, f"a list [{names}]")
        try:
            return tuple(item(v) for v in value)
        except _Invalid as err:
            raise _Invalid(err.what, f"[{names}], each {err.expected}") from None

    return conv


def _background(value: Any) -> tuple[float, float, float, float]:
    """[r, g, b] (opaque) or [r, g, b, a], each in [0, 1]."""
    names = "r, g, b, a" if isinstance(value, list) and len(value) == 4 else "r, g, b"
    try:
        rgba = _vector(names, _number(0, 1))(value)
    except _Invalid as err:
        raise _Invalid(err.what, err.expected.replace("[r, g, b]", "[r, g, b] or [r, g, b, a]")) from None
    return rgba if len(rgba) == 4 else (*rgba, 1.0)


def _spacing(value: Any) -> tuple[float, float, float]:
    """[x, y, z] (or one number, isotropic), each in SPACING_RANGE, max/min <= SPACING_MAX_RATIO."""
    spacing = _vector("x, y, z", _number(*SPACING_RANGE), scalar_ok=True)(value)
    if max(spacing) > SPACING_MAX_RATIO * min(spacing):
        raise _Invalid("too anisotropic", f"max(spacing) / min(spacing) <= {SPACING_MAX_RATIO:g}")
    return spacing


def _boundary(value: Any) -> str | tuple[str, str, str]:
    """One of BOUNDARIES, or a list [x, y, z] of them; a list of three equal ones is that one."""
    one = _choice(BOUNDARIES)
    if not isinstance(value, list):
        try:
            return one(value)
        except _Invalid as err:
            raise _Invalid(err.what, f"{err.expected}, or a list [x, y, z] of them") from None
    per_axis = _vector("x, y, z", one)(value)
    return per_axis[0] if len(set(per_axis)) == 1 else per_axis


def _nan(value: Any) -> float | None:
    """"error" (refuse NaN and infinite voxels) or the finite number they become."""
    if value == "error":
        return None
    try:
        return _number()(value)
    except _Invalid:
        raise _Invalid("neither \"error\" nor a number", '"error", or a finite number such as -1000') from None


def _value_range(value: Any) -> tuple[float, float]:
    lo, hi = _vector("lo, hi", _number())(value)
    if not lo < hi:
        raise _Invalid("empty range", "[lo, hi] with lo < hi")
    return lo, hi


def _gradient_weight(value: Any) -> tuple[float, float]:
    lo, hi = _vector("lo, hi", _number(0))(value)
    if not lo < hi:
        raise _Invalid("empty range", "[lo, hi] with 0 <= lo < hi")
    return lo, hi


def _direction(value: Any) -> tuple[float, float, float]:
    """[x, y, z], not all zero; returned normalised."""
    xyz = _vector("x, y, z", _number())(value)
    length = math.hypot(*xyz)  # hypot, not a sum of squares: [1e300, 0, 0] must not overflow
    if length == 0:
        raise _Invalid("zero length", "[x, y, z], not all zero")
    return tuple(c / length for c in xyz)


_FRAME_RULE = 'a path whose only placeholder is {frame}, e.g. "out/frame_{frame:04d}.exr"'


def _output_path(value: Any) -> Path:
    text = _string(value)
    try:
        fields = [name for _, name, _, _ in string.Formatter().parse(text) if name is not None]
        bad = [name for name in fields if name != "frame"]
        if bad:
            raise _Invalid(f"unknown placeholder {{{bad[0]}}}", _FRAME_RULE)
        example = text.format(frame=0)
    except (ValueError, TypeError, IndexError, KeyError) as err:
        raise _Invalid(f"bad placeholder ({err})", _FRAME_RULE) from None
    if Path(example).suffix.lower() not in OUTPUT_EXTENSIONS:
        raise _Invalid("unsupported file extension", "a file name ending in " + " or ".join(OUTPUT_EXTENSIONS))
    return Path(text)


def _input_path(base: Path):
    """A file name relative to `base` (the scene file's folder), returned absolute."""

    def conv(value: Any) -> Path:
        return Path(os.path.abspath(base / Path(_string(value)).expanduser()))

    return conv


_DTYPES = ("uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64")
_FLOAT = _number()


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
    if spec.path is not None and not spec.path.exists():
        report.add("volume.path", f"file not found: {spec.path}", table["path"], "an existing file, relative to the scene file's folder")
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
    if (header_spacing is not None and "spacing" not in table and spec.path is not None and spec.path.exists()
            and "phantom" not in table):
        stated = header_spacing(spec)
        if stated is not None:
            try:
                spec = replace(spec, spacing=_spacing(list(stated)))
            except _Invalid as err:
                report.add("volume.spacing", f"the file's header states an unusable spacing: {err.what}",
                           list(stated), f"{err.expected}; or set volume.spacing")
    return spec


def _camera(report: _Report, table: dict) -> CameraSpec:
    return _build(report, "camera", table, CameraSpec, {
        "azimuth": _FLOAT,
        "elevation": _number(-90, 90),
        "roll": _FLOAT,
        "zoom": _number(0, 64, low_open=True),
        "size": _vector("W, H", _integer(1, 16384)),
        "target": _vector("x, y, z", _FLOAT),
    })


def _render(report: _Report, table: dict) -> RenderSpec:
    return _build(report, "render", table, RenderSpec, {
        "method": _choice(METHODS),
        "mode": _choice(MODES),
        "sampling_distance": _number(0, 8, low_open=True),
        "background": _background,
        "precision": _choice(PRECISIONS),
        "warp": _choice(WARP_FILTERS),
        "shading": _bool,
        "iso_value": _FLOAT,
        "warp_oversampling": _number(1, 8),
    })


_TF_SOURCES = ("points", "preset", "paraview")


def _transfer_function(report: _Report, table: dict, base: Path) -> TransferFunction:
    from fdrender.scene import presets  # plain data and json: no numpy

    report.unknown_keys("transfer_function", table, ("points", "gradient_weight", "preset", "range", "paraview"))
    weight = None
    if "gradient_weight" in table:
        weight = report.convert("transfer_function.gradient_weight", table["gradient_weight"], _gradient_weight)
        weight = None if weight is _NOTHING else weight
    given = [key for key in _TF_SOURCES if key in table]
    if len(given) > 1:
        report.add("transfer_function", "more than one source of points (" + ", ".join(given) + ")",
                   expected="one of points, preset, paraview")
        return TransferFunction(gradient_weight=weight)
    if "range" in table and "preset" not in table:
        report.add("transfer_function.range", "only used with a preset", table["range"],
                   "no range, or an MRI preset (mri-...) with it")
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
    })


def _orbit(report: _Report, table: dict) -> OrbitSpec:
    return _build(report, "orbit", table, OrbitSpec, {
        "frames": _integer(1, 100000),
        "degrees": _FLOAT,
    })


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
    )
    _check_across_sections(report, scene, tables)
    report.raise_if_any()
    return scene


def _check_across_sections(report: _Report, scene: Scene, tables: dict) -> None:
    """Rules that tie keys of different sections together (checked only when both keys are valid)."""
    tf = tables.get("transfer_function", {})
    render = tables.get("render", {})
    mode = None if "render.mode" in report.bad else scene.render.mode
    if mode == "composite" and not any(key in tf for key in _TF_SOURCES):
        report.add("transfer_function.points", 'missing, required when render.mode = "composite"',
                   expected="at least one [[transfer_function.points]] table {value, color, opacity}, "
                            "or transfer_function.preset, or transfer_function.paraview")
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
    # valid but without effect: a warning, so that `--set render.mode=...` on a composite scene still works
    if mode not in (None, "composite"):
        for key, table in (("render.background", render), ("transfer_function.gradient_weight", tf)):
            if key.split(".")[1] in table and key not in report.bad:
                # mip and xray frames hold raw values; iso frames have A = 0 where no surface is hit
                report.warn(key, f'ignored with render.mode = "{mode}" (it applies to composite only)')
    # keys a method ignores (classic shear-warp's sampling and warp) change nothing: a warning
    if "render.method" not in report.bad:
        method = METHODS.entry(scene.render.method)
        for key in method.ignores:
            if key.split(".")[1] in render and key not in report.bad:
                report.warn(key, f'ignored with render.method = "{method.name}" ({method.ignores_because})')
    has_frame = "{frame" in str(scene.output.path).replace("{{", "")
    if scene.orbit.frames > 1 and not has_frame and "output.path" not in report.bad:
        report.add("output.path", f"no {{frame}} placeholder with orbit.frames = {scene.orbit.frames}",
                   str(scene.output.path), _FRAME_RULE)


# --- command-line overrides ----------------------------------------------------------------------


def split_override(item: str) -> tuple[tuple[str, ...], Any]:
    """Split a ``--set`` item ``"dotted.key=VALUE"`` into (key parts, value).

    VALUE is read as a TOML value; one that is not valid TOML is taken as a string
    (``render.mode=mip``). Raises ValueError, with the text the command line shows, when `item` has
    no ``=`` or an empty key part. Whether the key exists is checked later, with the scene.
    """
    key, sep, text = item.partition("=")
    parts = tuple(p.strip() for p in key.split("."))
    if not sep or not all(parts):
        raise ValueError("not KEY=VALUE (expected e.g. camera.azimuth=30)")
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    return parts, value


def _apply_overrides(data: dict, overrides: Sequence[str], report: _Report) -> set[str]:
    """Set each ``dotted.key=VALUE`` of `overrides` in `data` (in place); return the keys set."""
    done = set()
    for item in overrides:
        try:
            parts, value = split_override(item)
        except ValueError as err:
            report.lines.append(f"command line: --set {item}: {err}")
            continue
        table = data
        for depth, part in enumerate(parts[:-1]):
            table = table.setdefault(part, {})
            if not isinstance(table, dict):
                report.lines.append(f"command line: --set {item}: {'.'.join(parts[:depth + 1])} is not a table")
                break
        else:
            table[parts[-1]] = value
            done.add(".".join(parts))
    return done
