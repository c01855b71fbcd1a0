"""DICOM series (one folder of slice files) through pydicom, sorted along the slice normal and rescaled to
Hounsfield units for CT."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fdrender.io.formats import Format, Header, Notes, Probe, register
from fdrender.io.formats._checks import _fail, _skip_unreadable, _spatial_spacing


def _slices(folder, quiet: bool = False):
    """The headers of the folder's DICOM files, sorted along the slice normal, and their positions along it
    (None where the files have no geometry: then InstanceNumber orders them)."""
    import pydicom

    files = sorted(p for p in Path(folder).iterdir() if p.is_file())
    headers = []
    for file in files:
        try:
            headers.append((file, pydicom.dcmread(str(file), stop_before_pixels=True)))
        except Exception as err:
            if _meant_as_dicom(file):  # a damaged slice: leaving it out would render a shorter volume, silently
                _unreadable(file, err, quiet)
            continue  # not DICOM (README files, a DICOMDIR's neighbours, ...): skipped
    images = [(f, h) for f, h in headers if "PixelData" in h or hasattr(h, "Rows")]
    kinds = {_sop_class(h) for _, h in images}
    for file, h in headers:  # a slice cut short reads as its first elements, without an image
        if not ("PixelData" in h or hasattr(h, "Rows")) and _sop_class(h) in kinds and _meant_as_dicom(file):
            _unreadable(file, "a slice without its image (cut short?)", quiet)
    headers = images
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


def header(folder) -> Header:
    if not Path(folder).is_dir():
        raise _fail(folder, "a single DICOM file", "a file", "volume.path naming the folder that holds its series")
    slices, positions = _slices(folder)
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


def read(folder, header: Header, index: int | None) -> np.ndarray:
    import pydicom

    slices, _ = _slices(folder, quiet=True)  # header() warned of what is left out
    out = np.empty(header.shape, dtype=np.float32)
    for z, (file, h) in enumerate(slices):
        try:
            pixels = pydicom.dcmread(str(file)).pixel_array
        except Exception as err:
            raise _fail(file, "DICOM pixel data cannot be decoded", err,
                        "uncompressed pixel data (or an installed pydicom decoder)") from err
        if pixels.shape != tuple(header.shape[1:]):
            raise _fail(file, "DICOM slice of another size", "x".join(map(str, pixels.shape[::-1])),
                        "x".join(map(str, header.shape[:0:-1])) + " as the series")
        slope, intercept = float(h.get("RescaleSlope", 1)), float(h.get("RescaleIntercept", 0))
        out[z] = pixels * slope + intercept  # to Hounsfield units for CT
    return out


def _unreadable(file: Path, why, quiet: bool) -> None:
    """A file of the series that cannot be read: an error, or with volume.skip_unreadable a warning (none
    when `quiet`: the header said it already)."""
    error = _fail(file, "a file of the DICOM series cannot be read", why,
                  "every DICOM file of the folder readable (replace or remove the damaged file, or set "
                  "volume.skip_unreadable = true to leave it out)")
    if not _skip_unreadable():
        raise error
    if quiet:
        return
    import warnings

    from fdrender.errors import FdrenderWarning

    warnings.warn(f"{error}; left out (volume.skip_unreadable)", FdrenderWarning, stacklevel=3)


def _sop_class(h) -> str:
    meta = getattr(h, "file_meta", None)
    return str(h.get("SOPClassUID", "") or (meta.get("MediaStorageSOPClassUID", "") if meta is not None else ""))


# names of a DICOM folder's companions that are not slices
_NOT_SLICES = {"readme", "license", "dicomdir", "lockfile", "version"}


def _meant_as_dicom(file: Path) -> bool:
    """A file a series' folder holds as one of its slices: the DICM signature, a DICOM suffix, or no suffix at
    all (as scanners write them); not hidden files or a README."""
    name = file.name.lower()
    if name.startswith(".") or name in _NOT_SLICES:
        return False
    try:
        if _has_dicom_magic(file):
            return True
    except OSError:
        return True
    return file.suffix.lower() in (".dcm", ".dicom", ".ima", "")


def _has_dicom_magic(file: Path) -> bool:
    with open(file, "rb") as fp:
        head = fp.read(132)
    return len(head) == 132 and head[128:132] == b"DICM"


def magic(probe: Probe) -> int | None:
    if probe.is_dir:  # a folder is a series when one of its first files is DICOM
        return 0 if any(f.is_file() and _has_dicom_magic(f) for f in sorted(probe.path.iterdir())[:64]) else None
    return 128 if len(probe.head) >= 132 and probe.head[128:132] == b"DICM" else None


FORMAT = register(Format(
    "DICOM", "DICOM series: a folder of one series' slice files (a .dcm file names its folder's series)", (".dcm",),
    70, header, read,
    Notes(signature="`DICM` at byte 128 (of a file among a folder's first 64)",
          layout="Rows, Columns, BitsAllocated, PixelRepresentation; slices sorted by ImagePositionPatient "
                 "along the normal (else InstanceNumber); RescaleSlope, RescaleIntercept applied (float32)",
          spacing="PixelSpacing; z the slices' step (without their positions: SpacingBetweenSlices, "
                  "else SliceThickness)",
          stacks="",
          compression="what pydicom's installed decoders read",
          data_files="",
          library="pydicom"),
    magic=magic))
