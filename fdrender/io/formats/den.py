"""VolPack density files (.den): a 62-byte header of shorts, then uint8 voxels, x fastest."""

from __future__ import annotations

import math
import os
import struct

import numpy as np

from fdrender.io.formats import Format, Header, Notes, register
from fdrender.io.formats._checks import _check_stored, _fail

_HEADER = 62


def header(path) -> Header:
    with open(path, "rb") as fp:
        head = fp.read(_HEADER)
    if len(head) < _HEADER:
        raise _fail(path, "truncated .den header", f"{len(head)} bytes", f"{_HEADER}")
    version = struct.unpack("<h", head[:2])[0]
    if version not in (1, 0x0100):
        raise _fail(path, "not a VolPack .den file", f"map_version {head[:2]!r}", "1 in either byte order")
    order = "<" if version == 1 else ">"
    values = struct.unpack(order + "h" + "h" * 27 + "h" + "i", head)
    map_len = values[25:28]  # after version, orig_min/max/len, extr_min/max/len, map_min/max
    length = values[29]
    if length != math.prod(map_len) or min(map_len) < 1:
        raise _fail(path, "inconsistent .den header", f"map_len {list(map_len)} and map_length {length}",
                    "map_length = the product of map_len")
    _check_stored(path, os.path.getsize(path) - _HEADER, length, ".den file")
    nx, ny, nz = map_len
    return Header("VolPack .den", (nz, ny, nx), np.dtype("u1"), None, "x fastest, as VolPack stores it")


def read(path, header: Header, index: int | None) -> np.ndarray:
    with open(path, "rb") as fp:
        fp.seek(_HEADER)
        data = np.fromfile(fp, dtype=np.uint8, count=math.prod(header.shape))
    return data.reshape(header.shape)


FORMAT = register(Format(
    "VolPack .den", "VolPack density files (Lacroute's shear-warp library): uint8 voxels after a short header",
    (".den",), 60, header, read,
    Notes(signature="",
          layout="map_len (x, y, z), map_version's byte order; uint8",
          spacing="none: set `volume.spacing`",
          stacks="",
          compression="",
          data_files="",
          library=""),
    magic=None))
