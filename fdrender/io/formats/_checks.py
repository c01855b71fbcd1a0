"""The checks format readers share: the project's message for a bad file, spacing, and truncation before allocating."""

from __future__ import annotations

import math
import os
import struct

from fdrender.errors import VolumeError


def _fail(path, what: str, got, expected: str) -> VolumeError:
    got = " ".join(str(got).split())  # a library's multi-line message on one line
    return VolumeError(f"{path}: {what} (got {got}; expected {expected})")


def _spatial_spacing(values, path, where: str) -> tuple[float, float, float] | None:
    spacing = tuple(float(v) for v in values)
    if not all(math.isfinite(s) and s > 0 for s in spacing):
        raise _fail(path, f"invalid voxel spacing in the {where}", list(spacing), "positive finite numbers")
    return spacing


def _check_stored(path, stored: int, needed: int, what: str) -> None:
    """A header that claims more voxel bytes than the file holds is refused before anything is allocated."""
    if stored < needed:
        raise _fail(path, f"truncated {what}: the header claims more voxels than the file holds",
                    f"{stored} bytes of voxel data", f"{needed} bytes")


def _gzip_size(path) -> int | None:
    """The uncompressed size a gzip file's trailer records (mod 2^32), None when not gzip."""
    with open(path, "rb") as fp:
        if fp.read(2) != b"\x1f\x8b":
            return None
        fp.seek(-4, os.SEEK_END)
        return struct.unpack("<I", fp.read(4))[0]


def _check_gzip(path, needed: int, what: str, offset: int = 0) -> None:
    size = _gzip_size(path)
    if size is not None and needed + offset < 2**32:  # beyond 4 GiB the trailer wraps; the reader checks
        _check_stored(path, size - offset, needed, what)

