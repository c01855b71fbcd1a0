"""Volume formats with a header, one module each, and the registry that picks one by suffix or by content.

Each module here (nifti, nrrd, metaimage, tiff, inv3, den, dicom) registers a `Format`: its name,
suffixes, content test, a `header(path) -> Header` that reads no voxel and a `read(path, header,
index)` that returns the voxels as (nz, ny, nx). A new format is one module here that registers
itself: importing this package imports every module in it, so the registry is full. Each third-party
library (pynrrd, nibabel, pydicom, tifffile) is imported only inside its reader's functions, so
`import fdrender` and the formats a scene does not use pay nothing for it. numpy files and raw data
(.npy, .npz, .raw) are `fdrender.io.volume`'s own: their readers need the scene's keys (volume.array,
volume.shape, volume.dtype).

Axes: every reader returns arrays indexed a[z, y, x] (x fastest) and spacing (x, y, z), docs/design.md §1.
NIfTI is turned to the closest RAS+ axes (x increasing to the patient's right, y to anterior, z to
superior), so heads come out upright; the other formats keep their stored axes
and take only the spacing from their direction vectors (direction cosines and flips are not applied).

`python -m fdrender.io.formats` prints docs/formats.md's list and table of them.
"""

from __future__ import annotations

import importlib
import math
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

# volume.allow_external_data and volume.skip_unreadable, set by fdrender.io.volume around the readers
from fdrender.io.formats._checks import external_data, skipping_unreadable  # noqa: F401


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
    position : where messages and the docs list it (the order of suffixes in "expected one of ...").
    header : path -> Header, reading no voxel and refusing what cannot work (a header that claims more
        bytes than the file holds, an unknown type).
    read : (path, header, index) -> the voxels as (nz, ny, nx), or the 3-D volume `index` picks out of
        4-D data.
    magic : Probe -> where the format's signature sits (0 for the file's first byte), None when absent.
        Where two formats' signatures are found the earlier one wins (a container's beats bytes that
        happen to sit in its payload); at the same offset, the one listed first.
    detached : path -> the other files the header's voxels are in (read from the header, not checked);
        the spectrum cache digests them with the header.
    notes : what docs/formats.md says of it.
    """

    name: str
    description: str
    suffixes: tuple[str, ...]
    position: float
    header: Callable[[Path], Header]
    read: Callable[[Path, Header, int | None], np.ndarray]
    notes: Notes
    magic: Callable[[Probe], int | None] | None = None
    detached: Callable[[Path], list[Path]] | None = None


# --- the registry --------------------------------------------------------------------------------

FORMATS: dict[str, Format] = {}  # by name; registered() gives them in order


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
    """Every registered format, in the order messages and the docs list them (by position)."""
    return tuple(sorted(FORMATS.values(), key=lambda fmt: (fmt.position, fmt.name)))


def suffixes() -> tuple[str, ...]:
    """Every registered suffix, format by format in the order of registered()."""
    return tuple(s for fmt in registered() for s in fmt.suffixes)


def of_suffix(path) -> Format | None:
    """The format the file name's longest registered suffix names (any case), None when none does."""
    name = Path(path).name.lower()
    for suffix in sorted(suffixes(), key=len, reverse=True):
        if name.endswith(suffix):
            return next(fmt for fmt in FORMATS.values() if suffix in fmt.suffixes)
    return None


def sniff(path) -> str | None:
    """The name of the format the file's bytes (or a folder's files) show, None when none does (raw data,
    numpy files, unknown). The signature nearest the file's start wins; ties go to the one listed first.

    Raises OSError when the file cannot be read.
    """
    probe = Probe(path)
    best, at = None, math.inf
    for fmt in registered():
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


_COLUMNS = (
    ("Format", None), ("Suffixes", None), ("Recognised by", "signature"), ("Shape and type", "layout"),
    ("Spacing", "spacing"), ("4-D (`volume.index`)", "stacks"), ("Compression", "compression"),
    ("Data files", "data_files"), ("Library", "library"),
)


def table() -> str:
    """The registered formats in Markdown, a line each and a table of what their headers give (docs/formats.md
    holds it between two markers; a test keeps the two equal)."""
    def cell(text: str) -> str:
        return text.replace("|", "\\|") if text else "—"

    lines = [f"- **{fmt.name}** ({', '.join(f'`{s}`' for s in fmt.suffixes)}): {fmt.description}"
             for fmt in registered()]
    lines += ["", "| " + " | ".join(title for title, _ in _COLUMNS) + " |", "|" + "---|" * len(_COLUMNS)]
    for fmt in registered():
        row = [fmt.name, ", ".join(f"`{s}`" for s in fmt.suffixes)]
        row += [getattr(fmt.notes, field) for _, field in _COLUMNS[2:]]
        lines.append("| " + " | ".join(cell(c) for c in row) + " |")
    return "\n".join(lines) + "\n"


# every public module of this package registers its format
for _module in pkgutil.iter_modules(__path__):
    if not _module.name.startswith("_"):
        importlib.import_module(f"{__name__}.{_module.name}")
