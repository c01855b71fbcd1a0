"""What every format reader shares: the Header it returns, the Format record it registers, the registry, and the checks.

A reader module builds one `Format` and calls `register` at import; `fdrender.io.formats` imports the
built-in ones, so the registry is full once the package is. Nothing here imports a third-party library
but numpy: each reader imports its own (pynrrd, nibabel, pydicom, tifffile) inside its functions.
"""

from __future__ import annotations

import math
import os
import struct
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from fdrender.errors import VolumeError


@dataclass(frozen=True)
class Header:
    """What a volume file says about its voxels, read without them.

    shape : (nz, ny, nx), or (n, nz, ny, nx) for 4-D data (time points or channels; `volume.index`
        picks one).
    dtype : the voxels' type as stored (before any rescaling).
    spacing : (x, y, z) voxel size from the header; None where the format stores none.
    orientation : what was done to the file's axes, in words (for `fdrender info`).
    rescaled : the reader applies a slope and intercept (DICOM, NIfTI): the values are float32 then.
    """

    format: str
    shape: tuple[int, ...]
    dtype: np.dtype
    spacing: tuple[float, float, float] | None = None
    orientation: str = "as stored (x fastest)"
    rescaled: bool = False


class Probe:
    """What a content test looks at: the path, the file's first bytes, and the first bytes inside gzip."""

    SIZE = 512

    def __init__(self, path) -> None:
        self.path = Path(path)
        self.is_dir = self.path.is_dir()
        if self.is_dir:
            self.head = b""
        else:
            with open(self.path, "rb") as fp:  # OSError goes to the caller, which says the file cannot be read
                self.head = fp.read(self.SIZE)

    @cached_property
    def gunzipped(self) -> bytes | None:
        """The first bytes of the gzip stream's content; None when the file is not gzip or that cannot be read."""
        if self.head[:2] != b"\x1f\x8b":
            return None
        import gzip
        import zlib

        try:
            with gzip.open(self.path, "rb") as fp:
                return fp.read(self.SIZE)
        except (OSError, EOFError, zlib.error):
            return None


@dataclass(frozen=True)
class Notes:
    """What docs/formats.md's table says of a format, a few words each; "" where there is nothing to say."""

    signature: str  # the content test (empty when the format has none)
    layout: str  # where the shape and the voxel type come from
    spacing: str
    stacks: str  # what a 4th axis can hold (volume.index picks one volume)
    compression: str
    data_files: str  # the files beside the header that hold the voxels (empty when the format has none)
    library: str  # the third-party package the reader imports


@dataclass(frozen=True)
class Format:
    """One volume format: its name and suffixes, how to recognise it, and its two readers.

    name : in Header.format and in messages ("the contents are NRRD, ...").
    description : one line for docs/formats.md.
    suffixes : lower case, with the dot; the longest one a file name ends with picks the format.
    header : path -> Header, reading no voxel and refusing what cannot work (a header that claims more
        bytes than the file holds, an unknown type).
    read : (path, header, index) -> the voxels as (nz, ny, nx), or the 3-D volume `index` picks out of
        4-D data.
    magic : Probe -> where the format's signature sits (0 for the file's first byte), None when absent.
        Where two formats' signatures are found the earlier one wins: a container's beats bytes that
        happen to sit in its payload.
    detached : path -> the other files the header's voxels are in (read from the header, not checked);
        the spectrum cache digests them with the header.
    notes : what docs/formats.md says of it.
    """

    name: str
    description: str
    suffixes: tuple[str, ...]
    header: Callable[[Path], Header]
    read: Callable[[Path, Header, int | None], np.ndarray]
    notes: Notes
    magic: Callable[[Probe], int | None] | None = None
    detached: Callable[[Path], list[Path]] | None = None


# --- the registry --------------------------------------------------------------------------------

FORMATS: dict[str, Format] = {}  # by name, in the order registered: the order of messages and of the docs


def register(fmt: Format) -> Format:
    """Add `fmt` to the registry; a name or a suffix that another format has is refused (ValueError)."""
    if fmt.name in FORMATS:
        raise ValueError(f"volume format {fmt.name!r} is registered already")
    if not fmt.suffixes and fmt.magic is None:
        raise ValueError(f"volume format {fmt.name!r}: neither a suffix nor a content test would ever pick it")
    for suffix in fmt.suffixes:
        if not suffix.startswith(".") or suffix != suffix.lower():
            raise ValueError(f"volume format {fmt.name!r}: suffix {suffix!r} is not a lower-case '.ext'")
        owner = next((f.name for f in FORMATS.values() if suffix in f.suffixes), None)
        if owner is not None:
            raise ValueError(f"volume format {fmt.name!r}: suffix {suffix!r} belongs to {owner!r}")
    FORMATS[fmt.name] = fmt
    return fmt


def unregister(name: str) -> Format:
    """Take the format called `name` out of the registry (KeyError when there is none) and return it."""
    return FORMATS.pop(name)


def registered() -> tuple[Format, ...]:
    return tuple(FORMATS.values())


def suffixes() -> tuple[str, ...]:
    """Every registered suffix, format by format in the order registered."""
    return tuple(s for fmt in FORMATS.values() for s in fmt.suffixes)


def of_suffix(path) -> Format | None:
    """The format the file name's longest registered suffix names (any case), None when none does."""
    name = Path(path).name.lower()
    for suffix in sorted(suffixes(), key=len, reverse=True):
        if name.endswith(suffix):
            return next(fmt for fmt in FORMATS.values() if suffix in fmt.suffixes)
    return None


def sniff(path) -> str | None:
    """The name of the format the file's bytes (or a folder's files) show, None when none does (raw data,
    numpy files, unknown). The signature nearest the file's start wins; ties go to the one registered first.

    Raises OSError when the file cannot be read.
    """
    probe = Probe(path)
    best, at = None, math.inf
    for fmt in FORMATS.values():
        if fmt.magic is None:
            continue
        offset = fmt.magic(probe)
        if offset is not None and offset < at:
            best, at = fmt.name, offset
    return best


def detached_files(path) -> list[Path]:
    """The files beside a header that hold its voxels (a .nhdr's data file, a .mhd's ElementDataFile)."""
    fmt = of_suffix(path)
    if fmt is None or fmt.detached is None:
        return []
    try:
        return fmt.detached(Path(path))
    except Exception:  # a header that cannot be read: load_volume says why; the key has the header's bytes
        return []


# --- checks the readers share --------------------------------------------------------------------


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

