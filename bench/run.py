"""`make bench`: run the benchmarks (all, or those named) in one scratch folder and publish their tables."""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import cluster
import memory
import orbit
import speed

# speed: scenes S1-S3 by stage, against the FFT lower bound and VTK; VTK missing only leaves its column
# cluster: a 36-frame orbit on 1 and 2 local Dask workers against the plain loop
BENCHMARKS = {"orbit": orbit.main, "memory": memory.main, "speed": speed.main, "cluster": cluster.main}

if __name__ == "__main__":
    names = sys.argv[1:] or list(BENCHMARKS)
    unknown = set(names) - set(BENCHMARKS)
    if unknown:
        sys.exit(f"bench: unknown benchmark(s) {', '.join(sorted(unknown))} (expected {', '.join(BENCHMARKS)})")
    with tempfile.TemporaryDirectory(prefix="fdrender-bench-") as work:
        for name in names:
            BENCHMARKS[name](Path(work))
