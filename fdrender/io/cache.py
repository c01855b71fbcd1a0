"""The on-disk spectrum cache: conservative keys, atomic entries, integrity checks, a trust rule, info and clearing.

An entry is one file, `<key>.spectrum`: a magic string, the length of a JSON header, the header (padded so
the data is page aligned), then the spectrum's bytes in C order. The header holds the spectrum's layout,
what the entry was made from (its key material, which must hash to the entry's key) and a SHA-256 of
those two and the data. Entries are written to a temporary name, fsynced and renamed, so readers see a
whole entry or none; a lock file per key lets concurrent processes compute a spectrum once. An entry that
fails a check is reported, removed and recomputed, never rendered from.

Trust (docs/cache.md): a private cache folder must belong to the user and be writable by nobody else, or
it is refused (CacheError); a shared one (`shared=True`, $FDRENDER_CACHE_SHARED) trusts the folder's
group and refuses a folder every user can write. Files are opened with O_NOFOLLOW and must be regular
files; an entry is memory-mapped only when it belongs to the user and nobody else can write it (so no
one can truncate it under a render), else it is read into memory.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
import stat
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fdrender.backend import fft
from fdrender.config import available_memory
from fdrender.errors import CacheError, FdrenderWarning, VolumeError
from fdrender.renderer.spectrum import Spectrum
from fdrender.scene import Scene
from fdrender.version import __version__

FORMAT_VERSION = 2  # 2: SHA-256 instead of CRC-32, the key material checked against the key
# What the stored numbers mean: numpy's unnormalised rfftn over (z, y, x), half spectrum along x.
FFT_CONVENTION = "rfftn-zyx-half-x-unnormalised"
_MAGIC = b"FDRSPEC\x01"
_ALIGN = 4096
_CHUNK = 64 * 2**20
SUFFIX = ".spectrum"
# entries, wisdom and lock files: the user's alone, or readable by the shared folder's group
_PRIVATE_MODE, _SHARED_MODE = 0o600, 0o640
# FFTW wisdom is a few KiB of text; a larger file is not one fdrender wrote
_WISDOM_MAX = 16 * 2**20
# how long a render waits for another process computing the same spectrum before computing it itself
LOCK_TIMEOUT = 600.0
# A temporary file this old belongs to a writer that died (writing even 512^3 takes seconds).
_STALE_SECONDS = 3600
_OPEN_FLAGS = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)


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


def _file_digest(path: Path, allow_external_data: bool = False) -> str:
    """SHA-256 of the file; of a folder (a DICOM series), of its files' names and bytes in name order."""
    digest = hashlib.sha256()
    try:
        from fdrender.io import formats  # a detached header's data file is part of the volume

        with formats.external_data(allow_external_data):
            detached = [] if Path(path).is_dir() else formats.detached_files(path)
        files = (sorted(p for p in Path(path).iterdir() if p.is_file()) if Path(path).is_dir()
                 else [Path(path), *detached])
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
        source = {"file": str(volume.path),
                  "sha256": _file_digest(volume.path, getattr(volume, "allow_external_data", False))}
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
        # files left out make another volume; keys made before the option existed stay as they were
        **({"skip_unreadable": True} if getattr(volume, "skip_unreadable", False) else {}),
        "precision": scene.render.precision,
        # a measuring planner's spectrum differs in the last bits from an estimate plan's, which
        # deterministic mode needs (fdrender.backend.determinism); the estimate planner keeps the keys it had
        **({"planner": fft.PLANNER_EFFORT} if fft.PLANNER_EFFORT != "FFTW_ESTIMATE" else {}),
    }


def key_of(material: dict) -> str:
    return hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()[:32]


def shared_from_environment() -> bool:
    """$FDRENDER_CACHE_SHARED says the cache folder is shared by a trusted group (1, true, yes)."""
    return os.environ.get("FDRENDER_CACHE_SHARED", "").strip().lower() in ("1", "true", "yes", "on")


def _lock_timeout_from_environment() -> float:
    try:
        return float(os.environ.get("FDRENDER_CACHE_LOCK_TIMEOUT", LOCK_TIMEOUT))
    except ValueError:
        return LOCK_TIMEOUT


class _Refused(Exception):
    """A file of the cache that is not to be read: the reason, for the warning."""


def _open_regular(path: Path, *, mine_only: bool):
    """(binary file, its stat) of `path`, refusing what could hang, mislead or be swapped: a symbolic link
    (O_NOFOLLOW), a FIFO, device or folder (O_NONBLOCK, then a regular-file check), and with `mine_only`
    a file another user owns. FileNotFoundError when there is none."""
    try:
        fd = os.open(path, _OPEN_FLAGS)
    except OSError as err:
        if isinstance(err, FileNotFoundError | NotADirectoryError):
            raise
        if os.path.islink(path):
            raise _Refused("a symbolic link (expected a regular file)") from err
        raise _Refused(f"cannot be opened ({err.strerror or err})") from err
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        os.close(fd)
        raise _Refused(f"not a regular file (got mode {stat.filemode(info.st_mode)}; expected a regular file)")
    if mine_only and info.st_uid != os.geteuid():
        os.close(fd)
        raise _Refused(f"owned by another user (got uid {info.st_uid}; expected {os.geteuid()})")
    return os.fdopen(fd, "rb"), info


def _private(info: os.stat_result) -> bool:
    """The file is the user's and nobody else can write (so truncate) it."""
    return info.st_uid == os.geteuid() and not info.st_mode & 0o022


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
    """Spectra on disk in one directory, safe to share between concurrent processes.

    shared : the folder is shared by a trusted group (a cluster's): it may belong to another user and be
        writable by its group, and files are made readable by the group. None: $FDRENDER_CACHE_SHARED.
    lock_timeout : seconds to wait for another process's lock on a key before computing without it.
        None: $FDRENDER_CACHE_LOCK_TIMEOUT, else LOCK_TIMEOUT.
    """

    def __init__(self, directory: Path, *, shared: bool | None = None, lock_timeout: float | None = None):
        self.directory = Path(directory)
        self.shared = shared_from_environment() if shared is None else bool(shared)
        self.lock_timeout = _lock_timeout_from_environment() if lock_timeout is None else float(lock_timeout)

    @property
    def _mode(self) -> int:
        return _SHARED_MODE if self.shared else _PRIVATE_MODE

    def path(self, key: str) -> Path:
        return self.directory / f"{key}{SUFFIX}"

    def check_trusted(self) -> None:
        """Raise CacheError when the folder could be written by someone the cache must not trust.

        Private (the default): the folder belongs to the user and neither its group nor others may write
        it. Shared: anyone but every user may write it (its group is trusted). A folder that does not exist
        yet is fine (it is made the user's, 0700), as is a path that is not a folder (store warns).
        """
        try:
            info = os.stat(self.directory)
        except OSError:
            return
        if not stat.S_ISDIR(info.st_mode):
            return
        mode = stat.S_IMODE(info.st_mode)
        fix = (f"chmod go-w {self.directory}, use a cache folder of your own (--cache-dir), or set "
               "FDRENDER_CACHE_SHARED=1 if everyone who can write it is trusted")
        if self.shared:
            if mode & 0o002:
                raise CacheError(
                    f"{self.directory}: the shared spectrum cache folder is writable by every user (got mode "
                    f"{mode:04o}; expected a folder writable only by its owner and group, e.g. chmod o-w, "
                    "so that nobody outside the group can plant a spectrum)")
            return
        if info.st_uid != os.geteuid():
            raise CacheError(
                f"{self.directory}: the spectrum cache folder belongs to another user (got uid {info.st_uid}; "
                f"expected your own, {os.geteuid()}): its spectra could be anyone's; {fix}")
        if mode & 0o022:
            raise CacheError(
                f"{self.directory}: the spectrum cache folder is writable by other users (got mode {mode:04o}; "
                f"expected no group or other write permission): they could replace its spectra; {fix}")

    def _make_directory(self) -> None:
        self.directory.mkdir(parents=True, exist_ok=True, mode=0o770 if self.shared else 0o700)

    def load(self, key: str, material: dict | None = None) -> Spectrum | None:
        """The entry's spectrum, memory-mapped (read into memory when another user could change the file);
        None if there is none or it fails a check. `material`, when given, must be the one recorded.

        Raises CacheError when the folder is not to be trusted (check_trusted).
        """
        self.check_trusted()
        path = self.path(key)
        try:
            # one open file for the header, the size and the mapping: a concurrent rename cannot
            # pair one entry's header with another's data
            f, info = _open_regular(path, mine_only=not self.shared)
            with f:
                header, data_offset = _header_of(f)
                layout, material_recorded = header["layout"], header["material"]
                dtype = np.dtype(layout["dtype"])
                shape = tuple(int(n) for n in layout["data_shape"])
                if dtype.hasobject or any(n < 0 for n in shape):
                    raise ValueError(f"dtype {dtype}, data_shape {shape}")
                digest = str(header["sha256"])
                expected = data_offset + dtype.itemsize * int(np.prod(shape))
                if info.st_size != expected:
                    self._discard(path, f"truncated or overlong ({info.st_size} bytes; expected {expected})")
                    return None
                if _private(info):
                    data = np.memmap(f, dtype=dtype, mode="r", offset=data_offset, shape=shape)
                else:  # someone else could truncate a mapped file under the render (SIGBUS): a copy
                    if info.st_size - data_offset > available_memory():
                        raise _Refused(f"too large to read into memory ({info.st_size} bytes; another user's "
                                       "entry is read, not mapped)")
                    f.seek(data_offset)
                    data = np.fromfile(f, dtype=dtype, count=int(np.prod(shape))).reshape(shape)
                    data.flags.writeable = False
                    if data.size != int(np.prod(shape)):
                        raise ValueError("data cut short while reading")
        except (FileNotFoundError, NotADirectoryError):  # no entry, or no folder (store says why)
            return None
        except _Refused as err:
            self._discard(path, str(err))
            return None
        except (OSError, ValueError, KeyError, TypeError) as err:
            self._discard(path, f"unreadable header ({err})")
            return None
        if _digest(data, layout, material_recorded) != digest:
            del data
            self._discard(path, "checksum mismatch (corrupted data or header)")
            return None
        try:  # a whole entry (its digest matches) whose numbers would crash or misplace the render
            _check_layout(layout)
        except (ValueError, TypeError, KeyError) as err:
            del data
            self._discard(path, f"inconsistent layout ({err})")
            return None
        if not isinstance(material_recorded, dict) or key_of(material_recorded) != key or (
                material is not None and material_recorded != json.loads(json.dumps(material))):
            del data
            self._discard(path, "made from another volume or settings (its key material is not this key's)")
            return None
        if dtype != np.dtype(np.complex64 if material_recorded.get("precision") == "float32" else np.complex128):
            del data
            self._discard(path, f"inconsistent layout (dtype {dtype} is not the recorded precision's)")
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
        header = {"material": material, "created": time.time(), "sha256": _digest(data, layout, material),
                  "layout": layout}
        blob = json.dumps(header).encode()
        prefix = _MAGIC + len(blob).to_bytes(8, "little") + blob
        prefix += b"\0" * (-len(prefix) % _ALIGN)
        self.check_trusted()
        tmp = None
        try:
            self._make_directory()
            fd, tmp = tempfile.mkstemp(prefix=f".{key}.", suffix=".tmp", dir=self.directory)
            os.fchmod(fd, self._mode)  # 0600, or 0640 for the group of a shared cache: never others' to write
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
        """Hold the key's lock file, so concurrent processes compute a spectrum once (best effort).

        The lock file is opened without following a symbolic link and must be a regular file (else the
        render goes on without it, with a warning); it records who holds it. A lock held longer than
        `lock_timeout` seconds is given up on with a warning naming its holder, and the spectrum computed.
        """
        self.check_trusted()
        handle = None
        try:
            import fcntl

            self._make_directory()
            handle = self._open_lock(key)
            if handle is not None and not self._acquire(handle, fcntl, key):
                handle.close()
                handle = None
        except (OSError, ImportError):
            if handle is not None:
                handle.close()
            handle = None  # read-only or no flock: without a lock, renames still keep entries whole
        try:
            yield
        finally:
            if handle is not None:
                handle.close()

    def _open_lock(self, key: str):
        path = self.directory / f".{key}.lock"
        flags = os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
        try:
            fd = os.open(path, flags | os.O_RDWR, self._mode)
        except PermissionError:  # another member's lock in a shared folder: a read-only handle locks too
            fd = os.open(path, (flags & ~os.O_CREAT) | os.O_RDONLY)
        except OSError as err:
            why = "a symbolic link" if os.path.islink(path) else (err.strerror or str(err))
            _warn(f"{path}: cannot be used as a lock ({why}); computing without the lock")
            return None
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            os.close(fd)
            _warn(f"{path}: cannot be used as a lock (not a regular file); computing without the lock")
            return None
        return os.fdopen(fd, "r+b" if os.O_RDWR & _access_mode(fd) else "rb")

    def _acquire(self, handle, fcntl, key: str) -> bool:
        """Lock `handle`, waiting at most lock_timeout seconds; record the holder. False: given up."""
        deadline = time.monotonic() + self.lock_timeout
        while True:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    holder = _holder(handle)
                    _warn(f"{self.directory / f'.{key}.lock'}: held by {holder} for more than "
                          f"{self.lock_timeout:g} s; computing the spectrum without waiting for it")
                    return False
                time.sleep(min(0.05, max(0.0, deadline - time.monotonic())))
        with contextlib.suppress(OSError, ValueError):
            if handle.writable():
                handle.seek(0)
                handle.truncate()
                handle.write(f"pid {os.getpid()} on {socket.gethostname()} since {time.strftime('%H:%M:%S')}".encode())
                handle.flush()
        return True

    def entries(self) -> list[Entry]:
        """Every entry in the directory, oldest use first."""
        found = []
        for path in sorted(self.directory.glob(f"*{SUFFIX}")):
            try:
                info = path.lstat()
            except OSError:
                continue
            try:
                material = _read_header(path)[0]["material"]
            except (OSError, ValueError, KeyError, TypeError, _Refused):
                material = None
            if not isinstance(material, dict):  # a damaged header must still be listed and cleared
                material = None
            found.append(Entry(path=path, size=info.st_size, modified=info.st_mtime, material=material))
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
        """Give FFTW the plans this machine measured before, so plan time is paid once per machine.

        Only a regular file, not a link, FIFO or device, of at most 16 MiB (the user's own in a private cache).
        """
        self.check_trusted()
        try:
            f, info = _open_regular(self.wisdom_path, mine_only=not self.shared)
            with f:
                if info.st_size > _WISDOM_MAX:
                    raise _Refused(f"too large for FFTW wisdom (got {info.st_size} bytes; expected at most {_WISDOM_MAX})")
                blob = f.read(_WISDOM_MAX + 1)
        except _Refused as err:
            self._discard(self.wisdom_path, str(err), recomputing="the plans")
            return
        except OSError:
            return
        if len(blob) > _WISDOM_MAX or not fft.restore_wisdom(blob):
            self._discard(self.wisdom_path, "malformed FFTW wisdom", recomputing="the plans")

    def keep_wisdom(self) -> None:
        """Store FFTW's wisdom if it learnt something (atomically; a failure only costs plan time)."""
        blob = fft.wisdom()
        if len(blob) > _WISDOM_MAX:
            return
        with contextlib.suppress(OSError, _Refused):
            f, _ = _open_regular(self.wisdom_path, mine_only=not self.shared)
            with f:
                if f.read(_WISDOM_MAX + 1) == blob:
                    return
        try:
            self.check_trusted()
        except CacheError:
            return  # restore_wisdom said so
        tmp = None
        try:
            self._make_directory()
            fd, tmp = tempfile.mkstemp(prefix=".wisdom.", suffix=".tmp", dir=self.directory)
            os.fchmod(fd, self._mode)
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
    f, _ = _open_regular(path, mine_only=False)
    with f:
        return _header_of(f)


def _access_mode(fd: int) -> int:
    """The access mode an fd was opened with (O_RDONLY, O_WRONLY or O_RDWR)."""
    import fcntl

    return fcntl.fcntl(fd, fcntl.F_GETFL) & os.O_ACCMODE


def _holder(handle) -> str:
    """Who holds a lock, as its holder recorded it."""
    with contextlib.suppress(OSError, ValueError):
        handle.seek(0)
        text = handle.read(200).decode("utf-8", "replace").strip()
        if text:
            return " ".join(text.split())
    return "another process (it records no holder)"


def _check_layout(layout: dict) -> tuple[np.dtype, tuple[int, ...]]:
    """(dtype, data shape) of an entry's layout, refusing (ValueError) what would crash or misplace a render: a
    non-complex type, shapes that are not three positive integers, a half spectrum that is not the padded
    volume's, the original voxels not inside the padded volume."""
    dtype = np.dtype(layout["dtype"])
    if dtype.kind != "c" or not dtype.isnative:
        raise ValueError(f"dtype {dtype} (expected native complex)")
    shapes = {name: layout[name] for name in ("data_shape", "padded_shape", "offset", "shape")}
    for name, values in shapes.items():
        if not (isinstance(values, list) and len(values) == 3 and all(type(v) is int for v in values)
                and all(v >= (0 if name == "offset" else 1) for v in values)):
            raise ValueError(f"{name} {values!r}, expected three integers")
    pz, py, px = shapes["padded_shape"]
    if shapes["data_shape"] != [pz, py, px // 2 + 1]:
        raise ValueError(f"data_shape {shapes['data_shape']} is not the half spectrum of "
                         f"padded_shape {shapes['padded_shape']}")
    if any(o + n > p for o, n, p in zip(shapes["offset"], shapes["shape"], shapes["padded_shape"])):
        raise ValueError(f"offset {shapes['offset']} + shape {shapes['shape']} outside "
                         f"padded_shape {shapes['padded_shape']}")
    return dtype, tuple(shapes["data_shape"])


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


def _digest(data: np.ndarray, layout: dict, material: dict) -> str:
    """SHA-256 of the layout and material, then of the data: a flipped bit in the header's numbers (an offset
    2 -> 3 is still valid JSON) would otherwise render misplaced voxels without a warning. A cryptographic
    digest, not a keyed one: it finds damage; who may write an entry is the folder's trust rule."""
    described = json.dumps({"layout": layout, "material": material}, sort_keys=True).encode()
    digest = hashlib.sha256(described)
    flat = data.reshape(-1).view(np.uint8)
    for start in range(0, flat.size, _CHUNK):
        digest.update(flat[start:start + _CHUNK])
    return digest.hexdigest()
