"""Benchmark: seconds per frame of scenes S1-S3 and the CT head, split by stage, against the frame's FFT
lower bound and VTK's CPU ray caster.

Each scene runs in its own process (its peak RSS is that process's VmHWM), fdrender and VTK apart, both kept
running while the parent alternates their frames azimuth by azimuth (measure_paired). The stages are timed by wrapping the library's module functions in the benchmark process; the library is
not edited. Run one scene quickly with `python bench/speed.py --scene S1 --frames 3`.
"""

from __future__ import annotations

import os

# pyFFTW's OpenMP spin-waits by default (docs/design.md §3); fdrender.backend.fft sets this too, but only once imported.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from collections import Counter, defaultdict  # noqa: E402
from dataclasses import dataclass, replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _common and vtk_raycast, run as a script or imported

from _common import blob_volume, publish, table  # noqa: E402

from fdrender.backend import fft, heap
from fdrender.io import phantoms
from fdrender.renderer import fourier, modes, pipeline, skip  # noqa: E402
from fdrender.renderer import warp as warp_module  # noqa: E402
from fdrender.renderer.modes import iso as iso_mode  # noqa: E402
from fdrender.run.prepare import prepare
from fdrender.scene import CameraSpec, LightingSpec, RenderSpec, Scene, TFPoint, TransferFunction  # noqa: E402

ELEVATION = 20.0
FIRST_AZIMUTH = 30.0
# One orbit frame costs 1-2 s (S1), ~25 s (S2), ~80 s (S3) on the 2-core machine: the slow ones get fewer.
DEFAULT_FRAMES = {"S1": 8, "S2": 5, "S3": 3, "CT": 3}
FFT_REPEATS = 12  # standalone calls timed per FFT shape for the lower bound (their median, times the count)
# The frame's thread: these and "rest" add up to the frame. Compositing runs in pipeline's worker thread
# beside them (OVERLAPPED); the frame's thread waits for it only where it is behind ("waiting").
STAGES = ("k-resampling", "2D inverse FFTs", "phase/zoom", "waiting for compositing", "warp")
OVERLAPPED = ("compositing",)


@dataclass(frozen=True)
class SpeedScene:
    """One benchmark scene: the volume (n³, made by the code) and what the issue fixes about the view."""

    name: str
    what: str
    n: int
    size: int  # image W = H
    zoom: float
    sampling_distance: float
    mode: str
    shading: bool
    points: tuple[TFPoint, ...]  # composite: the transfer function; iso: the VTK stand-in (see vtk_points)
    iso_value: float | None = None

    def volume(self, work: Path, n: int | None = None) -> np.ndarray:
        n = n or self.n
        if self.name == "S2":
            return np.load(blob_volume(n, work))
        return phantoms.marschner_lobb((n, n, n)).astype(np.float32)

    def scene(self, size: int | None = None) -> Scene:
        size = size or self.size
        render = RenderSpec(mode=self.mode, sampling_distance=self.sampling_distance, shading=self.shading,
                            iso_value=self.iso_value, background=(0.0, 0.0, 0.0, 1.0))
        tf = TransferFunction(points=() if self.mode == "iso" else self.points)
        return Scene(camera=CameraSpec(azimuth=FIRST_AZIMUTH, elevation=ELEVATION, zoom=self.zoom, size=(size, size)),
                     render=render, transfer_function=tf)

    def vtk_points(self) -> list[tuple[float, tuple[float, float, float], float]]:
        return [(p.value, p.color, p.opacity) for p in self.points]

    spacing = (1.0, 1.0, 1.0)

    def vtk_volume(self, work: Path) -> np.ndarray:
        return self.volume(work)


@dataclass(frozen=True)
class FileScene:
    """A benchmark scene read from a scene file of the repository (its volume from a package: `make data`), at the
    benchmark's image size, zoom, sampling distance and orbit; the rest (transfer function, shading, crop and clip)
    the file's."""

    name: str
    what: str
    path: Path
    size: int
    zoom: float
    sampling_distance: float
    mode: str = "composite"

    def scene(self, size: int | None = None) -> Scene:
        from fdrender.run.load import load_scene  # noqa: PLC0415

        size = size or self.size
        return load_scene(self.path, [f"render.sampling_distance={self.sampling_distance}",
                                      f"camera.size=[{size}, {size}]", f"camera.zoom={self.zoom}",
                                      f"camera.azimuth={FIRST_AZIMUTH}", f"camera.elevation={ELEVATION}",
                                      "render.background=[0, 0, 0, 1]"])

    @property
    def shading(self) -> bool:
        return self.scene().render.shading

    @property
    def spacing(self) -> tuple[float, float, float]:
        return self.scene().volume.spacing

    def volume(self, work: Path, n: int | None = None) -> np.ndarray:
        from fdrender.io.volume import load_volume  # noqa: PLC0415

        return np.asarray(load_volume(self.scene().volume), dtype=np.float32)

    def vtk_volume(self, work: Path) -> np.ndarray:
        """The volume with what the scene's crop box and clip planes cut away set to its pad value (air), so that
        VTK, which is given neither, shows the same part of it."""
        from fdrender.renderer import view  # noqa: PLC0415

        scene, volume = self.scene(), self.volume(work)
        nz, ny, nx = volume.shape
        region = view.kept_region(scene.volume.crop, scene.render.clip, (nx, ny, nz), scene.volume.spacing)
        z, y, x = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
        index = (x, y, z)
        kept = np.ones(volume.shape, dtype=bool)
        for axis in range(3):
            kept &= (index[axis] >= region.low[axis]) & (index[axis] <= region.high[axis])
        for normal, c in region.planes:
            kept &= normal[0] * x + normal[1] * y + normal[2] * z >= c
        return np.where(kept, volume, np.float32(scene.volume.pad_value))

    def vtk_points(self) -> list[tuple[float, tuple[float, float, float], float]]:
        return [(p.value, p.color, p.opacity) for p in self.scene().transfer_function.points]


# S1: a soft shell around rho_ml = 0.5 (the surface of the paper's Figure 7, semi-transparent): about 0.1 of
# the light gets through 175 voxel units of rays, so no ray terminates early.
_ML_SOFT = (TFPoint(0.25, (0.15, 0.35, 0.9), 0.0), TFPoint(0.5, (1.0, 0.9, 0.6), 0.03),
            TFPoint(0.75, (0.9, 0.3, 0.1), 0.0))
# S2: bench/_common's soft blob transfer function (the orbit and memory benchmarks use it too).
_BLOBS_SOFT = (TFPoint(0.1, (0.2, 0.4, 1.0), 0.0), TFPoint(0.5, (1.0, 0.8, 0.5), 0.02),
               TFPoint(1.5, (1.0, 0.3, 0.1), 0.05))
# S3 for VTK, whose fixed-point ray caster has no iso blend mode: an opaque white step at the iso value.
_ISO_STEP = (TFPoint(0.0, (1.0, 1.0, 1.0), 0.0), TFPoint(0.499, (1.0, 1.0, 1.0), 0.0),
             TFPoint(0.5, (1.0, 1.0, 1.0), 1.0), TFPoint(1.0, (1.0, 1.0, 1.0), 1.0))

SCENES = {s.name: s for s in (
    SpeedScene("S1", "128³ Marschner-Lobb, 256², zoom 2, sampling 0.25, composite", 128, 256, 2.0, 0.25,
               "composite", False, _ML_SOFT),
    SpeedScene("S2", "256³ Gaussian blobs, 512², zoom 2, sampling 0.5, composite, shaded", 256, 512, 2.0, 0.5,
               "composite", True, _BLOBS_SOFT),
    SpeedScene("S3", "128³ Marschner-Lobb, 1024², zoom 8, sampling 0.1, iso 0.5", 128, 1024, 8.0, 0.1,
               "iso", True, _ISO_STEP, iso_value=0.5),
    # the box's diagonal (383 mm, 400 voxel units) fits 512 pixels at zoom 1.25 from every azimuth
    FileScene("CT", "CT head (scenes/ct_head_bone.toml, 256×256×108), 512², zoom 1.25, sampling 0.5, ct-bone, shaded",
              Path(__file__).resolve().parent.parent / "scenes" / "ct_head_bone.toml", 512, 1.25, 0.5),
)}


def orbit_azimuths(frames: int) -> list[float]:
    """The orbit's azimuths; the first is the first frame's view, so first and warm frames can be compared."""
    return [FIRST_AZIMUTH + 360.0 * f / frames for f in range(frames)]


# --- timing the stages -------------------------------------------------------------------------------


class StageTimer:
    """Exclusive seconds per stage: a wrapped call nested in another (irfft2 inside fourier_zoom_shift,
    warp inside warp_surface) is taken out of the outer one's time, so the stages add up without overlap.
    Nesting is followed per thread: compositing runs in pipeline's worker thread, beside the others."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.ffts: Counter = Counter()  # (input shape, dtype, output shape) -> calls
        self.row_ffts: Counter = Counter()  # fft.irfft2_rows' (input shape, dtype, M_j) -> calls; ("rows", ...) -> rows
        self.samples = 0  # handed to modes.accumulate (the compositing stage's ns per sample)
        self.compositing_cpu = 0.0  # the compositing stage's CPU seconds (its thread's; a loaded machine's wall
        # clock counts the time other processes hold the core)
        self._local = threading.local()
        self._lock = threading.Lock()

    def reset(self) -> None:
        self.seconds.clear()
        self.ffts.clear()
        self.row_ffts.clear()
        self.samples = 0
        self.compositing_cpu = 0.0

    def wrap(self, stage: str, function):
        @functools.wraps(function)
        def timed(*args, **kwargs):
            inner = self._local.__dict__.setdefault("inner", [])
            inner.append(0.0)
            if stage == "compositing":  # modes.accumulate(acc, values, ...)
                with self._lock:
                    self.samples += int(np.size(args[1]))
            cpu = time.thread_time() if stage == "compositing" else 0.0
            started = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - started
                if stage == "compositing":
                    with self._lock:
                        self.compositing_cpu += time.thread_time() - cpu
                with self._lock:
                    self.seconds[stage] += elapsed - inner.pop()
                if inner:
                    inner[-1] += elapsed
        return timed

    def wrap_fft(self, function):
        timed = self.wrap("2D inverse FFTs", function)

        @functools.wraps(function)
        def counted(spectra, shape, **kwargs):
            with self._lock:
                self.ffts[(tuple(spectra.shape), spectra.dtype.str, tuple(int(s) for s in shape))] += 1
            return timed(spectra, shape, **kwargs)
        return counted

    def wrap_fft_rows(self, function):
        """fft.irfft2_rows (the pruned inverse of skipping frames): timed with the 2D inverse FFTs, its calls and
        rows counted per shape."""
        timed = self.wrap("2D inverse FFTs", function)

        @functools.wraps(function)
        def counted(spectra, m_j, slices, rows, out):
            key = (tuple(spectra.shape), spectra.dtype.str, int(m_j))
            with self._lock:
                self.row_ffts[key] += 1
                self.row_ffts[("rows", *key)] += len(rows)
            return timed(spectra, m_j, slices, rows, out)
        return counted


# Where the stages are looked up when a frame runs: the fourier method calls fourier.*, the pipeline
# modes.accumulate, the modes warp.warp and warp.warp_surface, all through their modules (warp_surface calls
# warp.warp through its own module).
_PATCHES = ((fourier, "fourier_resample_axis", "k-resampling"), (fourier, "fourier_zoom_shift", "phase/zoom"),
            (fourier, "fourier_zoom_shift_rows", "phase/zoom"),
            (modes, "accumulate", "compositing"), (pipeline._Compositor, "_wait", "waiting for compositing"),
            (warp_module, "warp_surface", "warp"), (warp_module, "warp", "warp"),
            (iso_mode, "_refine", "warp"))  # iso's final stage: each pixel's own ray solved instead of a warp


@contextlib.contextmanager
def instrumented(timer: StageTimer):
    """Install the timers for the duration, and put the library's functions back after."""
    saved = [(module, name, getattr(module, name)) for module, name, _ in _PATCHES] + [
        (fft, "irfft2", fft.irfft2), (fft, "irfft2_rows", fft.irfft2_rows)]
    try:
        for module, name, stage in _PATCHES:
            setattr(module, name, timer.wrap(stage, getattr(module, name)))
        fft.irfft2 = timer.wrap_fft(fft.irfft2)
        fft.irfft2_rows = timer.wrap_fft_rows(fft.irfft2_rows)
        yield timer
    finally:
        for module, name, function in saved:
            setattr(module, name, function)


@dataclass(frozen=True)
class FrameTiming:
    seconds: float
    stages: dict[str, float]  # STAGES, and "rest" = seconds - their sum
    ffts: dict[tuple, int]
    samples: int = 0  # composited
    row_ffts: dict | None = None  # fft.irfft2_rows: (shape, dtype, M_j) -> calls, ("rows", ...) -> rows
    compositing_cpu: float = 0.0  # seconds


def timed_frame(prepared, scene: Scene, camera: CameraSpec, timer: StageTimer):
    """Render one frame with the stage timers installed: (FrameTiming, the frame)."""
    timer.reset()
    with instrumented(timer):
        started = time.perf_counter()
        frame = pipeline.render_frame(prepared, scene, camera)
        seconds = time.perf_counter() - started
    stages = {stage: timer.seconds.get(stage, 0.0) for stage in STAGES}
    stages["rest"] = seconds - sum(stages.values())
    stages.update({stage: timer.seconds.get(stage, 0.0) for stage in OVERLAPPED})
    return FrameTiming(seconds=seconds, stages=stages, ffts=dict(timer.ffts), samples=timer.samples,
                       compositing_cpu=timer.compositing_cpu, row_ffts=dict(timer.row_ffts)), frame


def fft_call_seconds(shapes, repeats: int = FFT_REPEATS) -> dict[tuple, float]:
    """Median seconds of one fft.irfft2 call on zeros of each (input shape, dtype, output shape), plan warm."""
    seconds = {}
    for key in shapes:
        in_shape, dtype, out_shape = key
        zeros = np.zeros(in_shape, dtype=np.dtype(dtype))
        fft.irfft2(zeros, out_shape)  # the plan (and its buffers) made and touched once
        times = []
        for _ in range(repeats):
            started = time.perf_counter()
            fft.irfft2(zeros, out_shape)
            times.append(time.perf_counter() - started)
        seconds[key] = float(np.median(times))
    return seconds


def lower_bound(ffts: dict[tuple, int], per_call: dict[tuple, float], row_ffts: dict | None = None,
                per_row_call: dict[tuple, tuple[float, float]] | None = None) -> float:
    """Seconds the frame's inverse FFTs alone take: its calls, each at the standalone time of its shape; a pruned
    call (fft.irfft2_rows) at its shape's time with no rows plus its share of the time with every row."""
    bound = sum(count * per_call[key] for key, count in ffts.items())
    for key, calls in (row_ffts or {}).items():
        if key[0] != "rows":
            none, every = per_row_call[key]
            shape = key[0]
            bound += calls * none + row_ffts[("rows", *key)] * (every - none) / (shape[0] * shape[1])
    return bound


def row_call_seconds(keys, repeats: int = FFT_REPEATS) -> dict[tuple, tuple[float, float]]:
    """Median seconds of one fft.irfft2_rows call of each (input shape, dtype, M_j) on zeros, with no rows and with
    every row, plan warm."""
    seconds = {}
    for key in keys:
        shape, dtype, m_j = key
        zeros = np.zeros(shape, dtype=np.dtype(dtype))
        out = np.empty((shape[0], shape[1], m_j), dtype=np.finfo(np.dtype(dtype)).dtype)
        times = []
        for rows in (0, shape[0] * shape[1]):
            slices = np.repeat(np.arange(shape[0]), shape[1])[:rows]
            index = np.tile(np.arange(shape[1]), shape[0])[:rows]
            fft.irfft2_rows(zeros, m_j, slices, index, out)
            runs = []
            for _ in range(repeats):
                started = time.perf_counter()
                fft.irfft2_rows(zeros, m_j, slices, index, out)
                runs.append(time.perf_counter() - started)
            times.append(float(np.median(runs)))
        seconds[key] = tuple(times)
    return seconds


def peak_rss() -> int:
    """This process's peak resident set (VmHWM), in bytes: its own, unlike a child's ru_maxrss, which Linux
    carries over from the parent across fork and exec."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    return 0


# --- one scene, in its own process ---------------------------------------------------------------------


def measure_fdrender(spec: SpeedScene, frames: int, work: Path, png: Path | None = None, n: int | None = None,
                     size: int | None = None) -> dict:
    """Prepare once, the first frame (FFTW planning included), then the orbit with the spectrum warm; the
    lower bound of each orbit frame from FFTs timed standalone afterwards. n, size: a smaller volume and
    image (tests)."""
    orbit = FdrenderOrbit(spec, work, png, n, size)
    for azimuth in orbit_azimuths(frames):
        orbit.frame(azimuth)
    return orbit.close()


class FdrenderOrbit:
    """One scene prepared and its first frame rendered, then orbit frames one azimuth at a time (so that VTK's can
    be timed between them): frame(azimuth) -> seconds, close() -> the measurements (measure_fdrender's)."""

    def __init__(self, spec: SpeedScene, work: Path, png: Path | None = None, n: int | None = None,
                 size: int | None = None):
        self.spec = spec
        self.scene, volume = spec.scene(size), spec.volume(work, n)
        started = time.perf_counter()
        self.prepared = prepare(self.scene, volume)
        self.prepare_seconds = time.perf_counter() - started
        self.timer = StageTimer()
        self.first, image = timed_frame(self.prepared, self.scene, self.scene.camera, self.timer)
        if png is not None:
            from fdrender.io.image import write_frame  # noqa: PLC0415 - only when a picture is asked for

            write_frame(png, image)
        skip.COUNTS.update(dict.fromkeys(skip.COUNTS, 0))
        self.orbit: list[FrameTiming] = []

    def frame(self, azimuth: float) -> float:
        timing = timed_frame(self.prepared, self.scene, replace(self.scene.camera, azimuth=azimuth), self.timer)[0]
        self.orbit.append(timing)
        return timing.seconds

    def close(self) -> dict:
        orbit, prepared = self.orbit, self.prepared
        rows = {key: value / max(1, len(orbit)) for key, value in skip.COUNTS.items()}  # per orbit frame
        plan = pipeline.frame_plan(prepared, self.scene, self.scene.camera)  # the first view's sizes, for the report
        per_call = fft_call_seconds({key for timing in orbit for key in timing.ffts})
        per_row_call = row_call_seconds({key for timing in orbit for key in timing.row_ffts or {} if key[0] != "rows"})
        return {
            "scene": self.spec.name, "prepare": self.prepare_seconds, "first": self.first.seconds,
            "frames": [t.seconds for t in orbit], "stages": [t.stages for t in orbit],
            "lower_bounds": [lower_bound(t.ffts, per_call, t.row_ffts, per_row_call) for t in orbit],
            "fft_calls": [sum(t.ffts.values()) + sum(c for k, c in (t.row_ffts or {}).items() if k[0] != "rows")
                          for t in orbit], "samples": [t.samples for t in orbit],
            "compositing_cpu": [t.compositing_cpu for t in orbit],
            "fft_shapes": sorted({f"{k[2][0]}x{k[2][1]} (batch {k[0][0]})" for t in orbit for k in t.ffts}
                                 | {f"{k[0][1]}x{k[2]} rows (batch {k[0][0]})" for t in orbit for k in t.row_ffts or {}
                                    if k[0] != "rows"}),
            "intermediate": [grid.count for grid in plan.grids], "slices": len(plan.positions),
            "padded_shape": list(prepared.spectrum.padded_shape),
            "peak_rss": peak_rss(), "threads": fft.THREADS, "skip": skip.MODE, "rows": rows,
        }


def measure_vtk(spec: SpeedScene, frames: int, work: Path, png: Path | None = None) -> dict:
    """VTK's fixed-point ray caster on the same volume, image size, zoom and sample distance."""
    orbit = vtk_orbit(spec, work, png)
    if isinstance(orbit, dict):
        return orbit
    seconds = [orbit.frame(azimuth) for azimuth in orbit_azimuths(frames)]
    return {"scene": spec.name, "seconds": seconds, **orbit.close(), "peak_rss": peak_rss()}


def vtk_orbit(spec: SpeedScene, work: Path, png: Path | None = None):
    """vtk_raycast.Orbit set up on the scene (warmed up at the orbit's first azimuth; its first timed frame saved to
    `png`), or {"scene", "unavailable": why} where VTK cannot render here."""
    import vtk_raycast  # noqa: PLC0415 - vtk is a benchmark-only dependency, and only this process loads it

    reason = vtk_raycast.available()
    if reason is not None:
        return {"scene": spec.name, "unavailable": reason}
    lighting = LightingSpec()
    return vtk_raycast.Orbit(
        spec.vtk_volume(work), spec.spacing, (spec.size, spec.size), spec.zoom, spec.sampling_distance,
        spec.vtk_points(), spec.shading,
        {"ambient": lighting.ambient, "diffuse": lighting.diffuse, "specular": lighting.specular,
         "shininess": lighting.shininess}, FIRST_AZIMUTH, ELEVATION, str(png) if png else None)


# Lines of the serving children's protocol on stdout start with this (anything else a library prints is not theirs).
_SAID = "@@ "


def serve(engine: str, spec: SpeedScene, work: Path, png_dir: Path | None) -> None:
    """A child that sets the scene up on one engine, says so, then renders one frame per "frame AZIMUTH" line on
    stdin (answering its seconds) until "done", when it answers its measurements: the parent alternates the two
    engines' frames, so that both see the same machine (measure)."""
    png = png_dir / f"speed_{spec.name}_{engine}.png" if png_dir else None

    def say(message: dict) -> None:
        print(_SAID + json.dumps(message), flush=True)

    if engine == "fdrender":
        orbit = FdrenderOrbit(spec, work, png)
    else:
        orbit = vtk_orbit(spec, work, png)
        if isinstance(orbit, dict):
            say(orbit)
            return
    say({"ready": True})
    for line in sys.stdin:
        command, *rest = line.split()
        if command == "done":
            break
        say({"seconds": orbit.frame(float(rest[0]))})
    if engine == "fdrender":
        say(orbit.close())
    else:
        say({"scene": spec.name, **orbit.close(), "peak_rss": peak_rss()})


class _Served:
    """The parent's end of one serving child."""

    def __init__(self, engine: str, name: str, work: Path, png_dir: Path | None):
        command = [sys.executable, __file__, "--serve", engine, "--scene", name, "--work", str(work)] + (
            ["--png-dir", str(png_dir)] if png_dir else [])
        self.name = name
        self.errors = tempfile.TemporaryFile(mode="w+")  # a file, not a pipe: a chatty child cannot fill it and stall
        self.proc = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.errors,
                                     text=True)

    def answer(self) -> dict:
        for line in self.proc.stdout:
            if line.startswith(_SAID):
                return json.loads(line[len(_SAID):])
        self.proc.wait()
        self.errors.seek(0)
        last = (self.errors.read().strip().splitlines() or ["no message"])[-1]
        return {"scene": self.name, "unavailable": f"exit status {self.proc.returncode}: {last}"}

    def ask(self, line: str) -> dict:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return self.answer()

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.proc.stdin.close()
        self.proc.wait()
        self.errors.close()


def measure_paired(name: str, frames: int, work: Path, png_dir: Path | None) -> tuple[dict, dict]:
    """fdrender and VTK on one scene, each in its own serving child, their frames alternated azimuth by azimuth
    (which goes first alternating too): (fdrender's measurements, VTK's), VTK's with the paired ratios."""
    fd_child = _Served("fdrender", name, work, png_dir)
    ready = fd_child.answer()
    if "unavailable" in ready:
        fd_child.close()
        return ready, None
    vt_child = _Served("vtk", name, work, png_dir)
    vt_ready = vt_child.answer()
    if "unavailable" in vt_ready:
        vt_child.close()
        vt_child = None
    paired: list[tuple[float, float]] = []
    for n, azimuth in enumerate(orbit_azimuths(frames)):
        if vt_child is None:
            fd_child.ask(f"frame {azimuth!r}")
            continue
        order = (fd_child, vt_child) if n % 2 == 0 else (vt_child, fd_child)
        answers = {child: child.ask(f"frame {azimuth!r}") for child in order}
        if "seconds" not in answers[fd_child]:  # it failed: what it said
            for child in order:
                child.close()
            return answers[fd_child], None
        if "seconds" not in answers[vt_child]:  # VTK failed: fdrender's orbit goes on alone
            vt_child.close()
            vt_child, vt_ready = None, answers[vt_child]
            continue
        paired.append((answers[fd_child]["seconds"], answers[vt_child]["seconds"]))
    fd = fd_child.ask("done")
    fd_child.close()
    if vt_child is None:
        return fd, vt_ready
    vt = vt_child.ask("done")
    vt_child.close()
    vt["seconds"] = [v for _, v in paired]
    vt["paired_ratios"] = [f / v for f, v in paired]
    return fd, vt


def run_child(engine: str, name: str, frames: int, work: Path, png_dir: Path | None,
              skipping: str = skip.MODE) -> dict:
    """Run one scene on one engine in a fresh interpreter; its JSON, or {"unavailable": why} if it failed."""
    command = [sys.executable, __file__, "--child", engine, "--scene", name, "--frames", str(frames),
               "--work", str(work), "--skip", skipping] + (["--png-dir", str(png_dir)] if png_dir else [])
    proc = subprocess.run(command, capture_output=True, text=True)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["no message"])[-1]
        return {"scene": name, "unavailable": f"exit status {proc.returncode}: {last}"}
    return json.loads(proc.stdout.strip().splitlines()[-1])


# --- the report ------------------------------------------------------------------------------------


def _s(seconds: float) -> str:
    return f"{seconds:.3f} s" if seconds < 10 else f"{seconds:.1f} s"


def _mib(n: float) -> str:
    return f"{n / 2**20:.0f} MiB"


def summarize(fd: dict, vt: dict | None) -> dict:
    """Medians of the orbit: frame, lower bound and their ratio; the mean split over the orbit frames."""
    frame = float(np.median(fd["frames"]))
    bound = float(np.median(fd["lower_bounds"]))
    split = {stage: float(np.mean([s[stage] for s in fd["stages"]])) for stage in (*STAGES, "rest", *OVERLAPPED)}
    out = {"frame": frame, "bound": bound, "ratio": frame / bound if bound > 0 else float("inf"), "split": split,
           "mean_frame": float(np.mean(fd["frames"]))}
    if vt is not None and "seconds" in vt:
        out["vtk"] = float(np.median(vt["seconds"]))
        # the azimuths' own ratios where the frames were paired (measure_paired), else the medians'
        ratios = vt.get("paired_ratios")
        out["vtk_ratio"] = float(np.median(ratios)) if ratios else frame / out["vtk"]
    return out


def _spread(ratios: list[float] | None) -> str:
    """The paired ratios' range, " (min–max)", where there are several."""
    return f" ({min(ratios):.2f}–{max(ratios):.2f})" if ratios and len(ratios) > 1 else ""


def _per_sample(fd: dict, split: dict) -> list[str]:
    """The compositing stage's samples (mean per orbit frame) and its ns per sample."""
    samples = float(np.mean(fd.get("samples") or [0]))
    if samples == 0:
        return ["", "", ""]
    cpu = float(np.mean(fd.get("compositing_cpu") or [0]))
    return [f"{samples / 1e6:.1f} M", f"{split['compositing'] / samples * 1e9:.2f} ns", f"{cpu / samples * 1e9:.2f} ns"]


def report(results: dict[str, tuple[dict, dict | None]], frames: dict[str, int]) -> str:
    main_rows, split_rows, target_rows, detail_rows = [], [], [], []
    for name, (fd, vt) in results.items():
        spec = SCENES[name]
        if "unavailable" in fd:
            main_rows.append([name, f"failed: {fd['unavailable']}"] + [""] * 8)
            continue
        s = summarize(fd, vt)
        if vt is None:
            vtk_cells = ["not run (--no-vtk)", "", ""]
        elif "unavailable" in vt:
            vtk_cells = [f"not available: {vt['unavailable']}", "", ""]
        else:
            vtk_cells = [_s(s["vtk"]), _mib(vt["peak_rss"]), f"{s['vtk_ratio']:.2f}" + _spread(vt.get("paired_ratios"))]
        spread = f" ({_s(min(fd['frames']))}–{_s(max(fd['frames']))})" if len(fd["frames"]) > 1 else ""
        main_rows.append([f"{name}: {spec.what}", _s(s["frame"]) + spread, _s(fd["first"]), _mib(fd["peak_rss"]),
                          f"{_s(s['bound'])} ({int(np.median(fd['fft_calls']))} calls)", f"{s['ratio']:.2f}",
                          *vtk_cells])
        detail_rows.append([name, "×".join(map(str, fd["padded_shape"])), f"{fd['prepare']:.2f} s",
                            str(fd["slices"]), "×".join(map(str, fd["intermediate"])), ", ".join(fd["fft_shapes"])])
        split = s["split"]
        split_rows.append([name, *(f"{_s(split[k])} ({100 * split[k] / s['mean_frame']:.0f} %)"
                                   for k in (*STAGES, "rest")), _s(s["mean_frame"]),
                           *(f"{_s(split[k])} ({100 * split[k] / s['mean_frame']:.0f} %)" for k in OVERLAPPED),
                           *_per_sample(fd, split)])
        target_rows.append([name, "frame ≤ 2 × FFT lower bound", f"{s['ratio']:.2f} ×",
                            "met" if s["ratio"] <= 2 else "not met"])
        if name == "CT" and "vtk" in s:
            target_rows.append([name, "≤ 1.0 × VTK's time", f"{s['vtk_ratio']:.2f} × VTK's time",
                                "met" if s["vtk_ratio"] <= 1 else "not met"])
        if name in ("S1", "S2"):
            met = "vtk" in s and s["vtk_ratio"] < 1
            target_rows.append([name, "faster than VTK's CPU ray caster",
                                f"{s['vtk_ratio']:.2f} × VTK's time" if "vtk" in s else vtk_cells[0],
                                "met" if met else "not met" if "vtk" in s else "not measured"])
        if name == "S1":
            target_rows.append([name, "≤ 0.25 s per frame", _s(s["frame"]),
                                "met" if s["frame"] <= 0.25 else "not met"])
    main = table(["scene", "frame (median; min–max)", "first frame", "peak RSS", "FFT lower bound", "frame / bound",
                  "VTK frame (median)", "VTK peak RSS", "fdrender / VTK (paired median; min–max)"], main_rows)
    split = table(["scene", *STAGES, "rest", "frame (mean)", *(f"{k} (worker thread)" for k in OVERLAPPED),
                   "samples composited", "compositing per sample", "its CPU time per sample"], split_rows)
    targets = table(["scene", "target", "measured", ""], target_rows)
    details = table(["scene", "spectrum of (z×y×x)", "prepare", "slices (first view)", "intermediate image",
                     "inverse FFTs (orbit)"], detail_rows)
    orbit = ", ".join(f"{name} {frames[name]} azimuths" for name in results)
    fd_any = next((fd for fd, _ in results.values() if "threads" in fd), {})
    vt_any = next((vt for _, vt in results.values() if vt and "version" in vt), {})
    return (
        "S1-S3 made by the code; CT is scenes/ct_head_bone.toml (its volume from Debian's invesalius-examples, linked "
        "by `make data`; nothing downloaded) with its crop box and clip planes, which VTK gets as air (-1000 HU) "
        "in the volume. Elevation 20°, orthographic. Frame: median over an orbit "
        f"of evenly spaced azimuths from {FIRST_AZIMUTH:g}° ({orbit}) after `prepare` (fdrender.run.prepare) once (spectrum in "
        "memory, i.e. the cache warm); the first frame is timed separately and includes FFTW's planning. Peak RSS: "
        "VmHWM of the process that ran the scene (fdrender and VTK each in their own). fdrender / VTK: the median "
        "over the orbit of each azimuth's ratio, fdrender's frame over VTK's, the two rendered one right after the "
        "other (which goes first alternating) by two processes kept running side by side, so that the machine's "
        "drift shifts both alike; the frame medians alone were seen to put S1's ratio anywhere from 1.6 to 3.1 on "
        "one machine within an hour. fdrender: method fourier, "
        f"warp bspline5, float32, boundary zero, {fd_any.get('threads', '?')} FFTW threads.\n\n"
        f"{main}\n\n"
        "**FFT lower bound**: the frame's own inverse 2D FFT calls (`fft.irfft2`, counted by shape during each "
        f"orbit frame), each at the median time of {FFT_REPEATS} standalone calls of that shape on zeros with the "
        "plan warm, measured in the same process right after the orbit; median over the orbit. It counts the "
        "FFTs the implementation makes (batches of 8 slices, the last padded; four streams where gradients are "
        "needed), so a change that makes fewer FFTs lowers it too.\n\n"
        "Split by stage (mean seconds per orbit frame, share of the mean frame), from timers wrapped around "
        "`fourier.fourier_resample_axis` (k-resampling), `fft.irfft2` (2D inverse FFTs), "
        "`fourier.fourier_zoom_shift` less its FFTs (phase/zoom: the spectra padded, phase ramps), "
        "`pipeline._Compositor._wait` (waiting for compositing: the frame's thread until the worker has "
        "composited the previous batch, idle or running the pieces of its windows the worker offers), `warp`/`warp_surface` (the final 2D warp; iso: `modes.iso._refine`, each pixel's hit solved on its own ray); rest = the frame less those "
        "(view planning, `pipeline.intermediate_image`'s bookkeeping, `Mode.finish`, the final RGBA). These "
        "add up to the frame. Compositing (`modes.accumulate`: classification, shading, blending; iso: the "
        "crossings; with the per-slice windows and gradient stacking) runs in a worker thread at the same time, "
        "on the second core: its seconds overlap the others', and the frame waits for it only where it is "
        "the slower. Samples composited: the values handed to `modes.accumulate` (each slice's window, opaque "
        "rays and empty space included); per sample: the compositing stage's seconds over them, and its thread's CPU "
        "seconds (time.thread_time) over them, which leave out the time other processes held the core.\n\n"
        f"{split}\n\n"
        "What each frame works on (the first view's slices along k and intermediate image; every inverse FFT "
        "shape of the orbit):\n\n"
        f"{details}\n\n"
        f"VTK {vt_any.get('version', '')}: `vtkFixedPointVolumeRayCastMapper` ({vt_any.get('threads', '?')} "
        "threads), offscreen through EGL and Mesa, the same volume (float32, spacing 1), image size, parallel "
        "projection at the same pixel pitch and camera, `SetSampleDistance` = sampling distance × voxel spacing, "
        "`AutoAdjustSampleDistances` off, `ImageSampleDistance` 1, trilinear interpolation, the same "
        "transfer-function points (opacity per voxel unit via `ScalarOpacityUnitDistance` = 1), shading "
        "(ambient 0.2, diffuse 0.7, specular 0.3, power 32, VTK's headlight) on S2 and S3; median over the same "
        "azimuths after one untimed warm-up render. S3: the fixed-point mapper has no iso blend mode, so VTK "
        "composites an opaque white step at the iso value (shaded), which stops each ray at the surface.\n\n"
        "Transfer functions: S1 a soft shell around ρ_ml = 0.5 (opacity 0 at 0.25 and 0.75, 0.03 per voxel unit at "
        "0.5); S2 bench/_common's soft blob function (0 at 0.1, 0.02 at 0.5, 0.05 at 1.5); both leave light through "
        "the whole volume, so early ray termination does not shorten the frames. S3: iso 0.5, white, shaded. CT: the "
        "scene's ct-bone preset (opacity 0 at 150 HU, 0.35 at 300, 0.85 at 600, 0.9 at 3000), shaded.\n\n"
        f"{targets}"
    )


def measure(names: list[str], frames: int | None, vtk: bool, work: Path, png_dir: Path | None) -> tuple[dict, dict]:
    results, used = {}, {}
    for name in names:
        used[name] = frames or DEFAULT_FRAMES[name]
        if vtk:
            print(f"speed: {name} fdrender and VTK, {used[name]} orbit frames each, alternating ...", file=sys.stderr,
                  flush=True)
            results[name] = measure_paired(name, used[name], work, png_dir)
        else:
            print(f"speed: {name} fdrender, {used[name]} orbit frames ...", file=sys.stderr, flush=True)
            results[name] = (run_child("fdrender", name, used[name], work, png_dir), None)
    return results, used


def main(work: Path, names: list[str] | None = None, frames: int | None = None, vtk: bool = True,
         png_dir: Path | None = Path("/tmp")) -> None:
    """`make bench`'s entry: every scene, its report printed and written to bench/results/speed.md."""
    names = names or list(SCENES)
    load = os.getloadavg()[0]
    results, used = measure(names, frames, vtk, work, png_dir)
    load = f"Load average (1 min) {load:.2f} before the run and {os.getloadavg()[0]:.2f} after it."
    command = ["make bench", "# or just this table:", ".venv/bin/python bench/run.py speed",
               "# one scene, quickly (prints, does not write the file):",
               ".venv/bin/python bench/speed.py --scene S1 --frames 3"]
    body = report(results, used)
    if names == list(SCENES) and frames is None:
        publish("speed", "Speed: seconds per frame, by stage, against the FFT lower bound and VTK", command,
                f"CPU: {_cpu_model()}; {platform.platform()}. {load}\n\n{body}")
    else:
        print(f"{load}\n\n{body}")


def compare_skipping(names: list[str], frames: int | None, vtk: bool, work: Path) -> str:
    """Each scene's orbit without skipping (skip.MODE "off") and with it, back to back in fresh processes (and VTK
    once): frame medians, their ratio, the rows of zoomed slices computed, and fdrender / VTK."""
    rows = []
    for name in names:
        used = frames or DEFAULT_FRAMES[name]
        print(f"speed: {name} off / prune, {used} orbit frames ...", file=sys.stderr, flush=True)
        off = run_child("fdrender", name, used, work, None, "off")
        on = run_child("fdrender", name, used, work, None, "prune")
        vt = run_child("vtk", name, used, work, None) if vtk else None
        if "unavailable" in off or "unavailable" in on:
            rows.append([name, f"failed: {off.get('unavailable') or on.get('unavailable')}"] + [""] * 6)
            continue
        before, after = float(np.median(off["frames"])), float(np.median(on["frames"]))
        counts = on["rows"]
        vtk_seconds = float(np.median(vt["seconds"])) if vt and "seconds" in vt else None
        rows.append([name, _s(before), _s(after), f"{after / before:.2f}",
                     (f"{counts['computed'] / counts['zoomed']:.0%} of {counts['zoomed']:.0f}" if counts["zoomed"]
                      else "all (whole slices: pruning would not pay)"),
                     f"{counts['invisible']:.0f} / {counts['opaque']:.0f}",
                     _s(vtk_seconds) if vtk_seconds else "not run",
                     f"{before / vtk_seconds:.2f} → {after / vtk_seconds:.2f}" if vtk_seconds else ""])
    return table(["scene", "frame, skipping off (median)", "skipping on", "on / off",
                  "zoomed rows computed (per frame)", "rows skipped: invisible / opaque", "VTK", "fdrender / VTK"],
                 rows)


def alternate_skipping(name: str, repeats: int, work: Path) -> str:
    """One scene's first view in this process, frames alternating skip.MODE "off" and "prune" (after one warm frame
    of each: plans, kernels, bounds), `repeats` of each: median wall-clock and process CPU seconds, and the rows."""
    spec = SCENES[name]
    scene = spec.scene()
    prepared = prepare(scene, spec.volume(work))
    for mode in ("off", "prune"):
        skip.MODE = mode
        pipeline.render_frame(prepared, scene, scene.camera)
    runs = {"off": [], "prune": []}
    for repeat in range(repeats):
        for mode in ("off", "prune") if repeat % 2 == 0 else ("prune", "off"):
            skip.MODE = mode
            skip.COUNTS.update(dict.fromkeys(skip.COUNTS, 0))
            wall, cpu = time.perf_counter(), time.process_time()
            pipeline.render_frame(prepared, scene, scene.camera)
            runs[mode].append((time.perf_counter() - wall, time.process_time() - cpu, dict(skip.COUNTS)))
    medians = {mode: (float(np.median([r[0] for r in rs])), float(np.median([r[1] for r in rs])))
               for mode, rs in runs.items()}
    counts = runs["prune"][-1][2]
    rows = (f"{counts['computed']} of {counts['zoomed']} zoomed rows computed, {counts['invisible']} proved invisible, "
            f"{counts['opaque']} opaque" if counts["zoomed"] else "whole slices (pruning would not pay)")
    (off_wall, off_cpu), (on_wall, on_cpu) = medians["off"], medians["prune"]
    return (f"{name}: skipping off {off_wall:.3f} s (CPU {off_cpu:.3f} s), on {on_wall:.3f} s (CPU {on_cpu:.3f} s): "
            f"{on_wall / off_wall:.2f} wall, {on_cpu / off_cpu:.2f} CPU; {rows}")


def _cpu_model() -> str:
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def _arguments(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", action="append", choices=list(SCENES), help="a scene to run (repeatable; all)")
    parser.add_argument("--frames", type=int, help=f"orbit frames per scene (default {DEFAULT_FRAMES})")
    parser.add_argument("--no-vtk", action="store_true", help="leave out VTK's ray caster")
    parser.add_argument("--png-dir", type=Path, default=Path("/tmp"),
                        help="where each scene's first frame is saved (speed_S1_fdrender.png, ...)")
    parser.add_argument("--alternate-skip", type=int, metavar="N",
                        help="in this process, N frames each with skipping off and on, alternating: prints the medians")
    parser.add_argument("--compare-skip", action="store_true",
                        help="each scene with skipping off and on, back to back (and VTK): prints the comparison")
    parser.add_argument("--skip", choices=("prune", "off"), default=skip.MODE,
                        help=f"skip.MODE of the fdrender runs: prune or off (default {skip.MODE}, the frames')")
    parser.add_argument("--work", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--child", choices=("fdrender", "vtk"), help=argparse.SUPPRESS)
    parser.add_argument("--serve", choices=("fdrender", "vtk"), help=argparse.SUPPRESS)
    return parser.parse_args(argv)


if __name__ == "__main__":
    args = _arguments()
    if "fdrender" in (args.serve, args.child):
        heap.keep_pages()  # as the command line does (fdrender.cli.main)
    if args.serve:
        skip.MODE = args.skip
        serve(args.serve, SCENES[args.scene[0]], args.work, args.png_dir)
    elif args.child:
        spec = SCENES[args.scene[0]]
        skip.MODE = args.skip
        png = args.png_dir / f"speed_{spec.name}_{args.child}.png" if args.png_dir else None
        measured = (measure_fdrender if args.child == "fdrender" else measure_vtk)(spec, args.frames, args.work, png)
        print(json.dumps(measured))
    else:
        with tempfile.TemporaryDirectory(prefix="fdrender-speed-") as scratch:
            if args.alternate_skip:
                for name in args.scene or ["S1", "S2", "CT"]:
                    load = os.getloadavg()[0]
                    text = alternate_skipping(name, args.alternate_skip, Path(scratch))
                    print(f"{text} (load {load:.2f} before, {os.getloadavg()[0]:.2f} after)", flush=True)
            elif args.compare_skip:
                load = os.getloadavg()[0]
                text = compare_skipping(args.scene or list(SCENES), args.frames, not args.no_vtk, Path(scratch))
                print(f"Load average (1 min) {load:.2f} before, {os.getloadavg()[0]:.2f} after.\n\n{text}")
            else:
                main(Path(scratch), args.scene, args.frames, not args.no_vtk, args.png_dir)
