"""Run settings that are not scene keys: sizes, the memory limit, and the environment they come from."""

from __future__ import annotations

import math
import os
import warnings

from fdrender.errors import FdrenderWarning

# The default pass rule of golden comparisons (fdrender.testing.compare; `fdrender diff`, `check`, fdrender.testing).
# Files of the same scene and version from different machines agree within this: FFTW's codelets and
# OpenBLAS's kernels differ between CPUs in the last bits of float32 frames (README "Using fdrender in CI").
RMS_TOLERANCE = 2e-5
MAX_TOLERANCE = 5e-4
# One step of an 8-bit PNG: a difference above it shows.
DEFAULT_THRESHOLD = 1 / 255


def available_memory() -> int:
    """Bytes the machine can give us now (MemAvailable), or a conservative 4 GiB if unknown."""
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 4 * 2**30


_UNITS = {"": 1, "B": 1, "K": 2**10, "KB": 10**3, "KIB": 2**10, "M": 2**20, "MB": 10**6, "MIB": 2**20,
          "G": 2**30, "GB": 10**9, "GIB": 2**30, "T": 2**40, "TB": 10**12, "TIB": 2**40}


def parse_size(text: str) -> int:
    """Bytes of a size such as '4GiB', '512M', '1.5GB' or '1000000'; ValueError if it is none."""
    stripped = text.strip().upper().replace(" ", "")
    number = stripped.rstrip("KMGTIB")
    unit = stripped[len(number):]
    try:
        value = float(number) * _UNITS[unit]
    except (ValueError, KeyError):
        raise ValueError(f"{text!r} is not a size (e.g. 4GiB, 512MiB, 2GB)") from None
    if not math.isfinite(value) or value < 1:
        raise ValueError(f"{text!r} is not a positive size of at least one byte")
    return int(value)


def format_size(n: float) -> str:
    """A byte count for people: '512 B', '3.0 MiB', '1.25 GiB'."""
    if n < 1024:
        return f"{n:.0f} B"
    for unit, scale in (("KiB", 2**10), ("MiB", 2**20), ("GiB", 2**30)):
        if n < 1024 * scale or unit == "GiB":
            return f"{n / scale:.{2 if unit == 'GiB' else 1}f} {unit}"
    raise AssertionError("unreachable")


def default_memory_limit() -> int:
    """FDRENDER_MEMORY_LIMIT if set (a bad value warns), else what the machine has available now."""
    value = os.environ.get("FDRENDER_MEMORY_LIMIT")
    if value:
        try:
            return parse_size(value)
        except ValueError as err:
            warnings.warn(f"FDRENDER_MEMORY_LIMIT: {err}; using the available memory", FdrenderWarning,
                          stacklevel=2)
    return available_memory()
