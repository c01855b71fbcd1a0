"""Shared by the benchmarks: the blob volumes and scene, timed fdrender runs, and markdown tables."""

from __future__ import annotations

import os
import platform
import re
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fdrender.io.phantoms import gaussian_blobs

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
FDRENDER = Path(sys.executable).with_name("fdrender")

# Soft: opacity per voxel unit stays low, so rays cross most of the volume (no early termination).
SCENE = """\
[volume]
path = "{volume}"

[camera]
azimuth = 0
elevation = 20

[render]
mode = "composite"
sampling_distance = 0.5
background = [0.0, 0.0, 0.0, 1.0]

[transfer_function]
points = [
  {{ value = 0.1, color = [0.2, 0.4, 1.0], opacity = 0.0 }},
  {{ value = 0.5, color = [1.0, 0.8, 0.5], opacity = 0.02 }},
  {{ value = 1.5, color = [1.0, 0.3, 0.1], opacity = 0.05 }},
]

[output]
path = "{output}"
"""


def blob_volume(n: int, work: Path) -> Path:
    """An n³ float32 .npy of 12 seeded Gaussian blobs, scaled with n so every size shows the same scene."""
    path = work / f"blobs{n}.npy"
    if not path.exists():
        rng = np.random.default_rng(3)
        blobs = [(rng.uniform(-0.3 * n, 0.3 * n, 3), rng.uniform(0.04 * n, 0.1 * n), rng.uniform(0.4, 1.0))
                 for _ in range(12)]
        np.save(path, gaussian_blobs((n, n, n), (1.0, 1.0, 1.0), blobs).astype(np.float32))
    return path


def write_scene(work: Path, volume: Path) -> Path:
    path = work / f"{volume.stem}.toml"
    path.write_text(SCENE.format(volume=volume, output=work / "out" / f"{volume.stem}.png"))
    return path


@dataclass(frozen=True)
class Run:
    """One fdrender process: wall time, peak RSS (all pages, and anonymous only; 0 if not sampled), and its
    -v timings."""

    wall: float
    max_rss: int
    max_anon: int
    prepared: float
    frame: float


def fdrender(*args: str, sample_memory: bool = False) -> Run:
    """Run `fdrender -v ARGS`, with its peak memory sampled from /proc if asked (else reported as 0).

    Not ru_maxrss: Linux carries it over from the parent across fork and exec, so a child of this
    process reports at least the RSS this process had when it spawned it (here up to 2 GiB).
    """
    started = time.perf_counter()
    proc = subprocess.Popen([str(FDRENDER), *args, "-v"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    peak = [0, 0]
    sampler = (threading.Thread(target=_sample_memory, args=(proc.pid, peak), daemon=True)
               if sample_memory else None)
    if sampler:
        sampler.start()
    stderr = proc.stderr.read().decode()
    _, status = os.waitpid(proc.pid, 0)
    wall = time.perf_counter() - started
    proc.returncode = os.waitstatus_to_exitcode(status)  # reaped here, so Popen must not wait again
    if sampler:
        sampler.join()
    if proc.returncode:
        raise RuntimeError(f"fdrender {' '.join(args)} failed ({proc.returncode}):\n{stderr}")
    prepared = float(re.search(r"prepared in ([\d.]+) s", stderr).group(1))
    frame = float(re.search(r"frame \d+: ([\d.]+) s", stderr).group(1))
    return Run(wall=wall, max_rss=peak[0], max_anon=peak[1], prepared=prepared, frame=frame)


def _sample_memory(pid: int, peak: list[int]) -> None:
    """[VmHWM, max RssAnon] every 10 ms. VmHWM is this process image's own peak RSS, which counts the
    mapped spectrum's file pages once read; RssAnon leaves them out."""
    status = Path(f"/proc/{pid}/status")
    while True:
        try:
            text = status.read_text()
        except OSError:
            return
        hwm, anon = (re.search(rf"{key}:\s+(\d+) kB", text) for key in ("VmHWM", "RssAnon"))
        if hwm is None or anon is None:  # a zombie: the process has exited
            return
        peak[0] = max(peak[0], int(hwm.group(1)) * 1024)
        peak[1] = max(peak[1], int(anon.group(1)) * 1024)
        time.sleep(0.01)


def python_time(code: str, repeat: int = 5) -> float:
    """Median wall time of `python -c CODE` in this interpreter's environment."""
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True)
        times.append(time.perf_counter() - started)
    return float(np.median(times))


def mib(n: float) -> str:
    return f"{n / 2**20:.0f} MiB"


def table(headers: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|:---|" + "---:|" * (len(headers) - 1)]
    return "\n".join(lines + ["| " + " | ".join(str(c) for c in row) + " |" for row in rows])


def publish(name: str, title: str, commands: list[str], body: str) -> None:
    """Print the report and write it to bench/results/NAME.md, with the commands that reproduce it."""
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip()
    machine = f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}, Python {platform.python_version()}"
    text = (f"# {title}\n\nReproduce:\n\n```sh\n" + "\n".join(commands) + "\n```\n\n"
            f"Measured {time.strftime('%Y-%m-%d')} at {commit} on {machine}.\n\n{body}\n")
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{name}.md").write_text(text)
