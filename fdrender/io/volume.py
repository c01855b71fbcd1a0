"""Reading volumes (every supported file format, built-in phantoms) into validated, C-contiguous float arrays.

This module owns the numpy formats (.npy, .npz, .raw), choosing a reader for the other formats
(the registry of fdrender.io.formats: NRRD, NIfTI, DICOM, MetaImage, TIFF, InVesalius, VolPack) by
content and extension, the checks every volume passes (4-D data needs volume.index, memory, NaN/inf)
and `describe`.
"""

from __future__ import annotations

import functools
import io
import math
import os
import struct
import zipfile
import zlib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import BinaryIO

import numpy as np

from fdrender.config import available_memory, format_size
from fdrender.errors import ResourceError, VolumeError
from fdrender.io import formats, phantoms
from fdrender.io.formats import Header
from fdrender.scene import VolumeSpec

# Their readers need the scene's keys (volume.array; volume.shape, dtype and byte_order), so they are
# this module's rather than registered formats; no registered format may claim their suffixes.
NUMPY_SUFFIXES = {".npy": "numpy .npy", ".npz": "numpy .npz", ".raw": "raw"}
BYTE_ORDERS = {"little": "<", "big": ">"}
_NPY_MAGIC = b"\x93NUMPY"
_ZIP_MAGICS = (b"PK\x03\x04", b"PK\x05\x06")  # an archive with members; an empty archive


def __getattr__(name: str):
    # SUFFIXES: every suffix a volume file can have, in the order messages list them; computed when asked,
    # so a format registered after this import is in it
    if name == "SUFFIXES":
        return _suffixes()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _suffixes() -> tuple[str, ...]:
    return (*NUMPY_SUFFIXES, *formats.suffixes())


def _honouring_external_data(function):
    """Run a reader of `spec` with its volume.allow_external_data and volume.skip_unreadable in force."""

    @functools.wraps(function)
    def wrapper(spec, *args, **kwargs):
        with formats.external_data(getattr(spec, "allow_external_data", False)), \
                formats.skipping_unreadable(getattr(spec, "skip_unreadable", False)):
            return function(spec, *args, **kwargs)

    return wrapper


@_honouring_external_data
def load_volume(spec: VolumeSpec) -> np.ndarray:
    """Read the volume a scene names and check that fdrender can render it.

    Parameters
    ----------
    spec : VolumeSpec
        Either `path` or `phantom` (one of `scene.PHANTOMS`, sampled at `spec.shape`, which it needs:
        (nx, ny, nz), each >= 2). The reader is chosen by the file's first bytes and its extension
        (any case): `.npy`, `.npz` (the member `spec.array`, or the only member), `.raw` (needs
        `spec.shape` (nx, ny, nz), `spec.dtype` and `spec.byte_order`; x fastest), `.nrrd`/`.nhdr`,
        `.nii`/`.nii.gz`, `.mhd`/`.mha`, `.tif`/`.tiff` stacks, `.inv3` (InVesalius), `.den` (VolPack),
        or a folder of DICOM files (rescaled to Hounsfield units). 4-D data (time or channels) needs
        `spec.index`; `spec.nan` a number replaces NaN and infinite voxels instead of refusing them.

    Returns
    -------
    ndarray, shape (nz, ny, nx), C-contiguous, native byte order: float64 for float64 data (and the
    phantoms), float32 for everything else (integers, float16, float32, rescaled DICOM and NIfTI).

    Raises
    ------
    VolumeError
        With a message `<file>: <what is wrong> (got ...; expected ...)` when the file is missing,
        unreadable, truncated (its header claims more voxels than it holds), not of its claimed format,
        not 3-D (or 4-D without volume.index), empty, not real numbers (object, string, bool, complex, ...)
        or holds NaN or infinite voxels (unless volume.nan says what to put there). Pickled data is
        never loaded.
    ResourceError
        When the voxels would not fit the memory available, found from the header before reading them.
    """
    return _load(spec, check_finite=True)


def _load(spec: VolumeSpec, check_finite: bool) -> np.ndarray:
    path, fmt = _source(spec)
    if path is None:
        return _phantom(spec)
    where = str(path)
    if fmt == "numpy .npz":
        data, where = _read_npz(path, spec.array)
        data = _select(data, spec, where)
    else:
        header = _header(path, fmt, spec)
        _select_shape(header.shape, spec, where)
        _check_fits(header, where)
        if fmt == "numpy .npy":
            data = _select(_read_npy(path), spec, where)
        elif fmt == "raw":
            data = _read_raw(path, spec)
        else:
            data = _read_format(path, fmt, header, spec.index)
    out = _convert(data)
    return _finite(out, where, spec.nan) if check_finite else out


@_honouring_external_data
def volume_shape(spec: VolumeSpec) -> tuple[int, int, int] | None:
    """The (nz, ny, nx) shape `load_volume(spec)` returns, found without reading a voxel.

    Phantoms and `.raw` files take it from `spec.shape`, the other formats from their header (`.npz`:
    its member's, inside the archive). Lets a caller refuse a volume too large for the machine before
    allocating it.

    Raises
    ------
    VolumeError
        The problems `load_volume` finds without the voxels (missing or unreadable file, damaged or
        truncated header, wrong size, not 3-D, empty, not numeric), with the same messages.
    """
    path, fmt = _source(spec)
    if path is None:
        return _phantom_shape(spec)[::-1]
    if fmt == "numpy .npz":
        header, where = _read_npz(path, spec.array, header_only=True)
        return _select_shape(header.shape, spec, where)
    return _select_shape(_header(path, fmt, spec).shape, spec, str(path))


@_honouring_external_data
def read_header(spec: VolumeSpec) -> Header | None:
    """The file's Header (shape, dtype, spacing, orientation) without its voxels; None for phantoms and .npz."""
    path, fmt = _source(spec)
    if path is None or fmt == "numpy .npz":
        return None
    return _header(path, fmt, spec)


def header_spacing(spec: VolumeSpec) -> tuple[float, float, float] | None:
    """The (x, y, z) spacing the file's header states, None where it states none (or cannot be read:
    `load_volume` then reports the problem)."""
    try:
        header = read_header(spec)
    except VolumeError:
        return None
    return None if header is None else header.spacing


@dataclass(frozen=True)
class Description:
    """What `fdrender info` shows about a volume."""

    path: Path
    header: Header  # as stored (for .npz, the chosen member's)
    shape: tuple[int, int, int]  # (nz, ny, nx) after volume.index
    value_range: tuple[float, float]
    non_finite: int  # NaN and infinite voxels
    spectrum_bytes: int  # the cached half spectrum (boundary 'zero', float32)
    peak_bytes: int  # the memory computing it takes


@_honouring_external_data
def describe(spec: VolumeSpec) -> Description:
    """Read the volume `spec` names and say what it holds (shape, dtype, spacing, range, memory).

    The value range is that of the voxels as rendered (rescaled; NaN and inf left out and counted). 4-D
    data without `spec.index` describes index 0 and says so in `header.shape`.
    """
    from fdrender.renderer import spectrum

    path, fmt = _source(spec)
    if path is None:
        raise VolumeError(f"phantom {spec.phantom!r}: not a file (expected a volume file to describe)")
    if fmt == "numpy .npz":
        header, _ = _read_npz(path, spec.array, header_only=True)
    else:
        header = _header(path, fmt, spec)
    if spec.index is None and len(header.shape) == 4:
        spec = replace(spec, index=0)
    _check_fits(header, str(path))
    try:
        data = _load(spec, check_finite=False)
        finite = np.isfinite(data)
    except MemoryError as err:  # the header fit what was available, the copies did not
        raise ResourceError(f"{path}: too large to describe (got a {header.format} volume of "
                            f"{_shape_text(header.shape)} {header.dtype.name}; expected one that fits the "
                            f"{format_size(available_memory())} of memory available)") from err
    non_finite = int(data.size - np.count_nonzero(finite))
    if non_finite:
        data = data[finite]
    value_range = (float(data.min()), float(data.max())) if data.size else (math.nan, math.nan)
    spectrum_bytes, peak_bytes = spectrum.memory_needed(tuple(finite.shape), "zero", "float32")
    return Description(path, header, tuple(finite.shape), value_range, non_finite, spectrum_bytes, peak_bytes)


# --- sources -------------------------------------------------------------------------------------


def volume_format(path: Path) -> str | None:
    """The format name of the volume file (or DICOM folder) `path`, or None where it is none fdrender reads."""
    try:
        return _source(VolumeSpec(path=Path(path)))[1]
    except VolumeError:
        return None


def _source(spec: VolumeSpec) -> tuple[Path | None, str | None]:
    """(path, format name) of a file volume, (None, None) for a phantom.

    The extension names the format; the first bytes confirm it, or name it where the extension is
    unknown. A file whose bytes show another format than its extension is refused, naming both.
    """
    if spec.phantom is not None and spec.path is not None:
        raise VolumeError(
            f"volume: both a path and a phantom are given (got path {str(spec.path)!r} and phantom "
            f"{spec.phantom!r}; expected exactly one)"
        )
    if spec.phantom is not None:
        return None, None
    if spec.path is None:
        raise VolumeError("volume: no source (got neither path nor phantom; expected exactly one)")
    path = Path(spec.path)
    try:
        path.stat()
    except (FileNotFoundError, NotADirectoryError):
        raise VolumeError(f"{path}: volume file not found (expected an existing file, or a folder of DICOM files)") from None
    except OSError as err:  # a name longer than the file system takes, a loop of links, ...
        raise VolumeError(f"{path}: cannot be read (got {err.strerror or err}; expected a readable file)") from None
    suffix = path.suffix.lower()
    by_suffix = formats.of_suffix(path)
    by_name = NUMPY_SUFFIXES.get(suffix) or (by_suffix.name if by_suffix is not None else None)
    try:
        by_content = formats.sniff(path)
    except PermissionError:
        raise VolumeError(f"{path}: cannot be read (got permission denied; expected a readable file)") from None
    except OSError as err:
        raise VolumeError(f"{path}: cannot be read (got {err.strerror or err}; expected a readable file)") from None
    if path.is_dir():
        if by_content is None:
            raise VolumeError(f"{path}: is a directory (expected a volume file, or a folder of DICOM files)")
        return path, by_content
    if by_content is not None and by_name is not None and by_content != by_name and by_name != "DICOM":
        raise VolumeError(
            f"{path}: the contents are {by_content}, not what the extension says (got a {by_content} file named "
            f"{path.name!r}; expected a {by_name} file, or the extension of {by_content})")
    fmt = by_content or by_name
    if fmt is None:
        raise VolumeError(
            f"{path}: unknown volume format (got suffix {path.suffix or '(none)'!r}; "
            f"expected one of {', '.join(_suffixes())}, or a folder of DICOM files)"
        )
    return path, fmt


def _header(path: Path, fmt: str, spec: VolumeSpec) -> Header:
    """The Header of a file volume in format `fmt`, checked against the file's size."""
    if fmt == "numpy .npy":
        with _open(path) as fp:
            shape, _, dtype = _read_npy_header(fp, str(path), _file_size(fp), ".npy file")
        return Header(fmt, shape, dtype)
    if fmt == "raw":
        shape, dtype = _raw_layout(path, spec)
        with _open(path) as fp:
            _check_raw_size(path, _file_size(fp), shape, dtype)
        return Header(fmt, shape, dtype)
    try:
        header = formats.FORMATS[fmt].header(path)
    except (OSError, EOFError) as err:
        raise VolumeError(f"{path}: cannot be read (got {getattr(err, 'strerror', None) or err}; "
                          f"expected a readable {fmt} file)") from err
    except (KeyError, ValueError, TypeError, IndexError, AttributeError, struct.error) as err:
        # a field the format requires is missing or malformed; the readers name the ones they check
        raise VolumeError(f"{path}: damaged {fmt} header (got {type(err).__name__}: {err}; "
                          f"expected a complete {fmt} header)") from err
    _check_layout(header.shape, header.dtype, str(path))
    return header


def _read_format(path: Path, fmt: str, header: Header, index: int | None) -> np.ndarray:
    try:
        data = formats.FORMATS[fmt].read(path, header, index)
    except (OSError, EOFError, zlib.error) as err:
        raise VolumeError(f"{path}: cannot be read (got {getattr(err, 'strerror', None) or err}; "
                          f"expected the voxels its header announces)") from err
    except (ValueError, KeyError, IndexError, TypeError) as err:  # e.g. fewer voxels than the header said
        raise VolumeError(f"{path}: damaged {fmt} data (got {type(err).__name__}: {err}; "
                          "expected the voxels its header announces)") from err
    if tuple(data.shape) != tuple(header.shape[-3:]):
        raise VolumeError(f"{path}: damaged {fmt} data (got shape {_shape_text(data.shape)}; expected "
                          f"{_shape_text(header.shape[-3:])} as its header says)")
    return data


def _select_shape(shape: tuple[int, ...], spec: VolumeSpec, where: str) -> tuple[int, int, int]:
    """The (nz, ny, nx) volume.index picks out of `shape`; 4-D data without volume.index is refused."""
    if len(shape) == 4:
        if spec.index is None:
            raise VolumeError(
                f"{where}: volume.index: 4-D data needs an index (got shape {_shape_text(shape)}, {shape[0]} "
                f"volumes of {shape[3]}x{shape[2]}x{shape[1]}; expected volume.index, an integer in 0..{shape[0] - 1})")
        if not 0 <= spec.index < shape[0]:
            raise VolumeError(
                f"{where}: volume.index: out of range (got {spec.index}; expected an integer in 0..{shape[0] - 1} "
                f"for {shape[0]} volumes)")
        return tuple(shape[1:])
    if spec.index is not None:
        raise VolumeError(
            f"{where}: volume.index: given for 3-D data (got {spec.index}; expected no volume.index for a "
            f"volume of shape {_shape_text(shape)})")
    return tuple(shape)


def _select(data: np.ndarray, spec: VolumeSpec, where: str) -> np.ndarray:
    _check_layout(data.shape, data.dtype, where)
    _select_shape(data.shape, spec, where)
    return data if data.ndim == 3 else data[spec.index]


def _check_fits(header: Header, where: str) -> None:
    """Refuse, before reading, voxels whose reading (as stored, then as float) would not fit in memory."""
    shape3 = header.shape[-3:]
    need = math.prod(header.shape) * header.dtype.itemsize + math.prod(shape3) * 4 * (2 if header.rescaled else 1)
    available = available_memory()
    if need > available:
        raise ResourceError(
            f"{where}: too large to load (got a {header.format} volume of {_shape_text(header.shape)} "
            f"{header.dtype.name}, about {format_size(need)} to read; expected at most the "
            f"{format_size(available)} of memory available)")


def _phantom_shape(spec: VolumeSpec) -> tuple[int, int, int]:
    where = f"phantom {spec.phantom!r}"
    if spec.phantom != "marschner-lobb":
        raise VolumeError(f"{where}: unknown phantom (got {spec.phantom!r}; expected 'marschner-lobb')")
    shape = spec.shape
    if shape is None or len(shape) != 3 or any(not _is_int(n) or n < 2 for n in shape):
        raise VolumeError(
            f"{where}: invalid shape (got {shape if shape is None else tuple(shape)!r}; "
            "expected volume.shape, three integers (nx, ny, nz), each >= 2)"
        )
    return tuple(int(n) for n in shape)


def _phantom(spec: VolumeSpec) -> np.ndarray:
    where = f"phantom {spec.phantom!r}"
    return _finite(_convert(phantoms.marschner_lobb(_phantom_shape(spec))), where, None)


def _read_npy(path: Path) -> np.ndarray:
    with _open(path) as fp:
        size = _file_size(fp)
        return _read_npy_stream(fp, str(path), size, ".npy file")


def _read_npz(path: Path, member: str | None, header_only: bool = False) -> tuple[np.ndarray | Header, str]:
    """(the member's array, where) of an .npz archive; with header_only, (its Header, where) without the voxels.

    The member's own header is read first and checked against the memory available, so an archive whose
    member claims more than fits is refused before its data is read.
    """
    with _open(path) as fp:
        head = fp.read(4)
        if head not in _ZIP_MAGICS:
            raise VolumeError(
                f"{path}: not a numpy .npz archive (got {_describe_head(head)}; "
                "expected a zip archive written by numpy.savez)"
            )
        fp.seek(0)
        try:
            archive = zipfile.ZipFile(fp)
        except (zipfile.BadZipFile, OSError, EOFError) as err:
            raise VolumeError(
                f"{path}: damaged .npz archive (got {err}; expected a complete archive written by "
                "numpy.savez; the file may be truncated)"
            ) from err
        with archive:
            names = [n[: -len(".npy")] for n in archive.namelist() if n.endswith(".npy")]
            listing = ", ".join(repr(n) for n in names) or "none"
            if member is None:
                if len(names) != 1:
                    raise VolumeError(
                        f"{path}: cannot tell which array to render (got {len(names)} arrays: {listing}; "
                        "expected exactly one, or volume.array naming one)"
                    )
                member = names[0]
            elif member not in names:
                raise VolumeError(
                    f"{path}: no array named {member!r} (got arrays: {listing}; "
                    "expected volume.array to name one of them)"
                )
            where = f"{path}: array {member!r}"
            info = archive.getinfo(member + ".npy")
            try:
                with archive.open(info) as stream:
                    shape, fortran_order, dtype = _read_npy_header(stream, where, info.file_size, "archive member")
                    header = Header("numpy .npz", shape, dtype)
                    if header_only:
                        return header, where
                    _check_fits(header, where)
                    count = math.prod(shape)
                    data = _read_items(stream, dtype, count, where, "archive member",
                                       stream.tell() + count * dtype.itemsize)
                    data = data.reshape(shape, order="F" if fortran_order else "C")
            except (zipfile.BadZipFile, EOFError, OSError, ValueError) as err:
                raise VolumeError(
                    f"{where}: damaged archive member (got {err}; expected data written by numpy.savez)"
                ) from err
    return data, where


def _read_npy_stream(fp: BinaryIO, where: str, size: int, what: str) -> np.ndarray:
    """Parse an .npy stream by hand so every failure has a clear message and no pickle is touched."""
    shape, fortran_order, dtype = _read_npy_header(fp, where, size, what)
    count = math.prod(shape)
    data = _read_items(fp, dtype, count, where, what, fp.tell() + count * dtype.itemsize)
    return data.reshape(shape, order="F" if fortran_order else "C")


def _read_npy_header(fp: BinaryIO, where: str, size: int, what: str) -> tuple[tuple[int, ...], bool, np.dtype]:
    """(shape, fortran_order, dtype) of an .npy stream of `size` bytes, checked; leaves fp at the data."""
    head = fp.read(len(_NPY_MAGIC))
    if head != _NPY_MAGIC:
        raise VolumeError(
            f"{where}: not a numpy .npy file (got {_describe_head(head)}; "
            "expected a file written by numpy.save, starting with b'\\x93NUMPY')"
        )
    try:
        major = fp.read(2)[0]
        header_reader = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
        shape, fortran_order, dtype = header_reader(fp)
    except (ValueError, IndexError, EOFError) as err:
        raise VolumeError(f"{where}: damaged .npy header (got {err}; expected a header written by numpy.save)") from err
    header_end = fp.tell()  # zip member streams support tell() too
    _check_layout(shape, dtype, where)
    expected = header_end + math.prod(shape) * dtype.itemsize
    if size < expected:
        raise VolumeError(
            f"{where}: truncated {what} (got {size} bytes; expected {expected} for a "
            f"{_shape_text(shape)} {dtype} array)"
        )
    if size > expected:
        raise VolumeError(
            f"{where}: unexpected data after the array (got {size} bytes; expected {expected} for a "
            f"{_shape_text(shape)} {dtype} array)"
        )
    return tuple(shape), fortran_order, dtype


def _read_raw(path: Path, spec: VolumeSpec) -> np.ndarray:
    shape, dtype = _raw_layout(path, spec)
    count = math.prod(shape)
    with _open(path) as fp:
        data = _read_items(fp, dtype, count, str(path), "file", count * dtype.itemsize)
    return data.reshape(shape)


def _raw_layout(path: Path, spec: VolumeSpec) -> tuple[tuple[int, int, int], np.dtype]:
    """The (nz, ny, nx) shape and the dtype (byte order applied) a .raw volume claims, checked."""
    where = str(path)
    if spec.shape is None or len(spec.shape) != 3 or any(not _is_int(n) or n < 1 for n in spec.shape):
        raise VolumeError(
            f"{where}: a .raw volume needs volume.shape (got {spec.shape!r}; "
            "expected three positive integers (nx, ny, nz))"
        )
    if spec.dtype is None:
        raise VolumeError(
            f"{where}: a .raw volume needs volume.dtype (got none; expected a numpy dtype name such as "
            "'uint8', 'int16' or 'float32')"
        )
    try:
        dtype = np.dtype(spec.dtype)
    except TypeError as err:
        raise VolumeError(
            f"{where}: volume.dtype is not a numpy dtype (got {spec.dtype!r}; expected a name such as "
            "'uint8', 'int16' or 'float32')"
        ) from err
    if spec.byte_order not in BYTE_ORDERS:
        raise VolumeError(
            f"{where}: invalid volume.byte_order (got {spec.byte_order!r}; expected 'little' or 'big')"
        )
    nx, ny, nz = (int(n) for n in spec.shape)
    dtype = dtype.newbyteorder(BYTE_ORDERS[spec.byte_order])
    _check_layout((nz, ny, nx), dtype, where)
    return (nz, ny, nx), dtype


def _check_raw_size(path: Path, size: int, shape: tuple[int, int, int], dtype: np.dtype) -> None:
    nz, ny, nx = shape
    expected = nx * ny * nz * dtype.itemsize
    if size != expected:
        raise VolumeError(
            f"{path}: file size does not match volume.shape and volume.dtype (got {size} bytes; "
            f"expected {expected} = {nx}×{ny}×{nz} × {dtype.itemsize} bytes of {dtype.name})"
        )


# --- checks shared by every source ---------------------------------------------------------------


def _check_layout(shape: tuple[int, ...], dtype: np.dtype, where: str) -> None:
    """Checks that need only the header, done before any voxel is read."""
    if dtype.hasobject:
        raise VolumeError(
            f"{where}: holds Python objects (got dtype {dtype}; expected a numeric array; "
            "object arrays need pickle, which fdrender never loads)"
        )
    # booleans (masks) are numbers 0 and 1 (float32 like the integers); that they ring, a render says
    if dtype.kind == "c":
        raise VolumeError(
            f"{where}: complex data (got dtype {dtype}; expected real integer or float voxels; "
            "save the real part or the magnitude)"
        )
    if dtype.kind not in "iufb":
        raise VolumeError(f"{where}: non-numeric data (got dtype {dtype}; expected integer or float voxels)")
    if len(shape) not in (3, 4):
        raise VolumeError(
            f"{where}: not a 3-D volume (got shape {_shape_text(shape)}, {len(shape)}-D; "
            "expected 3-D, indexed a[z, y, x], or 4-D a[index, z, y, x] with volume.index)"
        )
    if math.prod(shape) == 0:
        raise VolumeError(f"{where}: empty volume (got shape {_shape_text(shape)}; expected every axis >= 1)")


def _convert(data: np.ndarray) -> np.ndarray:
    # float64 stays float64 (a user who saved doubles may render in double precision); everything
    # else becomes float32, native byte order, C order.
    target = np.float64 if data.dtype.kind == "f" and data.dtype.itemsize >= 8 else np.float32
    out = np.ascontiguousarray(data.astype(target, copy=False))
    if not out.flags.writeable:  # frombuffer views are read-only; callers own the result
        out = out.copy()
    return out


def _finite(out: np.ndarray, where: str, nan: float | None) -> np.ndarray:
    """`out` with no NaN or infinite voxel: refused (nan None), or each replaced by `nan` (in place)."""
    bad = ~np.isfinite(out)
    if not bad.any():
        return out
    if nan is not None:
        out[bad] = nan
        return out
    count_nan = int(np.count_nonzero(np.isnan(out)))
    inf = int(np.count_nonzero(bad)) - count_nan
    z, y, x = (int(i) for i in np.argwhere(bad)[0])
    raise VolumeError(
        f"{where}: non-finite voxels (got {count_nan} NaN and {inf} infinite of {out.size}, the first at "
        f"x={x}, y={y}, z={z}; expected finite values everywhere, or volume.nan = a number to put there)"
    )


# --- helpers -------------------------------------------------------------------------------------


def _open(path: Path) -> BinaryIO:
    try:
        return open(path, "rb")
    except FileNotFoundError:
        raise VolumeError(f"{path}: volume file not found (expected an existing volume file)") from None
    except IsADirectoryError:
        raise VolumeError(f"{path}: is a directory (expected a volume file)") from None
    except PermissionError:
        raise VolumeError(f"{path}: cannot be read (got permission denied; expected a readable file)") from None
    except OSError as err:
        raise VolumeError(f"{path}: cannot be read (got {err.strerror or err}; expected a readable file)") from None


def _file_size(fp: BinaryIO) -> int:
    return os.fstat(fp.fileno()).st_size


def _read_items(fp: BinaryIO, dtype: np.dtype, count: int, where: str, what: str, expected: int) -> np.ndarray:
    if isinstance(fp, io.BufferedReader):  # a real file: read straight into the array, no bytes copy
        data = np.fromfile(fp, dtype=dtype, count=count)
    else:
        raw = fp.read(count * dtype.itemsize)
        data = np.frombuffer(raw, dtype=dtype, count=len(raw) // dtype.itemsize)
    if data.size != count:  # the file shrank between the size check and the read
        raise VolumeError(f"{where}: truncated {what} (got {data.size} of {count} voxels; expected {expected} bytes)")
    return data


def _describe_head(head: bytes) -> str:
    if not head:
        return "an empty file"
    if head[:4] in _ZIP_MAGICS:
        return "a zip archive; an .npz file?"
    if head.startswith(b"\x80"):
        return "pickled Python data, which fdrender never loads"
    if head.startswith(_NPY_MAGIC[: len(head)]) and len(head) < len(_NPY_MAGIC):
        return f"only {len(head)} bytes"
    return f"first bytes {head[:8]!r}"


def _shape_text(shape: tuple[int, ...]) -> str:
    return "(" + ", ".join(str(n) for n in shape) + ")"


def _is_int(n) -> bool:
    return isinstance(n, (int, np.integer)) and not isinstance(n, bool)


def from_array(data, spec: VolumeSpec, where: str = "array") -> np.ndarray:
    """A caller's (nz, ny, nx) array (or 4-D with spec.index), checked and converted as load_volume's files are.

    Raises VolumeError naming `where` for what load_volume refuses in a file (not 3-D, empty, not real
    numbers, non-finite voxels unless spec.nan).
    """
    data = np.asarray(data)
    out = _convert(_select(data, spec, where))
    if spec.nan is not None and np.shares_memory(out, data):  # volume.nan replaces in place: not in the caller's
        out = out.copy()
    return _finite(out, where, spec.nan)
