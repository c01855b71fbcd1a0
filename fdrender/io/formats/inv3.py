"""InVesalius 3 projects (.inv3): a gzip tar holding main.plist and the raw matrix.dat it describes."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from fdrender.io.formats import Format, Header, Notes, Probe, register
from fdrender.io.formats._checks import _check_not_far_larger, _check_stored, _fail, _spatial_spacing

if TYPE_CHECKING:
    import tarfile

def _members(path):
    import tarfile

    try:
        archive = tarfile.open(str(path), "r:gz")
    except (tarfile.TarError, OSError, EOFError) as err:
        raise _fail(path, "not a readable InVesalius project", err, "a gzip tar archive (.inv3)") from err
    return archive


def _plist(path, archive) -> tuple[dict, dict[str, tarfile.TarInfo]]:
    import plistlib
    import tarfile
    import zlib

    try:
        members = {Path(m.name).name: m for m in archive.getmembers() if m.isfile()}
    except (tarfile.TarError, OSError, EOFError, zlib.error) as err:
        raise _fail(path, "damaged InVesalius project", err, "a complete archive") from err
    if "main.plist" not in members:
        raise _fail(path, "no main.plist in the InVesalius project", ", ".join(sorted(members)) or "no files",
                    "main.plist and matrix.dat")
    try:
        plist = plistlib.loads(archive.extractfile(members["main.plist"]).read())
    except Exception as err:
        raise _fail(path, "unreadable main.plist", err, "an XML property list") from err
    return plist, members


def header(path) -> Header:
    with _members(path) as archive:
        plist, members = _plist(path, archive)
    matrix = plist.get("matrix", {})
    try:
        dtype = np.dtype(matrix["dtype"]).newbyteorder("<")  # numpy's memmap on x86 wrote it
        shape = tuple(int(n) for n in matrix["shape"])  # numpy's (z, y, x)
        name = matrix["filename"]
    except (KeyError, TypeError) as err:
        raise _fail(path, "main.plist lacks the matrix's dtype, shape or filename", err, "an InVesalius 3 project") from err
    if name not in members:
        raise _fail(path, f"no {name} in the InVesalius project", ", ".join(sorted(members)), name)
    _check_stored(path, members[name].size, math.prod(shape) * dtype.itemsize, f"{name}")
    _check_not_far_larger(path, members[name].size, math.prod(shape) * dtype.itemsize, f"the project's {name}")
    return Header("InVesalius", shape, dtype, _spatial_spacing(plist.get("spacing", (1, 1, 1)), path, "main.plist"),
                  "numpy (z, y, x) as InVesalius stores it", rescaled=False)


def read(path, header: Header, index: int | None) -> np.ndarray:
    with _members(path) as archive:
        plist, members = _plist(path, archive)
        # only what main.plist claims is inflated, whatever the member's size
        blob = archive.extractfile(members[plist["matrix"]["filename"]]).read(math.prod(header.shape) * header.dtype.itemsize)
    return np.frombuffer(blob, dtype=header.dtype, count=math.prod(header.shape)).reshape(header.shape)


def magic(probe: Probe) -> int | None:
    inner = probe.gunzipped  # a tar archive's ustar signature, inside gzip
    return 0 if inner is not None and len(inner) >= 262 and inner[257:262] == b"ustar" else None


FORMAT = register(Format(
    "InVesalius", "InVesalius 3 projects: a gzip tar of main.plist and the raw matrix it describes", (".inv3",),
    50, header, read,
    Notes(signature="a tar archive (`ustar` at byte 257) inside gzip",
          layout="main.plist's matrix dtype and shape (numpy's z, y, x)",
          spacing="main.plist's spacing (else 1, 1, 1)",
          stacks="",
          compression="gzip (the archive)",
          data_files="",
          library=""),
    magic=magic))
