"""NIfTI-1 (.nii, .nii.gz) through nibabel, turned to the closest RAS+ axes so heads come out upright.

x increases to the patient's right, y to anterior, z to superior; the arrays are a[z, y, x] and the
spacing (x, y, z), docs/design.md §1.
"""

from __future__ import annotations

import math
import os

import numpy as np

from fdrender.io.formats import Format, Header, Notes, Probe, register
from fdrender.io.formats._checks import _check_gzip, _check_stored, _fail, _spatial_spacing


def _image(path):
    import nibabel

    try:
        return nibabel, nibabel.load(str(path))
    except Exception as err:  # nibabel raises ImageFileError, ValueError, EOFError, gzip errors ...
        raise _fail(path, "not a readable NIfTI file", err, "a .nii or .nii.gz file nibabel can read") from err


def header(path) -> Header:
    nibabel, image = _image(path)
    shape = tuple(int(n) for n in image.shape)
    while len(shape) > 3 and shape[-1] == 1:  # a 4th axis of length 1 is a 3-D volume
        shape = shape[:-1]
    if len(shape) not in (3, 4):
        raise _fail(path, "not a 3-D volume", f"shape {shape}", "3-D data, or 4-D with volume.index")
    dtype = np.dtype(image.get_data_dtype())
    needed = math.prod(shape) * dtype.itemsize
    offset = int(getattr(image.dataobj, "offset", 0))  # where the voxels start (the header's may read 0)
    if str(path).lower().endswith(".gz"):
        _check_gzip(path, needed, "NIfTI file", offset)
    else:
        _check_stored(path, os.path.getsize(path) - offset, needed, "NIfTI file")
    ornt = nibabel.orientations.io_orientation(image.affine)
    spatial = [0, 0, 0]
    zooms = [0.0, 0.0, 0.0]
    for axis, (target, _) in enumerate(ornt[:3]):
        spatial[int(target)] = shape[axis]
        zooms[int(target)] = float(image.header.get_zooms()[axis])
    # nibabel moves scl_slope/scl_inter from the header to the proxy when it loads a file
    slope, inter = float(getattr(image.dataobj, "slope", 1.0)), float(getattr(image.dataobj, "inter", 0.0))
    codes = "".join(nibabel.orientations.aff2axcodes(image.affine))
    out = (*(() if len(shape) == 3 else (shape[3],)), spatial[2], spatial[1], spatial[0])
    return Header("NIfTI", out, dtype, _spatial_spacing(zooms, path, "NIfTI header"),
                  f"stored {codes}, turned to RAS+ (x to the right, y to anterior, z up)",
                  rescaled=(slope, inter) != (1.0, 0.0))


def read(path, header: Header, index: int | None) -> np.ndarray:
    nibabel, image = _image(path)
    proxy = image.dataobj
    try:
        data = np.asanyarray(proxy[..., index] if index is not None else proxy)
    except Exception as err:
        raise _fail(path, "damaged NIfTI data", err, "a complete file") from err
    data = data.reshape(data.shape[:3])
    if header.rescaled:  # nibabel scales in float64; fdrender renders anything but float64 files in float32
        data = data.astype(np.float32)
    data = nibabel.orientations.apply_orientation(data, nibabel.orientations.io_orientation(image.affine))
    return data.transpose(2, 1, 0)


def magic(probe: Probe) -> int | None:
    head = probe.head
    if len(head) >= 348 and head[344:348] in (b"n+1\x00", b"ni1\x00"):
        return 344
    inner = probe.gunzipped  # .nii.gz: a single file (n+1), never a .hdr/.img pair (ni1)
    if inner is not None and len(inner) >= 348 and inner[344:348] == b"n+1\x00":
        return 0  # the gzip signature is the file's first bytes
    return None


FORMAT = register(Format(
    "NIfTI", "NIfTI-1 images (neuroimaging), one file, optionally gzip-compressed", (".nii", ".nii.gz"),
    10, header, read,
    Notes(signature="`n+1` or `ni1` at byte 344 (`n+1` inside gzip)",
          layout="dim, datatype; turned to RAS+ by the affine; scl_slope, scl_inter applied (float32)",
          spacing="pixdim, along the turned axes",
          stacks="dim[4] (time points)",
          compression="gzip (.nii.gz)",
          data_files="",
          library="nibabel"),
    magic=magic))
