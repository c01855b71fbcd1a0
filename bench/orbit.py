"""Benchmark: a 256³ orbit as one fdrender process per frame, warm cache vs --no-cache, and the overhead."""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

import numpy as np
from _common import blob_volume, fdrender, publish, python_time, table, write_scene

SIZE = 256
FRAMES = 36
FEW_FRAMES = 12
BUDGET_S = 8 * 60  # for both orbits together; beyond it the orbit is cut to FEW_FRAMES


def orbit(scene: Path, frames: int, cache: list[str]) -> list:
    return [fdrender(str(scene), "--set", f"camera.azimuth={360 * f / frames:g}",
                     "-o", str(scene.parent / "out" / f"orbit_{f:02d}.png"), *cache)
            for f in range(frames)]


def main(work: Path) -> None:
    volume = blob_volume(SIZE, work)
    scene = write_scene(work, volume)
    warm = ["--cache-dir", str(work / "orbit-cache")]
    probe = [fdrender(str(scene), *warm) for _ in range(2)]  # the first fills the cache: untimed warm-up
    frames = FRAMES if 2 * FRAMES * probe[1].wall * 1.2 <= BUDGET_S else FEW_FRAMES
    runs = {"warm cache": orbit(scene, frames, warm), "--no-cache": orbit(scene, frames, ["--no-cache"])}

    rows = []
    for name, rs in runs.items():
        wall = np.array([r.wall for r in rs])
        frame = np.array([r.frame for r in rs])
        prepared = np.array([r.prepared for r in rs])
        rows.append([name, f"{wall.sum():.1f} s", f"{wall.mean():.2f} s", f"{frame.mean():.2f} s",
                     f"{prepared.mean():.2f} s", f"{(wall - frame).mean():.2f} s",
                     f"{100 * ((wall - frame) / wall).mean():.1f} %",
                     f"{100 * np.median((wall - frame) / wall):.1f} %"])
    orbit_table = table(["orbit", "total", "per invocation", "frame (-v)", "prepared (-v)", "overhead",
                         "overhead share (mean)", "(median)"], rows)

    warm_runs = runs["warm cache"]
    wall = float(np.median([r.wall for r in warm_runs]))
    frame = float(np.median([r.frame for r in warm_runs]))
    interpreter = python_time("pass")
    cli = python_time("import fdrender.cli")
    numeric = python_time("import fdrender.cli, fdrender.renderer.pipeline, fdrender.io.image")
    (entry,) = Path(warm[1]).glob("*.spectrum")
    key, load = _prepare_parts(volume, entry)
    prepared = float(np.median([r.prepared for r in warm_runs]))
    parts = [
        ("interpreter start (`python -c pass`)", interpreter),
        ("CLI imports (`import fdrender.cli`, less the above)", cli - interpreter),
        ("numeric stack (`import fdrender.renderer.pipeline, fdrender.io.image`, less the above)", numeric - cli),
        ("prepared (-v): sha256 of the volume file (cache key), about", key),
        ("prepared (-v): SHA-256 of the cache entry, about", load),
        ("prepared (-v): the rest", prepared - key - load),
        ("the rest: scene parsing, exit", wall - frame - numeric - prepared),
    ]
    breakdown = table(["overhead of a warm invocation (medians)", "time", "share of invocation"],
                      [[what, f"{t:.3f} s", f"{100 * t / wall:.1f} %"] for what, t in parts]
                      + [["**total outside the frame**", f"{wall - frame:.3f} s",
                          f"{100 * (wall - frame) / wall:.1f} %"],
                         ["frame (-v `frame 0:`)", f"{frame:.3f} s", f"{100 * frame / wall:.1f} %"]])
    cut = "" if frames == FRAMES else (f"\n\nCut to {frames} frames: {FRAMES} frames twice would have taken "
                                       f"more than {BUDGET_S // 60} minutes on this machine.")
    body = (f"{SIZE}³ float32 Gaussian blobs (.npy), composite, zoom 1, default image size, sampling_distance 0.5; "
            f"{frames} frames, one `fdrender` process each, azimuth 0..360°. The warm orbit follows one untimed "
            f"warm-up invocation that fills its own --cache-dir. Overhead = process wall time minus the frame "
            f"time `-v` prints (which includes writing the PNG).{cut}\n\n"
            f"{orbit_table}\n\nTarget: a warm-cache invocation spends under 10 % outside the frame.\n\n{breakdown}")
    publish("orbit", f"Orbit of {SIZE}³ as {frames} invocations",
            ["make bench", "# or just this table:", ".venv/bin/python bench/run.py orbit"], body)


def _prepare_parts(volume: Path, entry: Path, repeat: int = 5) -> tuple[float, float]:
    """Median times of what a warm prepare reads in full: the volume file (sha256, for the cache key) and
    the cache entry (SHA-256), both from the page cache, timed here rather than through fdrender's internals."""
    def median_time(work) -> float:
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            work()
            times.append(time.perf_counter() - t0)
        return float(np.median(times))

    return (median_time(lambda: hashlib.sha256(volume.read_bytes()).hexdigest()),
            median_time(lambda: hashlib.sha256(entry.read_bytes()).hexdigest()))
