"""Readers of volume formats with a header (NRRD, NIfTI, DICOM, MetaImage, TIFF, InVesalius, VolPack).

Each format has a `*_header(path) -> Header` that reads no voxel and refuses what cannot work (a header
that claims more bytes than the file holds, an unknown type), and a `*_read(path, header, index)` that
returns the voxels as (nz, ny, nx), or the one 3-D volume `index` picks out of 4-D data. Each
third-party library (pynrrd, nibabel, pydicom, tifffile) is imported only inside its own reader, so
`import fdrender` and the formats a scene does not use pay nothing for it.

Axes: every reader returns arrays indexed a[z, y, x] (x fastest) and spacing (x, y, z), docs/design.md §1.
NIfTI is turned to the closest RAS+ axes (x increasing to the patient's right, y to anterior, z to
superior), so heads come out upright; the other formats keep their stored axes
and take only the spacing from their direction vectors (direction cosines and flips are not applied).
"""

from __future__ import annotations

import gzip
import math
import os
import plistlib
import re
import struct
import tarfile
import zlib
from dataclasses import dataclass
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


# --- NIfTI (nibabel) -----------------------------------------------------------------------------


def _nifti_image(path):
    import nibabel

    try:
        return nibabel, nibabel.load(str(path))
    except Exception as err:  # nibabel raises ImageFileError, ValueError, EOFError, gzip errors ...
        raise _fail(path, "not a readable NIfTI file", err, "a .nii or .nii.gz file nibabel can read") from err


def nifti_header(path) -> Header:
    nibabel, image = _nifti_image(path)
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


def nifti_read(path, header: Header, index: int | None) -> np.ndarray:
    nibabel, image = _nifti_image(path)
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


# --- NRRD (pynrrd) -------------------------------------------------------------------------------

_NRRD_TYPES = {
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
_NRRD_DTYPES = {name: code for code, names in _NRRD_TYPES.items() for name in names}
_NRRD_SPATIAL_KINDS = ("domain", "space", "time")


def _nrrd_axes(fields) -> tuple[list[int], list[int]]:
    """(spatial axes, other axes) of a NRRD, fastest first: an axis without a space direction, or of a
    non-spatial kind (vector, list, RGB-color, ...), is not spatial."""
    sizes = [int(n) for n in fields["sizes"]]
    kinds = list(fields.get("kinds", ["domain"] * len(sizes)))
    directions = fields.get("space directions")
    spatial = [i for i in range(len(sizes)) if kinds[i] in _NRRD_SPATIAL_KINDS
               and not (directions is not None and np.all(np.isnan(directions[i])))]
    if len(sizes) == 3:
        spatial = [0, 1, 2]
    elif len(sizes) == 4 and len(spatial) == 4:  # nothing says which: the slowest axis is the extra one
        spatial = [0, 1, 2]
    return spatial, [i for i in range(len(sizes)) if i not in spatial]


def nrrd_header(path) -> Header:
    import nrrd

    try:
        with open(path, "rb") as fp:
            fields = nrrd.read_header(fp)
            data_start = fp.tell()
    except Exception as err:
        raise _fail(path, "not a readable NRRD header", err, "a NRRD file pynrrd can read") from err
    kind = str(fields.get("type", "")).strip().lower()
    if kind not in _NRRD_DTYPES:
        raise _fail(path, "unsupported NRRD type", kind or "none", "an integer or float type (not block)")
    dtype = np.dtype(_NRRD_DTYPES[kind])
    if dtype.itemsize > 1:
        dtype = dtype.newbyteorder(">" if fields.get("endian", "little") == "big" else "<")
    sizes = [int(n) for n in fields["sizes"]]
    spatial, extra = _nrrd_axes(fields)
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
    data_file = fields.get("data file") or fields.get("datafile")
    if data_file is not None:
        target = Path(data_file) if os.path.isabs(data_file) else Path(path).parent / data_file
        if not target.is_file():
            raise _fail(path, "the detached data file is missing", str(target), "an existing file")
        stored_path, stored = target, os.path.getsize(target) - int(fields.get("byte skip", 0))
    else:
        stored_path, stored = path, os.path.getsize(path) - data_start
    if encoding == "raw":
        _check_stored(path, stored, needed, "NRRD file")
    elif encoding in ("gzip", "gz") and data_file is not None:
        _check_gzip(stored_path, needed, "NRRD data file")
    return Header("NRRD", shape, dtype, None if spacing is None else _spatial_spacing(spacing, path, "NRRD header"),
                  "x fastest; space directions not applied (axes as stored)")


def nrrd_read(path, header: Header, index: int | None) -> np.ndarray:
    import nrrd

    try:
        data, fields = nrrd.read(str(path), index_order="C")
    except Exception as err:
        raise _fail(path, "damaged NRRD data", err, "the voxels its header announces") from err
    _, extra = _nrrd_axes(fields)
    if extra:  # C order reverses the file's axes: fastest-first axis a is array axis ndim - 1 - a
        data = np.moveaxis(data, data.ndim - 1 - extra[0], 0)[index]
    return data.reshape(header.shape[-3:])


# --- MetaImage (.mhd / .mha; read here, no library) ----------------------------------------------

_MET_TYPES = {
    "MET_UCHAR": "u1", "MET_CHAR": "i1", "MET_USHORT": "u2", "MET_SHORT": "i2", "MET_UINT": "u4",
    "MET_INT": "i4", "MET_ULONG_LONG": "u8", "MET_LONG_LONG": "i8", "MET_FLOAT": "f4", "MET_DOUBLE": "f8",
}
_MET_HEADER_LIMIT = 1 << 16


def _metaimage_fields(path) -> tuple[dict[str, str], int]:
    """The header's key = value pairs and the offset of the byte after its last line (ElementDataFile)."""
    fields: dict[str, str] = {}
    with open(path, "rb") as fp:
        head = fp.read(_MET_HEADER_LIMIT)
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


def _met_ints(path, fields, key: str, n: int | None = None) -> list[int]:
    try:
        values = [int(v) for v in fields[key].split()]
    except (KeyError, ValueError):
        raise _fail(path, f"MetaImage header: {key} missing or not integers", fields.get(key, "none"),
                    "integers") from None
    if n is not None and len(values) != n:
        raise _fail(path, f"MetaImage header: {key} has the wrong length", fields[key], f"{n} values")
    return values


def metaimage_header(path) -> Header:
    fields, offset = _metaimage_fields(path)
    ndims = _met_ints(path, fields, "NDims", 1)[0]
    sizes = _met_ints(path, fields, "DimSize", ndims)
    channels = int(fields.get("ElementNumberOfChannels", "1"))
    if ndims != 3 and not (ndims == 4):
        raise _fail(path, "not a 3-D MetaImage", f"NDims = {ndims}", "NDims = 3 (or 4 with volume.index)")
    element = fields.get("ElementType", "")
    if element not in _MET_TYPES:
        raise _fail(path, "unsupported MetaImage ElementType", element or "none", "one of " + ", ".join(_MET_TYPES))
    msb = (fields.get("ElementByteOrderMSB") or fields.get("BinaryDataByteOrderMSB") or "False").lower() == "true"
    dtype = np.dtype(_MET_TYPES[element]).newbyteorder(">" if msb else "<")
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
        target = Path(path).parent / source
        if not target.is_file():
            raise _fail(path, "the MetaImage data file is missing", str(target), "an existing file")
        stored = os.path.getsize(target)
    else:
        stored = os.path.getsize(path) - offset
    compressed = fields.get("CompressedData", "False").lower() == "true"
    if not compressed:
        header_size = int(fields.get("HeaderSize", "0"))
        if header_size == -1:  # the data is the file's tail
            header_size = max(stored - needed, 0)
        _check_stored(path, stored - header_size, needed, "MetaImage data")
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


def metaimage_read(path, header: Header, index: int | None) -> np.ndarray:
    fields, offset = _metaimage_fields(path)
    source = fields["ElementDataFile"]
    data_path = Path(path) if source.upper() == "LOCAL" else Path(path).parent / source
    with open(data_path, "rb") as fp:
        if source.upper() == "LOCAL":
            fp.seek(offset)
        blob = fp.read()
    count = math.prod(header.shape)
    if fields.get("CompressedData", "False").lower() == "true":
        try:
            blob = zlib.decompress(blob)
        except zlib.error as err:
            raise _fail(path, "damaged compressed MetaImage data", err, "zlib-compressed voxels") from err
        _check_stored(path, len(blob), count * header.dtype.itemsize, "MetaImage data")
    else:
        header_size = int(fields.get("HeaderSize", "0"))
        blob = blob[len(blob) - count * header.dtype.itemsize:] if header_size == -1 else blob[header_size:]
    data = np.frombuffer(blob, dtype=header.dtype, count=count)
    channels = int(fields.get("ElementNumberOfChannels", "1"))
    if channels > 1 and len(header.shape) == 4:  # channels interleaved, fastest of all
        data = np.moveaxis(data.reshape(*header.shape[1:], channels), -1, 0)
    else:
        data = data.reshape(header.shape)
    return data if index is None else data[index]


# --- TIFF stacks (tifffile) ----------------------------------------------------------------------

_TIFF_SPATIAL = {"Z", "Q", "I", "Y", "X"}  # Q and I: tifffile's names for pages of unknown meaning


def _tiff_series(path):
    import tifffile

    try:
        tif = tifffile.TiffFile(str(path))
    except Exception as err:
        raise _fail(path, "not a readable TIFF file", err, "a TIFF stack tifffile can read") from err
    return tif


def tiff_header(path) -> Header:
    with _tiff_series(path) as tif:
        series = tif.series[0]
        shape, axes = tuple(int(n) for n in series.shape), series.axes
        keep = [i for i, n in enumerate(shape) if n > 1 or axes[i] in "YX"]
        shape, axes = tuple(shape[i] for i in keep), "".join(axes[i] for i in keep)
        extra = [a for a in axes if a not in _TIFF_SPATIAL]
        if len(shape) - len(extra) == 2:  # one page, perhaps of RGB samples
            raise _fail(path, "a single 2-D image, not a stack", f"axes {axes}, shape {shape}",
                        "a multi-page TIFF stack")
        if len(shape) not in (3, 4) or len(extra) > 1 or (len(shape) == 4 and not extra):
            raise _fail(path, "not a 3-D stack", f"axes {axes}, shape {shape}",
                        "pages of Y x X images, with at most one channel or time axis (volume.index)")
        spacing = _tiff_spacing(tif)
        if extra:
            at = axes.index(extra[0])
            shape = (shape[at], *shape[:at], *shape[at + 1:])
        return Header("TIFF", shape, np.dtype(series.dtype), spacing, f"pages are z, stored axes {axes}")


def _tiff_spacing(tif) -> tuple[float, float, float] | None:
    page = tif.pages[0]
    tags = page.tags
    if "XResolution" not in tags or "YResolution" not in tags:
        return None
    xr, yr = tags["XResolution"].value, tags["YResolution"].value
    sx, sy = xr[1] / xr[0], yr[1] / yr[0]  # resolution is pixels per unit
    meta = tif.imagej_metadata or {}
    sz = float(meta.get("spacing", sx))
    if not all(math.isfinite(s) and s > 0 for s in (sx, sy, sz)):
        return None
    return (float(sx), float(sy), sz)


def tiff_read(path, header: Header, index: int | None) -> np.ndarray:
    with _tiff_series(path) as tif:
        try:
            data = tif.series[0].asarray()
        except Exception as err:
            raise _fail(path, "damaged TIFF data", err, "complete pages") from err
        axes = tif.series[0].axes
    keep = [i for i, n in enumerate(data.shape) if n > 1 or axes[i] in "YX"]
    data = data.reshape([data.shape[i] for i in keep])
    axes = "".join(axes[i] for i in keep)
    extra = [a for a in axes if a not in _TIFF_SPATIAL]
    if extra:  # tiff_header made it the first of four axes, which volume.index picks from
        data = np.moveaxis(data, axes.index(extra[0]), 0)
        data = data[index] if index is not None else data
    return data


# --- DICOM series in a folder (pydicom) ----------------------------------------------------------


def _dicom_slices(folder):
    """The headers of the folder's DICOM files, sorted along the slice normal, and their positions along it
    (None where the files have no geometry: then InstanceNumber orders them)."""
    import pydicom

    files = sorted(p for p in Path(folder).iterdir() if p.is_file())
    headers = []
    for file in files:
        try:
            headers.append((file, pydicom.dcmread(str(file), stop_before_pixels=True)))
        except Exception:  # not DICOM (a DICOMDIR's neighbours, README files, ...): skipped
            continue
    headers = [(f, h) for f, h in headers if "PixelData" in h or hasattr(h, "Rows")]
    if not headers:
        raise _fail(folder, "no DICOM images in the folder", f"{len(files)} files", "a folder of one DICOM series")
    series = sorted({str(h.get("SeriesInstanceUID", "")) for _, h in headers})
    if len(series) > 1:
        raise _fail(folder, "more than one DICOM series in the folder", ", ".join(series[:4]),
                    "one series per folder")
    first = headers[0][1]
    try:
        orientation = np.array([float(v) for v in first.ImageOrientationPatient])
        normal = np.cross(orientation[:3], orientation[3:])
        positions = [float(np.dot(normal, [float(v) for v in h.ImagePositionPatient])) for _, h in headers]
    except AttributeError:  # no geometry: InstanceNumber orders them, and says nothing of their spacing
        positions = [float(h.get("InstanceNumber", i)) for i, (_, h) in enumerate(headers)]
        order = np.argsort(positions, kind="stable")
        return [headers[i] for i in order], None
    order = np.argsort(positions, kind="stable")
    return [headers[i] for i in order], [positions[i] for i in order]


def dicom_header(folder) -> Header:
    if not Path(folder).is_dir():
        raise _fail(folder, "a single DICOM file", "a file", "volume.path naming the folder that holds its series")
    slices, positions = _dicom_slices(folder)
    first = slices[0][1]
    rows, cols = int(first.Rows), int(first.Columns)
    for file, h in slices:
        if (int(h.Rows), int(h.Columns)) != (rows, cols):
            raise _fail(file, "DICOM slice of another size", f"{h.Columns}x{h.Rows}", f"{cols}x{rows} as the first")
    bits, signed = int(first.BitsAllocated), int(first.get("PixelRepresentation", 0)) == 1
    dtype = np.dtype(f"{'i' if signed else 'u'}{bits // 8}")
    if "PixelSpacing" in first:
        sy, sx = (float(v) for v in first.PixelSpacing)  # (between rows, between columns)
    else:
        sy = sx = 1.0
    if positions is None:  # no ImagePositionPatient: the spacing the headers state
        thickness = first.get("SpacingBetweenSlices", first.get("SliceThickness", 1.0))
        positions = list(np.arange(len(slices)) * float(thickness))
    steps = np.diff(positions)
    if len(steps) and np.any(steps <= 0):
        at = int(np.argmin(steps))
        raise _fail(folder, "two DICOM slices at the same position", f"{slices[at][0].name} and "
                    f"{slices[at + 1][0].name} at {positions[at]:g}", "one slice per position")
    if len(steps) and np.ptp(steps) > 0.01 * np.mean(steps):
        raise _fail(folder, "DICOM slices unevenly spaced", f"steps from {steps.min():g} to {steps.max():g} mm",
                    "equal slice spacing (a missing slice?)")
    sz = float(np.mean(steps)) if len(steps) else float(first.get("SliceThickness", 1.0))
    return Header("DICOM", (len(slices), rows, cols), dtype, _spatial_spacing((sx, sy, sz), folder, "DICOM headers"),
                  "slices sorted along the slice normal (ImagePositionPatient), rows and columns as stored",
                  rescaled=True)


def dicom_read(folder, header: Header, index: int | None) -> np.ndarray:
    import pydicom

    slices, _ = _dicom_slices(folder)
    out = np.empty(header.shape, dtype=np.float32)
    for z, (file, h) in enumerate(slices):
        try:
            pixels = pydicom.dcmread(str(file)).pixel_array
        except Exception as err:
            raise _fail(file, "DICOM pixel data cannot be decoded", err,
                        "uncompressed pixel data (or an installed pydicom decoder)") from err
        slope, intercept = float(h.get("RescaleSlope", 1)), float(h.get("RescaleIntercept", 0))
        out[z] = pixels * slope + intercept  # to Hounsfield units for CT
    return out


# --- InVesalius projects (.inv3: a gzip tar with main.plist and a raw matrix.dat) ----------------


def _inv3_members(path):
    try:
        archive = tarfile.open(str(path), "r:gz")
    except (tarfile.TarError, OSError, EOFError) as err:
        raise _fail(path, "not a readable InVesalius project", err, "a gzip tar archive (.inv3)") from err
    return archive


def _inv3_plist(path, archive) -> tuple[dict, dict[str, tarfile.TarInfo]]:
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


def inv3_header(path) -> Header:
    with _inv3_members(path) as archive:
        plist, members = _inv3_plist(path, archive)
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
    return Header("InVesalius", shape, dtype, _spatial_spacing(plist.get("spacing", (1, 1, 1)), path, "main.plist"),
                  "numpy (z, y, x) as InVesalius stores it", rescaled=False)


def inv3_read(path, header: Header, index: int | None) -> np.ndarray:
    with _inv3_members(path) as archive:
        plist, members = _inv3_plist(path, archive)
        blob = archive.extractfile(members[plist["matrix"]["filename"]]).read()
    return np.frombuffer(blob, dtype=header.dtype, count=math.prod(header.shape)).reshape(header.shape)


# --- VolPack density files (.den: a 62-byte header of shorts, then uint8 voxels, x fastest) ------

_DEN_HEADER = 62


def den_header(path) -> Header:
    with open(path, "rb") as fp:
        head = fp.read(_DEN_HEADER)
    if len(head) < _DEN_HEADER:
        raise _fail(path, "truncated .den header", f"{len(head)} bytes", f"{_DEN_HEADER}")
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
    _check_stored(path, os.path.getsize(path) - _DEN_HEADER, length, ".den file")
    nx, ny, nz = map_len
    return Header("VolPack .den", (nz, ny, nx), np.dtype("u1"), None, "x fastest, as VolPack stores it")


def den_read(path, header: Header, index: int | None) -> np.ndarray:
    with open(path, "rb") as fp:
        fp.seek(_DEN_HEADER)
        data = np.fromfile(fp, dtype=np.uint8, count=math.prod(header.shape))
    return data.reshape(header.shape)


# --- choosing a reader by content and extension --------------------------------------------------

READERS = {
    "NIfTI": (nifti_header, nifti_read),
    "NRRD": (nrrd_header, nrrd_read),
    "MetaImage": (metaimage_header, metaimage_read),
    "TIFF": (tiff_header, tiff_read),
    "DICOM": (dicom_header, dicom_read),
    "InVesalius": (inv3_header, inv3_read),
    "VolPack .den": (den_header, den_read),
}
EXTENSIONS = {
    ".nii": "NIfTI", ".nii.gz": "NIfTI", ".nrrd": "NRRD", ".nhdr": "NRRD", ".mhd": "MetaImage",
    ".mha": "MetaImage", ".tif": "TIFF", ".tiff": "TIFF", ".inv3": "InVesalius", ".den": "VolPack .den",
    ".dcm": "DICOM",
}
_MET_FIRST_KEYS = re.compile(rb"^\s*(ObjectType|NDims|Comment|ObjectSubType|TransformType)\s*=")


def sniff(path) -> str | None:
    """The format the file's first bytes show, or None (raw data, numpy files, unknown)."""
    path = Path(path)
    if path.is_dir():
        for file in sorted(path.iterdir())[:64]:
            if file.is_file() and _dicom_magic(file):
                return "DICOM"
        return None
    with open(path, "rb") as fp:
        head = fp.read(512)
    if head.startswith(b"NRRD000"):
        return "NRRD"
    if head[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
        return "TIFF"
    if len(head) >= 348 and head[344:348] in (b"n+1\x00", b"ni1\x00"):
        return "NIfTI"
    if len(head) >= 132 and head[128:132] == b"DICM":
        return "DICOM"
    if _MET_FIRST_KEYS.match(head):
        return "MetaImage"
    if head[:2] == b"\x1f\x8b":
        try:
            with gzip.open(path, "rb") as fp:
                inner = fp.read(512)
        except (OSError, EOFError, zlib.error):
            return None
        if len(inner) >= 348 and inner[344:348] == b"n+1\x00":
            return "NIfTI"
        if len(inner) >= 262 and inner[257:262] == b"ustar":
            return "InVesalius"
    return None


def _dicom_magic(file: Path) -> bool:
    with open(file, "rb") as fp:
        head = fp.read(132)
    return len(head) == 132 and head[128:132] == b"DICM"


def format_of_suffix(path) -> str | None:
    name = Path(path).name.lower()
    for suffix in sorted(EXTENSIONS, key=len, reverse=True):
        if name.endswith(suffix):
            return EXTENSIONS[suffix]
    return None


def detached_files(path) -> list[Path]:
    """The files beside a header that hold its voxels (a .nhdr's data file, a .mhd's ElementDataFile)."""
    fmt = format_of_suffix(path)
    try:
        if fmt == "MetaImage":
            source = _metaimage_fields(path)[0]["ElementDataFile"]
            return [] if source.upper() == "LOCAL" else [Path(path).parent / source]
        if fmt == "NRRD":
            import nrrd

            with open(path, "rb") as fp:
                fields = nrrd.read_header(fp)
            name = fields.get("data file") or fields.get("datafile")
            return [] if name is None else [Path(name) if os.path.isabs(name) else Path(path).parent / name]
    except Exception:  # a header that cannot be read: load_volume says why; the key has the header's bytes
        return []
    return []
