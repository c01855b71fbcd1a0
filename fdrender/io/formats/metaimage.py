"""MetaImage (ITK's .mha with its voxels, .mhd naming a data file), read here without a library; axes as stored."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np

from fdrender.io.formats import Format, Header, Notes, Probe, register
from fdrender.io.formats._checks import (
    _check_not_far_larger,
    _check_stored,
    _data_file,
    _fail,
    _inflate,
    _spatial_spacing,
)

_TYPES = {
    "MET_UCHAR": "u1", "MET_CHAR": "i1", "MET_USHORT": "u2", "MET_SHORT": "i2", "MET_UINT": "u4",
    "MET_INT": "i4", "MET_ULONG_LONG": "u8", "MET_LONG_LONG": "i8", "MET_FLOAT": "f4", "MET_DOUBLE": "f8",
}
_HEADER_LIMIT = 1 << 16


def _fields(path) -> tuple[dict[str, str], int]:
    """The header's key = value pairs and the offset of the byte after its last line (ElementDataFile)."""
    fields: dict[str, str] = {}
    with open(path, "rb") as fp:
        head = fp.read(_HEADER_LIMIT)
    offset = 0
    for raw in head.splitlines(keepends=True):
        offset += len(raw)
        line = raw.decode("latin-1").strip()
        if not line:
            continue
        key, sep, value = line.partition("=")
        if not sep:
            raise _fail(path, "not a MetaImage header line", repr(line[:40]), "'Key = Value' lines")
        fields[key.strip()] = value.strip()
        if key.strip() == "ElementDataFile":
            return fields, offset
    raise _fail(path, "MetaImage header without ElementDataFile", f"keys {', '.join(fields) or 'none'}",
                "a header ending with ElementDataFile = LOCAL or a file name")


def _ints(path, fields, key: str, n: int | None = None) -> list[int]:
    try:
        values = [int(v) for v in fields[key].split()]
    except (KeyError, ValueError):
        raise _fail(path, f"MetaImage header: {key} missing or not integers", fields.get(key, "none"),
                    "integers") from None
    if n is not None and len(values) != n:
        raise _fail(path, f"MetaImage header: {key} has the wrong length", fields[key], f"{n} values")
    return values


def header(path) -> Header:
    fields, offset = _fields(path)
    ndims = _ints(path, fields, "NDims", 1)[0]
    sizes = _ints(path, fields, "DimSize", ndims)
    channels = int(fields.get("ElementNumberOfChannels", "1"))
    if ndims != 3 and not (ndims == 4):
        raise _fail(path, "not a 3-D MetaImage", f"NDims = {ndims}", "NDims = 3 (or 4 with volume.index)")
    element = fields.get("ElementType", "")
    if element not in _TYPES:
        raise _fail(path, "unsupported MetaImage ElementType", element or "none", "one of " + ", ".join(_TYPES))
    msb = (fields.get("ElementByteOrderMSB") or fields.get("BinaryDataByteOrderMSB") or "False").lower() == "true"
    dtype = np.dtype(_TYPES[element]).newbyteorder(">" if msb else "<")
    spacing_text = fields.get("ElementSpacing") or fields.get("ElementSize")
    spacing = None
    if spacing_text is not None:
        try:
            spacing = [float(v) for v in spacing_text.split()][:3]
        except ValueError:
            raise _fail(path, "MetaImage header: ElementSpacing is not numbers", spacing_text, "numbers") from None
    count = math.prod(sizes) * channels
    needed = count * dtype.itemsize
    source = fields["ElementDataFile"]
    if source.upper().startswith("LIST") or "%" in source:
        raise _fail(path, "MetaImage data in several files is not supported", source, "LOCAL or one file name")
    if source.upper() != "LOCAL":
        target = _data_file(path, source, "the MetaImage ElementDataFile")
        if not target.is_file():
            raise _fail(path, "the MetaImage data file is missing", str(target), "an existing file")
        stored = os.path.getsize(target)
    else:
        stored = os.path.getsize(path) - offset
    compressed = fields.get("CompressedData", "False").lower() == "true"
    header_size = _header_size(path, fields)
    if not compressed:
        if header_size == -1:  # the data is the file's tail
            header_size = max(stored - needed, 0)
        _check_stored(path, stored - header_size, needed, "MetaImage data")
    _check_not_far_larger(path, stored - max(header_size, 0), needed, "the MetaImage data")
    shape = tuple(reversed(sizes))
    if channels > 1 and ndims == 3:
        shape = (channels, *shape)
    elif ndims == 4:
        shape = (sizes[3], sizes[2], sizes[1], sizes[0])
    if spacing is not None and len(spacing) == 3:
        spacing = _spatial_spacing(spacing, path, "MetaImage header")
    else:
        spacing = None
    return Header("MetaImage", shape, dtype, spacing, "x fastest; TransformMatrix not applied (axes as stored)")


def _header_size(path, fields) -> int:
    try:
        size = int(fields.get("HeaderSize", "0"))
    except ValueError:
        raise _fail(path, "MetaImage header: HeaderSize is not an integer", fields["HeaderSize"],
                    "an integer >= -1") from None
    if size < -1:
        raise _fail(path, "MetaImage header: HeaderSize out of range", size, "an integer >= -1")
    return size


def read(path, header: Header, index: int | None) -> np.ndarray:
    fields, offset = _fields(path)
    source = fields["ElementDataFile"]
    data_path = Path(path) if source.upper() == "LOCAL" else _data_file(path, source, "the MetaImage ElementDataFile")
    count = math.prod(header.shape)
    needed = count * header.dtype.itemsize
    header_size = _header_size(path, fields)
    # only what the header claims is read (or inflated): never the whole file
    with open(data_path, "rb") as fp:
        if source.upper() == "LOCAL":
            fp.seek(offset)
        if fields.get("CompressedData", "False").lower() == "true":
            blob = _inflate(path, fp, "zlib", needed, "MetaImage data")
            _check_stored(path, len(blob), needed, "MetaImage data")
        else:
            if header_size == -1:  # the data is the file's tail
                fp.seek(-needed, os.SEEK_END)
            else:
                fp.seek(header_size, os.SEEK_CUR)
            blob = fp.read(needed)
    data = np.frombuffer(blob, dtype=header.dtype, count=count)
    channels = int(fields.get("ElementNumberOfChannels", "1"))
    if channels > 1 and len(header.shape) == 4:  # channels interleaved, fastest of all
        data = np.moveaxis(data.reshape(*header.shape[1:], channels), -1, 0)
    else:
        data = data.reshape(header.shape)
    return data if index is None else data[index]


_FIRST_KEYS = re.compile(rb"^\s*(ObjectType|NDims|Comment|ObjectSubType|TransformType)\s*=")


def magic(probe: Probe) -> int | None:
    return 0 if _FIRST_KEYS.match(probe.head) else None


def detached(path: Path) -> list[Path]:
    source = _fields(path)[0]["ElementDataFile"]
    return [] if source.upper() == "LOCAL" else [_data_file(path, source, "the MetaImage ElementDataFile")]


FORMAT = register(Format(
    "MetaImage", "ITK MetaImage: a text header, voxels after it (.mha) or in the file it names (.mhd)",
    (".mhd", ".mha"), 30, header, read,
    Notes(signature="a first key of ObjectType, NDims, Comment, ObjectSubType or TransformType",
          layout="NDims, DimSize, ElementType, ElementByteOrderMSB, ElementNumberOfChannels; axes as stored",
          spacing="ElementSpacing, else ElementSize",
          stacks="NDims = 4, or ElementNumberOfChannels > 1",
          compression="CompressedData (zlib)",
          data_files="ElementDataFile (one file, in the header's folder or below it; not LIST or a pattern)",
          library=""),
    magic=magic, detached=detached))
