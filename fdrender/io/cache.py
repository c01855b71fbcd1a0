"""The on-disk spectrum cache: conservative keys, atomic entries, integrity checks, info and clearing.

An entry is one file, `<key>.spectrum`: a magic string, the length of a JSON header, the header (padded so
the data is page aligned), then the spectrum's bytes in C order. The header holds the spectrum's layout,
what the entry was made from and a CRC-32 of the data followed by those two. Entries are written to a
temporary name, fsynced and renamed, so readers see a whole entry or none; a lock file per key lets
concurrent processes compute a spectrum once. An entry that fails its checks is reported, removed and
recomputed, never rendered from.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import tempfile
import time
import warnings
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fdrender.backend import fft
from fdrender.errors import FdrenderWarning, VolumeError
from fdrender.renderer.spectrum import Spectrum
from fdrender.scene import Scene
from fdrender.version import __version__

FORMAT_VERSION = 1
# What the stored numbers mean: numpy's unnormalised rfftn over (z, y, x), half spectrum along x.
FFT_CONVENTION = "rfftn-zyx-half-x-unnormalised"
_MAGIC = b"FDRSPEC\x01"
_ALIGN = 4096
_CHUNK = 64 * 2**20
SUFFIX = ".spectrum"
_UMASK = os.umask(0)
os.umask(_UMASK)
_FILE_MODE = 0o666 & ~_UMASK
# A temporary file this old belongs to a writer that died (writing even 512^3 takes seconds).
_STALE_SECONDS = 3600


def default_directory() -> Path:
    """The platform's user cache directory for fdrender (~/.cache/fdrender on Linux)."""
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "fdrender"
    if os.name == "nt":
        return Path(os.environ.get("LOCALAPPDATA", Path.home() / "AppData" / "Local")) / "fdrender" / "Cache"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "fdrender"


def resolve_directory(option: Path | None) -> Path:
    """--cache-dir, else FDRENDER_CACHE_DIR, else the platform default."""
    if option is not None:
        return Path(option)
    from_env = os.environ.get("FDRENDER_CACHE_DIR")
    return Path(from_env) if from_env else default_directory()


def _file_digest(path: Path) -> str:
    """SHA-256 of the file; of a folder (a DICOM series), of its files' names and bytes in name order."""
    digest = hashlib.sha256()
    try:
        from fdrender.io import formats  # a detached header's data file is part of the volume

        files = (sorted(p for p in Path(path).iterdir() if p.is_file()) if Path(path).is_dir()
                 else [Path(path), *formats.detached_files(path)])
        for file in files:
            if file != Path(path):
                digest.update(file.name.encode() + b"\0")
            with open(file, "rb") as f:
                while chunk := f.read(_CHUNK):
                    digest.update(chunk)
    except OSError as err:
        raise VolumeError(f"{path}: cannot read the volume file ({err.strerror or err})") from err
    return digest.hexdigest()


def key_material(scene: Scene) -> dict:
    """Everything the spectrum depends on; when in doubt it is in here (a changed bit is a miss)."""
    volume = scene.volume
    if volume.path is not None:
        source = {"file": str(volume.path), "sha256": _file_digest(volume.path)}
    else:  # made by the code: the code's version stands for its bytes
        source = {"phantom": volume.phantom, "fdrender": __version__}
    return {
        "format": FORMAT_VERSION,
        "fft": FFT_CONVENTION,
        "source": source,
        "shape": volume.shape,
        "dtype": volume.dtype,
        "byte_order": volume.byte_order,
        "array": volume.array,
        "spacing": volume.spacing,
        "boundary": volume.boundary,
        "pad_value": volume.pad_value,
        "window": volume.window,
        "window_alpha": volume.window_alpha if volume.window == "tukey" else None,
        "index": volume.index,
        "nan": volume.nan,
        "precision": scene.render.precision,
        # a measuring planner's spectrum differs in the last bits from an estimate plan's, which
        # deterministic mode needs (fdrender.backend.determinism); the estimate planner keeps the keys it had
        **({"planner": fft.PLANNER_EFFORT} if fft.PLANNER_EFFORT != "FFTW_ESTIMATE" else {}),
    }


def key_of(material: dict) -> str:
    return hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()[:32]


@dataclass(frozen=True)
class Entry:
    """One cache entry as `cache info` shows it."""

    path: Path
    size: int
    modified: float
    material: dict | None  # None: the header could not be read


def _warn(message: str) -> None:
    warnings.warn(message, FdrenderWarning, stacklevel=3)


class SpectrumCache:
    """Spectra on disk in one directory, safe to share between concurrent processes."""

    def __init__(self, directory: Path):
        self.directory = Path(directory)

    def path(self, key: str) -> Path:
        return self.directory / f"{key}{SUFFIX}"

    def load(self, key: str) -> Spectrum | None:
        """The entry's spectrum, memory-mapped; None if there is none or it fails its checks."""
        path = self.path(key)
        try:
            # one open file for the header, the size and the mapping: a concurrent rename cannot
            # pair one entry's header with another's data
            with open(path, "rb") as f:
                header, data_offset = _header_of(f)
                layout, material = header["layout"], header["material"]
                dtype, shape = np.dtype(layout["dtype"]), tuple(int(n) for n in layout["data_shape"])
                crc = int(header["crc32"])
                expected = data_offset + dtype.itemsize * int(np.prod(shape))
                actual = os.fstat(f.fileno()).st_size
                if actual != expected:
                    self._discard(path, f"truncated or overlong ({actual} bytes; expected {expected})")
                    return None
                data = np.memmap(f, dtype=dtype, mode="r", offset=data_offset, shape=shape)
        except (FileNotFoundError, NotADirectoryError):  # no entry, or no folder (store says why)
            return None
        except (OSError, ValueError, KeyError, TypeError) as err:
            self._discard(path, f"unreadable header ({err})")
            return None
        if _checksum(data, layout, material) != crc:
            del data
            self._discard(path, "checksum mismatch (corrupted data or header)")
            return None
        with contextlib.suppress(OSError):
            os.utime(path)  # the last use orders `cache clear --max-size`
        return Spectrum(data=data, padded_shape=tuple(layout["padded_shape"]), offset=tuple(layout["offset"]),
                        shape=tuple(layout["shape"]))

    def store(self, key: str, spectrum: Spectrum, material: dict) -> bool:
        """Write the entry atomically; on failure (read-only, disk full) warn and return False."""
        data = np.ascontiguousarray(spectrum.data)
        layout = {"dtype": data.dtype.str, "data_shape": list(data.shape),
                  "padded_shape": list(spectrum.padded_shape), "offset": list(spectrum.offset),
                  "shape": list(spectrum.shape)}
        header = {"material": material, "created": time.time(), "crc32": _checksum(data, layout, material),
                  "layout": layout}
        blob = json.dumps(header).encode()
        prefix = _MAGIC + len(blob).to_bytes(8, "little") + blob
        prefix += b"\0" * (-len(prefix) % _ALIGN)
        tmp = None
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{key}.", suffix=".tmp", dir=self.directory)
            os.fchmod(fd, _FILE_MODE)  # mkstemp's 0600 would keep a shared cache from other users
            with os.fdopen(fd, "wb") as f:
                f.write(prefix)
                for start in range(0, data.size, max(1, _CHUNK // data.itemsize)):
                    f.write(data.reshape(-1)[start:start + _CHUNK // data.itemsize].tobytes())
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path(key))
            tmp = None
            return True
        except OSError as err:
            why = "not a directory" if self.directory.exists() and not self.directory.is_dir() else err.strerror
            _warn(f"cannot write the spectrum cache in {self.directory} ({why or err}); rendering without it")
            return False
        finally:
            if tmp is not None:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)

    @contextlib.contextmanager
    def lock(self, key: str):
        """Hold the key's lock file, so concurrent processes compute a spectrum once (best effort)."""
        handle = None
        try:
            import fcntl

            self.directory.mkdir(parents=True, exist_ok=True)
            handle = open(self.directory / f".{key}.lock", "a")
            fcntl.flock(handle, fcntl.LOCK_EX)
        except (OSError, ImportError):
            handle = None  # read-only or no flock: without a lock, renames still keep entries whole
        try:
            yield
        finally:
            if handle is not None:
                handle.close()

    def entries(self) -> list[Entry]:
        """Every entry in the directory, oldest use first."""
        found = []
        for path in sorted(self.directory.glob(f"*{SUFFIX}")):
            try:
                stat = path.stat()
            except OSError:
                continue
            try:
                material = _read_header(path)[0]["material"]
            except (OSError, ValueError, KeyError, TypeError):
                material = None
            if not isinstance(material, dict):  # a damaged header must still be listed and cleared
                material = None
            found.append(Entry(path=path, size=stat.st_size, modified=stat.st_mtime, material=material))
        return sorted(found, key=lambda e: e.modified)

    def clear(self, older_than: float | None = None, max_total: int | None = None) -> list[Entry]:
        """Remove entries: all, or those unused for `older_than` seconds, then the least recently used
        until the total is at most `max_total` bytes. Returns what was removed."""
        entries = self.entries()
        if older_than is None and max_total is None:
            doomed = entries
        else:
            now = time.time()
            doomed = [e for e in entries if older_than is not None and now - e.modified > older_than]
            kept = [e for e in entries if e not in doomed]
            total = sum(e.size for e in kept)
            for entry in kept:  # oldest use first
                if max_total is None or total <= max_total:
                    break
                doomed.append(entry)
                total -= entry.size
        removed = []
        for entry in doomed:
            try:
                entry.path.unlink()
            except FileNotFoundError:
                continue
            except OSError as err:
                _warn(f"{entry.path}: cannot remove ({err.strerror or err})")
                continue
            removed.append(entry)
            with contextlib.suppress(OSError):
                (self.directory / f".{entry.path.stem}.lock").unlink()
        # temporary files of writers that were killed: nobody renames them any more
        for leftover in self.directory.glob(".*.tmp"):
            with contextlib.suppress(OSError):
                if time.time() - leftover.stat().st_mtime > _STALE_SECONDS:
                    leftover.unlink()
        return removed

    @property
    def wisdom_path(self) -> Path:
        return self.directory / f"fftw-wisdom-{fft.PLANNER_EFFORT.lower()}.bin"

    def restore_wisdom(self) -> None:
        """Give FFTW the plans this machine measured before, so plan time is paid once per machine."""
        try:
            blob = self.wisdom_path.read_bytes()
        except OSError:
            return
        if not fft.restore_wisdom(blob):
            self._discard(self.wisdom_path, "malformed FFTW wisdom", recomputing="the plans")

    def keep_wisdom(self) -> None:
        """Store FFTW's wisdom if it learnt something (atomically; a failure only costs plan time)."""
        blob = fft.wisdom()
        with contextlib.suppress(OSError):
            if self.wisdom_path.read_bytes() == blob:
                return
        tmp = None
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=".wisdom.", suffix=".tmp", dir=self.directory)
            os.fchmod(fd, _FILE_MODE)
            with os.fdopen(fd, "wb") as f:
                f.write(blob)
            os.replace(tmp, self.wisdom_path)
            tmp = None
        except OSError:
            pass
        finally:
            if tmp is not None:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)

    def _discard(self, path: Path, why: str, recomputing: str = "the spectrum") -> None:
        _warn(f"{path}: {why}; recomputing {recomputing}")
        with contextlib.suppress(OSError):
            path.unlink()


def _read_header(path: Path) -> tuple[dict, int]:
    with open(path, "rb") as f:
        return _header_of(f)


def _header_of(f) -> tuple[dict, int]:
    """(header, offset of the data) of an open entry."""
    start = f.read(len(_MAGIC) + 8)
    if len(start) < len(_MAGIC) + 8 or start[: len(_MAGIC)] != _MAGIC:
        raise ValueError("not an fdrender spectrum")
    length = int.from_bytes(start[len(_MAGIC):], "little")
    if length > 2**24:
        raise ValueError("header length out of range")
    blob = f.read(length)
    if len(blob) != length:
        raise ValueError("header cut short")
    try:
        header = json.loads(blob)
    except json.JSONDecodeError as err:
        raise ValueError(f"header is not JSON: {err}") from err
    offset = len(_MAGIC) + 8 + length
    return header, offset + (-offset % _ALIGN)


def _checksum(data: np.ndarray, layout: dict, material: dict) -> int:
    """CRC-32 of the data, then of the layout and material: a flipped bit in the header's numbers (an
    offset 2 -> 3 is still valid JSON) would otherwise render misplaced voxels without a warning."""
    described = json.dumps({"layout": layout, "material": material}, sort_keys=True).encode()
    return zlib.crc32(described, _crc32(data))


def _crc32(data: np.ndarray) -> int:
    flat = data.reshape(-1).view(np.uint8)
    crc = 0
    for start in range(0, flat.size, _CHUNK):
        crc = zlib.crc32(flat[start:start + _CHUNK], crc)
    return crc
