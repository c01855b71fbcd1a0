"""Transfer-function presets (CT in Hounsfield units, MRI on a [0, 1] scale) and ParaView colour-map import.

Both give plain (value, (r, g, b), opacity) tuples, sorted by value, that fdrender.scene.parse turns into TFPoints;
opacity is per voxel unit of path length (docs/design.md §1), as everywhere in fdrender.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

Point = tuple[float, tuple[float, float, float], float]

_BONE = (0.96, 0.92, 0.84)
_SKIN = (0.93, 0.70, 0.57)
_FLESH = (0.78, 0.33, 0.26)

# CT presets in HU: air is -1000, fat about -100, water 0, soft tissue from 20 to 80, bone from 300 to 3000.
# Each is zero outside its ramp, so what it does not name stays invisible.
CT_PRESETS: dict[str, tuple[Point, ...]] = {
    "ct-bone": (
        (150.0, _BONE, 0.0), (300.0, _BONE, 0.35), (600.0, (1.0, 0.97, 0.92), 0.85), (3000.0, (1.0, 1.0, 1.0), 0.9),
    ),
    "ct-skin": (  # the air-skin boundary: half way from air to soft tissue
        (-700.0, _SKIN, 0.0), (-450.0, _SKIN, 0.6), (-200.0, _SKIN, 0.9), (3000.0, _SKIN, 0.9),
    ),
    "ct-soft-tissue": (  # muscle and organs faint and red, bone white and nearly opaque
        (-200.0, _FLESH, 0.0), (20.0, _FLESH, 0.03), (100.0, (0.9, 0.5, 0.4), 0.06), (250.0, _BONE, 0.0),
        (400.0, _BONE, 0.6), (3000.0, (1.0, 1.0, 1.0), 0.8),
    ),
    "ct-lung": (  # lung parenchyma (-900..-500) faint blue; airways and outside air invisible
        (-950.0, (0.4, 0.6, 0.9), 0.0), (-800.0, (0.5, 0.7, 1.0), 0.05), (-500.0, (0.8, 0.85, 1.0), 0.1),
        (-300.0, (0.8, 0.85, 1.0), 0.0),
    ),
}
# MRI has no absolute units: these are on [0, 1], which transfer_function.range maps onto the data's values
MRI_PRESETS: dict[str, tuple[Point, ...]] = {
    "mri-head": (  # T1: the scalp and face as a skin-coloured surface
        (0.10, _SKIN, 0.0), (0.22, _SKIN, 0.5), (0.40, _SKIN, 0.9), (1.0, _SKIN, 0.9),
    ),
    "mri-brain": (  # T1 with the scalp removed: grey matter dim, white matter bright
        (0.15, (0.6, 0.45, 0.4), 0.0), (0.35, (0.75, 0.6, 0.55), 0.08), (0.6, (0.95, 0.9, 0.85), 0.5),
        (1.0, (1.0, 1.0, 1.0), 0.8),
    ),
}
PRESETS = (*CT_PRESETS, *MRI_PRESETS)


def preset_points(name: str, value_range: tuple[float, float] | None = None) -> tuple[Point, ...]:
    """The preset's points; an MRI preset's [0, 1] mapped onto `value_range` = (lo, hi).

    Raises KeyError for an unknown name and ValueError when an MRI preset has no range or a CT preset
    has one (CT values are Hounsfield units already).
    """
    if name in CT_PRESETS:
        if value_range is not None:
            raise ValueError("CT presets are in Hounsfield units")
        return CT_PRESETS[name]
    points = MRI_PRESETS[name]
    if value_range is None:
        raise ValueError("MRI presets are on [0, 1] of the data's range")
    lo, hi = value_range
    return tuple((lo + v * (hi - lo), color, opacity) for v, color, opacity in points)


def paraview_points(path: Path) -> tuple[Point, ...]:
    """The colour map and opacity of ParaView's JSON export ("Save preset", "Export").

    The file holds a list of presets (the first is used) or one object, with "RGBPoints"
    [x, r, g, b, ...] and "Points" [x, opacity, midpoint, sharpness, ...]; midpoint and sharpness are
    not modelled (the opacity is linear between the points, as at ParaView's defaults 0.5 and 0).
    Colours are interpolated linearly in RGB at the opacity points' values and vice versa.

    Raises ValueError (with what is wrong and what is expected) for anything else.
    """
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"cannot be read ({getattr(err, 'strerror', None) or err})") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"not JSON ({err.msg} at line {err.lineno})") from None
    if isinstance(data, list):
        if not data or not isinstance(data[0], dict):
            raise ValueError("no preset in the list; expected [{\"RGBPoints\": [...], \"Points\": [...]}]")
        data = data[0]
    if not isinstance(data, dict) or "RGBPoints" not in data:
        raise ValueError("no \"RGBPoints\"; expected ParaView's colour-map JSON export")
    colors = _groups(data["RGBPoints"], 4, "RGBPoints", "[x, r, g, b, ...]")
    if "Points" not in data:
        raise ValueError("no opacity (\"Points\"); expected an export with the opacity function "
                         "(ParaView: Save the preset with opacities)")
    opacities = _groups(data["Points"], 4, "Points", "[x, opacity, midpoint, sharpness, ...]")
    values = sorted({g[0] for g in colors} | {g[0] for g in opacities})
    out = []
    for v in values:
        rgb = tuple(min(max(_interp(v, [g[0] for g in colors], [g[c] for g in colors]), 0.0), 1.0) for c in (1, 2, 3))
        opacity = min(max(_interp(v, [g[0] for g in opacities], [g[1] for g in opacities]), 0.0), 1.0)
        out.append((v, rgb, opacity))
    return tuple(out)


def _groups(flat, size: int, key: str, rule: str) -> list[tuple[float, ...]]:
    if not isinstance(flat, list) or not flat or len(flat) % size:
        raise ValueError(f"\"{key}\" is not a list of groups of {size} numbers; expected {rule}")
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in flat):
        raise ValueError(f"\"{key}\" holds something other than finite numbers; expected {rule}")
    groups = [tuple(float(v) for v in flat[i:i + size]) for i in range(0, len(flat), size)]
    for a, b in zip(groups, groups[1:], strict=False):
        if not b[0] >= a[0]:
            raise ValueError(f"\"{key}\" is not sorted by x (got {b[0]:g} after {a[0]:g}); expected {rule}")
    return groups


def _interp(v: float, xs: list[float], ys: list[float]) -> float:
    """Piecewise-linear through (xs, ys), constant beyond the ends (ParaView clamps the same way)."""
    if v <= xs[0]:
        return ys[0]
    for x0, x1, y0, y1 in zip(xs, xs[1:], ys, ys[1:], strict=False):
        if v <= x1:
            return y1 if x1 == x0 else y0 + (y1 - y0) * (v - x0) / (x1 - x0)
    return ys[-1]
