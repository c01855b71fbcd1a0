"""The checks format readers share: the project's message for a bad file, spacing, and truncation before allocating."""

from __future__ import annotations

import contextlib
import contextvars
import math
import os
import struct
from pathlib import Path

from fdrender.errors import VolumeError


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



# A data file (or compressed stream) may exceed what the header needs by a little (padding, a trailer,
# incompressible data); one much larger is not this volume's, and is refused rather than read.
_SLACK = 2**20


def _check_not_far_larger(path, stored: int, needed: int, what: str) -> None:
    """A data file far larger than its header's claim is refused before it is read."""
    if stored > 2 * needed + _SLACK:
        raise _fail(path, f"{what} is far larger than the header claims", f"{stored} bytes",
                    f"about {needed} bytes, at most {2 * needed + _SLACK}")


# volume.allow_external_data of the volume being read (fdrender.io.volume sets it around its readers)
_EXTERNAL_DATA = contextvars.ContextVar("fdrender_external_data", default=False)


@contextlib.contextmanager
def external_data(allowed: bool):
    """Within it, a detached header's data file may lie anywhere (volume.allow_external_data = true)."""
    token = _EXTERNAL_DATA.set(bool(allowed))
    try:
        yield
    finally:
        _EXTERNAL_DATA.reset(token)


# volume.skip_unreadable of the volume being read: a DICOM file that cannot be read is left out with a warning
_SKIP_UNREADABLE = contextvars.ContextVar("fdrender_skip_unreadable", default=False)


@contextlib.contextmanager
def skipping_unreadable(allowed: bool):
    """Within it, a series' file that cannot be read is left out with a warning (volume.skip_unreadable = true)."""
    token = _SKIP_UNREADABLE.set(bool(allowed))
    try:
        yield
    finally:
        _SKIP_UNREADABLE.reset(token)


def _skip_unreadable() -> bool:
    return _SKIP_UNREADABLE.get()


def _data_file(path, name: str, what: str) -> Path:
    """The file a detached header (`path`) names for its voxels, which must lie in the header's folder or
    below it: not an absolute path, no '..' out of it, no symbolic link leading out of it. A volume sent by
    someone else must not be a way to read the user's other files. Within external_data(True), anywhere."""
    if _EXTERNAL_DATA.get():
        return Path(name) if os.path.isabs(name) else Path(path).parent / name
    if os.path.isabs(name) or Path(name).drive:
        raise _fail(path, f"{what} is an absolute path", repr(name),
                    "a file name relative to the header's folder, in it or below it, or "
                    "volume.allow_external_data = true")
    folder = Path(path).parent
    target = folder / name
    base = os.path.realpath(folder)
    resolved = os.path.realpath(target)
    if os.path.commonpath([base, resolved]) != base:
        raise _fail(path, f"{what} lies outside the header's folder", f"{name!r}, which is {resolved}",
                    f"a file in {base} or below it, or volume.allow_external_data = true")
    return target


def _inflate(path, fp, kind: str, limit: int, what: str) -> bytes:
    """The decompressed bytes of the stream `fp` ('zlib', 'gzip' or 'bzip2'), at most `limit` of them.

    Decompression stops at `limit`: data that would inflate past it (a few MB claiming 8^3 voxels and
    holding a GiB) is refused, not allocated. Fewer bytes are returned as they are (the caller checks).
    """
    import bz2
    import zlib

    def fresh():
        if kind == "bzip2":
            return bz2.BZ2Decompressor()
        return zlib.decompressobj(zlib.MAX_WBITS | (16 if kind == "gzip" else 32))

    out = bytearray()
    decompressor, pending = fresh(), b""
    try:
        while True:
            if not pending:
                pending = fp.read(_SLACK)
                if not pending:
                    break
            room = limit + 1 - len(out)
            if kind == "bzip2":
                out += decompressor.decompress(pending, max_length=room)
                pending = b""
                if decompressor.eof:
                    pending, decompressor = decompressor.unused_data, fresh()  # another stream may follow
            else:
                out += decompressor.decompress(pending, room)
                pending = decompressor.unconsumed_tail
                if decompressor.eof:
                    pending, decompressor = decompressor.unused_data, fresh()  # gzip members may follow
            if len(out) > limit:
                raise _fail(path, f"{what} inflates to more than the header claims",
                            f"more than {limit} bytes", f"{limit} bytes")
            if kind == "bzip2" and not pending and not decompressor.needs_input:
                out += decompressor.decompress(b"", max_length=limit + 1 - len(out))
                if len(out) > limit:
                    raise _fail(path, f"{what} inflates to more than the header claims",
                                f"more than {limit} bytes", f"{limit} bytes")
    except (zlib.error, OSError, EOFError, ValueError) as err:
        raise _fail(path, f"damaged compressed {what}", err, f"{kind}-compressed voxels") from err
    return bytes(out)
