"""The scene's validation framework: a report that collects every problem with its key path, and the
converters that check one value (raising _Invalid with what was expected). Private to fdrender.scene."""

from __future__ import annotations

import difflib
import json
import math
import os
import re
import string
import warnings
from collections.abc import Callable, Collection, Sequence
from pathlib import Path
from typing import Any

from fdrender.errors import FdrenderWarning, SceneError
from fdrender.scene.model import BOUNDARIES, OUTPUT_EXTENSIONS, SPACING_MAX_RATIO, SPACING_RANGE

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


# What file systems take (Linux's NAME_MAX and PATH_MAX): a longer name fails only when the frame is written.
_NAME_MAX = 255
_PATH_MAX = 4096
# a width or precision of more digits than this would make names (or strings) no file system takes
_SPEC_DIGITS = re.compile(r"\d{4,}")


def _output_path(value: Any) -> Path:
    text = _string(value)
    try:
        parsed = list(string.Formatter().parse(text))
        fields = [name for _, name, _, _ in parsed if name is not None]
        bad = [name for name in fields if name != "frame"]
        if bad:
            raise _Invalid(f"unknown placeholder {{{bad[0]}}}", _FRAME_RULE)
        for _, name, spec, conversion in parsed:
            if name is not None and (conversion or _SPEC_DIGITS.search(spec or "")):
                raise _Invalid(f"unsupported placeholder format {{{name}{'!' + conversion if conversion else ''}"
                               f"{':' + spec if spec else ''}}}", _FRAME_RULE)
        example = text.format(frame=0)
    except (ValueError, TypeError, IndexError, KeyError, AttributeError, OverflowError) as err:
        raise _Invalid(f"bad placeholder ({err})", _FRAME_RULE) from None
    _check_path_length(example)
    if Path(example).suffix.lower() not in OUTPUT_EXTENSIONS:
        raise _Invalid("unsupported file extension", "a file name ending in " + " or ".join(OUTPUT_EXTENSIONS))
    return Path(text)


def _check_path_length(name: str) -> None:
    """Refuse an output name no file system takes, before anything is rendered."""
    if "\0" in name:
        raise _Invalid("a NUL character in the file name", "a file name without NUL characters")
    encoded = os.fsencode(name)
    longest = max(encoded.split(b"/"), key=len)
    if len(longest) > _NAME_MAX - 32:  # the temporary file beside it adds '.', a tag and '.tmp<ext>'
        raise _Invalid(f"a file or folder name of {len(longest)} bytes",
                       f"names of at most {_NAME_MAX - 32} bytes (the file system takes {_NAME_MAX})")
    if len(encoded) > _PATH_MAX - 64:
        raise _Invalid(f"a path of {len(encoded)} bytes", f"at most {_PATH_MAX - 64} bytes")


def _frame_pattern_collision(path_pattern: Path, frames: int) -> tuple[int, int, str] | None:
    """(first frame, second frame, name) of two frames the pattern maps to one file (e.g. {frame:.0e}), or None.

    Also checks every frame's name against the length limits (a wider number is a longer name).
    """
    seen: dict[str, int] = {}
    for frame in range(frames):
        name = str(path_pattern).format(frame=frame)
        if name in seen:
            return seen[name], frame, name
        seen[name] = frame
    _check_path_length(max(seen, key=len))
    return None


def _input_path(base: Path):
    """A file name relative to `base` (the scene file's folder), returned absolute."""

    def conv(value: Any) -> Path:
        return Path(os.path.abspath(base / Path(_string(value)).expanduser()))

    return conv


_DTYPES = ("uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64")
_FLOAT = _number()
