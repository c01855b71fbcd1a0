"""Volume formats with a header, one module each, and the registry that picks one by suffix or by content.

Each reader module (nifti, nrrd, metaimage, tiff, inv3, den, dicom) registers a `Format`: its name,
suffixes, content test, a `header(path) -> Header` that reads no voxel and a `read(path, header,
index)` that returns the voxels as (nz, ny, nx). Importing this package imports them all, so the
registry is full; each third-party library (pynrrd, nibabel, pydicom, tifffile) is imported only inside
its reader's functions, so `import fdrender` and the formats a scene does not use pay nothing for it.
numpy files and raw data (.npy, .npz, .raw) are `fdrender.io.volume`'s own: their readers need the
scene's keys (volume.array, volume.shape, volume.dtype).

Axes: every reader returns arrays indexed a[z, y, x] (x fastest) and spacing (x, y, z), docs/design.md §1.
NIfTI is turned to the closest RAS+ axes (x increasing to the patient's right, y to anterior, z to
superior), so heads come out upright; the other formats keep their stored axes
and take only the spacing from their direction vectors (direction cosines and flips are not applied).

`python -m fdrender.io.formats` prints docs/formats.md's table of them.
"""

from __future__ import annotations

from fdrender.io.formats._common import (
    FORMATS,
    Format,
    Header,
    Notes,
    Probe,
    detached_files,
    of_suffix,
    register,
    registered,
    sniff,
    suffixes,
    unregister,
)

__all__ = [
    "FORMATS", "Format", "Header", "Notes", "Probe", "detached_files", "of_suffix", "register", "registered",
    "sniff", "suffixes", "table", "unregister",
]

# Each module registers its format; the order here is the order of the suffixes in messages (.nii first, as
# before the registry) and of the docs' table.
from fdrender.io.formats import nifti, nrrd, metaimage, tiff, inv3, den, dicom  # noqa: E402, F401, I001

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
             for fmt in FORMATS.values()]
    lines += ["", "| " + " | ".join(title for title, _ in _COLUMNS) + " |", "|" + "---|" * len(_COLUMNS)]
    for fmt in FORMATS.values():
        row = [fmt.name, ", ".join(f"`{s}`" for s in fmt.suffixes)]
        row += [getattr(fmt.notes, field) for _, field in _COLUMNS[2:]]
        lines.append("| " + " | ".join(cell(c) for c in row) + " |")
    return "\n".join(lines) + "\n"
