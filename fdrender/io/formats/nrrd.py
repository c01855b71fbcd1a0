"""NRRD (.nrrd, and .nhdr headers with a detached data file) through pynrrd; axes as stored, spacing from
the space directions."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from fdrender.errors import VolumeError
from fdrender.io.formats import Format, Header, Notes, Probe, register
from fdrender.io.formats._checks import (
    _check_gzip,
    _check_not_far_larger,
    _check_stored,
    _data_file,
    _fail,
    _inflate,
    _spatial_spacing,
)

_TYPES = {
    "i1": ("signed char", "int8", "int8_t"),
    "u1": ("uchar", "unsigned char", "uint8", "uint8_t"),
    "i2": ("short", "short int", "signed short", "signed short int", "int16", "int16_t"),
    "u2": ("ushort", "unsigned short", "unsigned short int", "uint16", "uint16_t"),
    "i4": ("int", "signed int", "int32", "int32_t"),
    "u4": ("uint", "unsigned int", "uint32", "uint32_t"),
    "i8": ("longlong", "long long", "long long int", "signed long long", "signed long long int", "int64", "int64_t"),
    "u8": ("ulonglong", "unsigned long long", "unsigned long long int", "uint64", "uint64_t"),
    "f4": ("float",),
    "f8": ("double",),
}
_DTYPES = {name: code for code, names in _TYPES.items() for name in names}
_SPATIAL_KINDS = ("domain", "space", "time")
# the encodings read here, bounded by the header's claim; pynrrd reads the text ones (no larger than the file)
_COMPRESSED = {"gzip": "gzip", "gz": "gzip", "bzip2": "bzip2", "bz2": "bzip2"}


def _data_name(fields) -> str | None:
    return fields.get("data file") or fields.get("datafile")


def _skips(path, fields) -> tuple[int, int]:
    """(line skip, byte skip) as the header states them, checked."""
    line_skip = int(fields.get("line skip", fields.get("lineskip", 0)))
    byte_skip = int(fields.get("byte skip", fields.get("byteskip", 0)))
    if line_skip < 0 or byte_skip < -1:
        raise _fail(path, "NRRD line skip or byte skip out of range", f"line skip {line_skip}, byte skip {byte_skip}",
                    "line skip >= 0, byte skip >= -1")
    return line_skip, byte_skip


def _axes(fields) -> tuple[list[int], list[int]]:
    """(spatial axes, other axes) of a NRRD, fastest first: an axis without a space direction, or of a
    non-spatial kind (vector, list, RGB-color, ...), is not spatial."""
    sizes = [int(n) for n in fields["sizes"]]
    kinds = list(fields.get("kinds", ["domain"] * len(sizes)))
    directions = fields.get("space directions")
    spatial = [i for i in range(len(sizes)) if kinds[i] in _SPATIAL_KINDS
               and not (directions is not None and np.all(np.isnan(directions[i])))]
    if len(sizes) == 3:
        spatial = [0, 1, 2]
    elif len(sizes) == 4 and len(spatial) == 4:  # nothing says which: the slowest axis is the extra one
        spatial = [0, 1, 2]
    return spatial, [i for i in range(len(sizes)) if i not in spatial]


def header(path) -> Header:
    import nrrd

    try:
        with open(path, "rb") as fp:
            fields = nrrd.read_header(fp)
            data_start = fp.tell()
    except Exception as err:
        raise _fail(path, "not a readable NRRD header", err, "a NRRD file pynrrd can read") from err
    kind = str(fields.get("type", "")).strip().lower()
    if kind not in _DTYPES:
        raise _fail(path, "unsupported NRRD type", kind or "none", "an integer or float type (not block)")
    dtype = np.dtype(_DTYPES[kind])
    if dtype.itemsize > 1:
        dtype = dtype.newbyteorder(">" if fields.get("endian", "little") == "big" else "<")
    sizes = [int(n) for n in fields["sizes"]]
    spatial, extra = _axes(fields)
    if len(spatial) != 3 or len(extra) > 1:
        raise _fail(path, "not a 3-D volume", f"sizes {sizes}, kinds {fields.get('kinds')}",
                    "three spatial axes and at most one more (channels or time, picked by volume.index)")
    directions = fields.get("space directions")
    if directions is not None:
        spacing = [float(np.linalg.norm(directions[i])) for i in spatial]
    elif "spacings" in fields:
        spacing = [float(fields["spacings"][i]) for i in spatial]
    else:
        spacing = None
    shape = (*(sizes[i] for i in extra), *(sizes[i] for i in reversed(spatial)))
    needed = math.prod(sizes) * dtype.itemsize
    encoding = fields.get("encoding", "raw")
    data_file = _data_name(fields)
    _, byte_skip = _skips(path, fields)
    if data_file is not None:
        target = _data_file(path, data_file, "the NRRD data file")
        if not target.is_file():
            raise _fail(path, "the detached data file is missing", str(target), "an existing file")
        stored_path, stored = target, os.path.getsize(target)
    else:
        stored_path, stored = path, os.path.getsize(path) - data_start
    if encoding == "raw":
        _check_stored(path, stored - max(byte_skip, 0), needed, "NRRD file")
        if byte_skip != -1:
            _check_not_far_larger(path, stored - byte_skip, needed, "the NRRD data")
    elif encoding in _COMPRESSED:
        if data_file is not None and encoding in ("gzip", "gz"):
            _check_gzip(stored_path, needed, "NRRD data file")
        _check_not_far_larger(path, stored, needed + max(byte_skip, 0), "the compressed NRRD data")
    return Header("NRRD", shape, dtype, None if spacing is None else _spatial_spacing(spacing, path, "NRRD header"),
                  "x fastest; space directions not applied (axes as stored)")


def read(path, header: Header, index: int | None) -> np.ndarray:
    import nrrd

    try:
        with open(path, "rb") as fp:
            fields = nrrd.read_header(fp)
            if fields.get("encoding", "raw") in ("raw", *_COMPRESSED):
                data = _read_bounded(path, fp, fields, header)
            else:
                data = nrrd.read_data(fields, fp, str(path), index_order="C")
    except Exception as err:
        if isinstance(err, VolumeError):
            raise
        raise _fail(path, "damaged NRRD data", err, "the voxels its header announces") from err
    _, extra = _axes(fields)
    if extra:  # C order reverses the file's axes: fastest-first axis a is array axis ndim - 1 - a
        data = np.moveaxis(data, data.ndim - 1 - extra[0], 0)[index]
    return data.reshape(header.shape[-3:])


def _read_bounded(path, fp, fields, header: Header) -> np.ndarray:
    """The voxels of a raw or compressed NRRD, reading (or inflating) no more than the header claims.

    `fp` is the header file just past its header; the same skips as pynrrd: lines, then bytes (for a
    compressed encoding, bytes of the decompressed data; -1: the data is at the end).
    """
    sizes = [int(n) for n in fields["sizes"]]
    count = math.prod(sizes)
    needed = count * header.dtype.itemsize
    line_skip, byte_skip = _skips(path, fields)
    name = _data_name(fields)
    source = open(_data_file(path, name, "the NRRD data file"), "rb") if name is not None else fp
    try:
        for _ in range(line_skip):
            source.readline(2**16)
        encoding = fields.get("encoding", "raw")
        if encoding == "raw":
            if byte_skip == -1:
                source.seek(-needed, os.SEEK_END)
            else:
                source.seek(byte_skip, os.SEEK_CUR)
            blob = source.read(needed)
        else:
            limit = needed + (_TAIL_SLACK if byte_skip == -1 else byte_skip)
            blob = _inflate(path, source, _COMPRESSED[encoding], limit, "NRRD data")
            blob = blob[len(blob) - needed:] if byte_skip == -1 else blob[byte_skip:]
    finally:
        if source is not fp:
            source.close()
    _check_stored(path, len(blob), needed, "NRRD data")
    return np.frombuffer(blob, dtype=header.dtype, count=count).reshape(sizes[::-1])


# compressed data with byte skip -1 is the stream's tail: this much may come before it
_TAIL_SLACK = 2**20


def magic(probe: Probe) -> int | None:
    return 0 if probe.head.startswith(b"NRRD000") else None


def detached(path: Path) -> list[Path]:
    import nrrd

    with open(path, "rb") as fp:
        fields = nrrd.read_header(fp)
    name = _data_name(fields)
    return [] if name is None else [_data_file(path, name, "the NRRD data file")]


FORMAT = register(Format(
    "NRRD", "Nearly Raw Raster Data (Teem, 3D Slicer, ITK): a text header, attached or detached data",
    (".nrrd", ".nhdr"), 20, header, read,
    Notes(signature="`NRRD000` at byte 0",
          layout="sizes, type, endian, kinds; axes as stored (x fastest)",
          spacing="lengths of the space directions, else spacings",
          stacks="one non-spatial axis (kind vector, list, RGB-color, ..., or the slowest of four)",
          compression="raw, gzip, bzip2 (inflated up to the claimed size); ascii, hex through pynrrd",
          data_files="`data file` (one file, in the header's folder or below it)",
          library="pynrrd"),
    magic=magic, detached=detached))
