"""``--set dotted.key=VALUE`` overrides of a scene file's keys, applied to its TOML data before validation."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

from fdrender.scene.checks import _Report

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib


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
    except (tomllib.TOMLDecodeError, RecursionError):  # nested too deeply for the parser: a string too
        value = text
    return parts, value


def apply_overrides(data: dict, overrides: Sequence[str], report: _Report) -> set[str]:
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
