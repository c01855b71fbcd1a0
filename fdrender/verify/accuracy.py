"""`fdrender bench accuracy`: seconds per frame against error for every method, as CSV and a chart.

Three panels, each measured for every method, sampling distance and zoom against an analytic reference
(fdrender.verify.reference):

- ``xray``: x-ray of Gaussian blobs in an n³ volume; error = relative RMS against the closed form.
- ``shaded``: composite with shading (headlight) of ρ_ml on 41³, boundary 'mirror'; error = relative RMS of
  the RGBA frame against the converged reference of the analytic field (ρ_ml_ext).
- ``iso``: the iso-surface ρ_ml = 0.5 on 41³, boundary 'mirror'; error = relative RMS of the shaded RGBA
  frame, normal_error = mean angle in degrees between the rendered normals and the analytic ones, over the
  pixels both cover fully (A = 1) whose depths agree within a voxel unit (the same surface).
- ``perspective``: the ``xray`` panel under perspective, the eye PERSPECTIVE_DISTANCE box radii from the
  target (docs/design.md §1); error against the closed form along each pixel's ray. Not 'standard' (classic
  shear-warp has no perspective here).

CSV columns (`COLUMNS`; later columns may be added, so read them by name): panel, method,
sampling_distance (voxel units; "slice" for 'standard', which samples each voxel slice once whatever
the scene says, so it is measured once per zoom), zoom, seconds (per frame: the median of REPEATS renders
(one in --quick) after a warm-up, averaged over the views; the spectrum or prefilter is computed once per volume and not
timed), error (pooled over the views' pixels), normal_error (degrees; empty where the panel has no normals).
"""

from __future__ import annotations

import csv
import math
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fdrender.io import phantoms
from fdrender.renderer import pipeline
from fdrender.run.prepare import prepare
from fdrender.scene import (
    METHODS,
    CameraSpec,
    RenderSpec,
    Scene,
    TFPoint,
    TransferFunction,
    VolumeSpec,
)
from fdrender.verify import reference

COLUMNS = ("panel", "method", "sampling_distance", "zoom", "seconds", "error", "normal_error")
PANELS = ("xray", "shaded", "iso", "perspective")
# The perspective panel's eye, in radii of the box (half its diagonal) from the target: a strong perspective.
PERSPECTIVE_DISTANCE = 1.5
REPEATS = 3  # timed renders per view, after one warm-up (FFTW plans, caches)
# Oblique views, none near a principal-axis tie, one with a roll.
VIEWS = ({"azimuth": 30, "elevation": 20}, {"azimuth": 110, "elevation": -35, "roll": 30},
         {"azimuth": 215, "elevation": 50})
# What 'standard' writes in the sampling-distance column: it has none of its own (one sample per slice).
SLICE = "slice"
# ρ_ml's shaded composite: transparent below 0.45, so the surfaces of the rings show and are lit.
ML_TF = TransferFunction(points=(TFPoint(0.0, (0.1, 0.3, 1.0), 0.0), TFPoint(0.45, (0.2, 0.6, 1.0), 0.0),
                                 TFPoint(0.55, (1.0, 0.6, 0.2), 0.6), TFPoint(1.0, (1.0, 1.0, 0.8), 0.8)))
ML_ISO = 0.5
# The converged references' step (voxel units): within 2e-3 of the limit on ρ_ml (tests/test_reference.py),
# below a twentieth of any method's error there.
REFERENCE_STEP = 1 / 16
# Pixels whose depths differ by more than this (voxel units) show different surfaces: no normal to compare.
SAME_SURFACE = 1.0


@dataclass(frozen=True)
class Settings:
    n: int  # the x-ray volume is n^3 voxels of spacing 1
    views: tuple[dict, ...]
    sampling_distances: tuple[float, ...]
    zooms: tuple[float, ...]
    ml_n: int = 41  # ρ_ml is sampled on ml_n^3 (spacing 1) for the shaded and iso panels
    reference_step: float = REFERENCE_STEP  # of the converged references, voxel units
    repeats: int = REPEATS


FULL = Settings(n=128, views=VIEWS, sampling_distances=(1.0, 0.5, 0.25), zooms=(1.0, 2.0))
# quick is for the tests of the bench itself: a coarse reference (ρ_ml on 17^3 is all aliasing anyway)
QUICK = Settings(n=24, views=VIEWS[:1], sampling_distances=(1.0, 0.5), zooms=(1.0, 2.0), ml_n=17,
                 reference_step=1 / 4, repeats=1)


@dataclass(frozen=True)
class Row:
    method: str
    sampling_distance: float | None  # None: 'standard', one sample per voxel slice
    zoom: float
    seconds: float  # per frame: the median of REPEATS renders, averaged over the views
    error: float  # relative RMS against the reference, pooled over the views' pixels
    panel: str = "xray"
    normal_error: float | None = None  # mean degrees (iso)


def blobs(n: int) -> list[reference.Blob]:
    """Gaussians of sigma 2 to 6 voxels (at most n/8, so 4 sigma fits) kept 4 sigma inside the n^3 box."""
    half = n / 2
    # (centre as a fraction of the room left inside the box, sigma, amplitude)
    layout = [((0.0, 0.0, 0.0), 6.0, 1.0), ((0.7, -0.5, 0.4), 2.0, 0.8), ((-0.6, 0.6, -0.5), 3.0, -0.5),
              ((0.5, 0.8, -0.9), 2.5, 0.6), ((-0.9, -0.7, 0.8), 4.0, 0.4)]
    out = []
    for fraction, sigma, amplitude in layout:
        sigma = min(sigma, n / 8)
        out.append((tuple(f * (half - 4 * sigma) for f in fraction), sigma, amplitude))
    return out


def timed_frame(prepared: pipeline.Prepared, scene: Scene, camera: CameraSpec,
                repeats: int = REPEATS) -> tuple[pipeline.Frame, float]:
    """One view's frame and the median seconds of `repeats` renders after a warm-up."""
    pipeline.render_frame(prepared, scene, camera)
    seconds = []
    for _ in range(repeats):
        started = time.perf_counter()
        frame = pipeline.render_frame(prepared, scene, camera)
        seconds.append(time.perf_counter() - started)
    return frame, statistics.median(seconds)


@dataclass(frozen=True)
class Panel:
    """What one panel renders: the field, its sampled volume, the scene's fixed parts, the reference."""

    name: str
    field: reference.Field
    volume: np.ndarray
    volume_spec: VolumeSpec
    render: dict
    transfer_function: TransferFunction = TransferFunction()

    def scene(self, method: str, sampling_distance: float | None) -> Scene:
        # 'standard' ignores the sampling distance; any valid value stands in for it
        render = RenderSpec(method=method, sampling_distance=sampling_distance or 1.0, **self.render)
        return Scene(volume=self.volume_spec, render=render, transfer_function=self.transfer_function)


def panels(settings: Settings) -> list[Panel]:
    n, m = settings.n, settings.ml_n
    gaussians = reference.GaussianBlobs(tuple(blobs(n)))
    ml = reference.MarschnerLobb((m, m, m), mirrored=True)  # what boundary 'mirror' extends the samples to
    ml_volume = VolumeSpec(shape=(m, m, m), boundary="mirror")
    return [
        Panel("xray", gaussians, phantoms.gaussian_blobs((n,) * 3, (1.0, 1.0, 1.0), blobs(n)),
              VolumeSpec(shape=(n,) * 3), {"mode": "xray"}),
        Panel("shaded", ml, ml.sample(), ml_volume, {"mode": "composite", "shading": True}, ML_TF),
        Panel("iso", ml, ml.sample(), ml_volume, {"mode": "iso", "iso_value": ML_ISO}),
        Panel("perspective", gaussians, phantoms.gaussian_blobs((n,) * 3, (1.0, 1.0, 1.0), blobs(n)),
              VolumeSpec(shape=(n,) * 3), {"mode": "xray"}),
    ]


class References:
    """The converged reference frame of each (panel, view, zoom), computed once: it depends on neither the
    method nor the sampling distance."""

    def __init__(self, step: float = REFERENCE_STEP):
        self.step = step
        self.frames: dict = {}

    def frame(self, panel: Panel, scene: Scene, camera: CameraSpec) -> pipeline.Frame:
        key = (panel.name, camera)
        if key not in self.frames:
            self.frames[key] = reference.render(panel.field, scene, camera, fine_distance=self.step)
        return self.frames[key]


def normal_angles(frame: pipeline.Frame, ref: pipeline.Frame) -> np.ndarray:
    """Degrees between the rendered and the reference normals where both cover the pixel fully and their
    depths agree within SAME_SURFACE voxel units (flat)."""
    both = (frame.rgba[..., 3] >= 1) & (ref.rgba[..., 3] >= 1)
    both &= np.abs(np.where(both, frame.aovs["Z"], 0) - np.where(both, ref.aovs["Z"], 0)) < SAME_SURFACE
    names = ("N.X", "N.Y", "N.Z")
    rendered = np.stack([frame.aovs[name][both] for name in names], axis=-1).astype(np.float64)
    analytic = np.stack([ref.aovs[name][both] for name in names], axis=-1)
    return np.degrees(np.arccos(np.clip(np.sum(rendered * analytic, axis=-1), -1, 1)))


def measure(panel: Panel, method: str, sampling_distance: float | None, zoom: float, settings: Settings,
            references: References, prepared: pipeline.Prepared | None = None) -> Row:
    """One method at one setting over every view; the spectrum (or prefilter) is computed once, untimed."""
    scene = panel.scene(method, sampling_distance)
    prepared = prepared or prepare(scene, panel.volume)
    squared_error = squared_reference = total_seconds = 0.0
    angles = []
    for view in settings.views:
        camera = CameraSpec(zoom=zoom, **view)
        if panel.name == "perspective":
            camera = CameraSpec(zoom=zoom, **view, projection="perspective",
                                distance=PERSPECTIVE_DISTANCE * settings.n * math.sqrt(3) / 2)
        frame, seconds = timed_frame(prepared, scene, camera, settings.repeats)
        total_seconds += seconds
        if panel.name in ("xray", "perspective"):  # the closed form, in the raw value of R
            image = frame.rgba[..., 0]
            ref = reference.gaussian_xray(camera, image.shape[::-1], (settings.n,) * 3, (1.0, 1.0, 1.0),
                                          blobs(settings.n))
        else:
            ref_frame = references.frame(panel, scene, camera)
            image, ref = frame.rgba, ref_frame.rgba
            if panel.name == "iso":
                angles.append(normal_angles(frame, ref_frame))
        squared_error += float(np.sum((image - ref) ** 2))
        squared_reference += float(np.sum(ref**2))
    normal_error = float(np.concatenate(angles).mean()) if angles else None
    return Row(method, sampling_distance, zoom, total_seconds / len(settings.views),
               math.sqrt(squared_error / squared_reference), panel.name, normal_error)


def measure_all(settings: Settings) -> list[Row]:
    """A row per (panel, method, sampling distance, zoom), in that order; 'standard' once per zoom."""
    rows, references = [], References(settings.reference_step)
    for panel in panels(settings):
        for method in METHODS:
            if panel.name == "perspective" and method == "standard":
                continue
            distances = (None,) if method == "standard" else settings.sampling_distances
            # the spectrum does not depend on the sampling distance or zoom: prepared once per method
            prepared = prepare(panel.scene(method, distances[0]), panel.volume)
            rows += [measure(panel, method, sd, zoom, settings, references, prepared)
                     for sd in distances for zoom in settings.zooms]
    return rows


def pareto_front(rows: list[Row]) -> list[Row]:
    """The rows no other row beats on both seconds and error, fastest first."""
    front, best = [], math.inf
    for row in sorted(rows, key=lambda r: (r.seconds, r.error)):
        if row.error < best:
            front.append(row)
            best = row.error
    return front


def write_csv(rows: list[Row], path: Path) -> Path:
    with path.open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(COLUMNS)
        for r in rows:
            distance = SLICE if r.sampling_distance is None else f"{r.sampling_distance:g}"
            normal = "" if r.normal_error is None else f"{r.normal_error:.3f}"
            writer.writerow([r.panel, r.method, distance, f"{r.zoom:g}", f"{r.seconds:.4g}", f"{r.error:.3e}", normal])
    return path


# Each panel's y value, label and scale: the x-ray errors span decades, ρ_ml's a few tens of percent.
_PANEL_AXES = {
    "xray": ("error", "relative RMS error\n(x-ray of blobs vs closed form)", "log"),
    "shaded": ("error", "relative RMS error\n(shaded composite of ρ_ml vs analytic)", "linear"),
    "iso": ("normal_error", "mean normal error, degrees\n(iso ρ_ml = 0.5 vs analytic)", "linear"),
    "perspective": ("error", f"relative RMS error (x-ray of blobs, perspective,\neye {PERSPECTIVE_DISTANCE:g} radii "
                    "away, vs closed form)", "log"),
}


def draw_chart(rows: list[Row], path: Path, title: str) -> Path:
    """Error against seconds per frame, log-log, a row of panels per measurement and a column per zoom: a
    line per method through its sampling distances ('standard' a single point), the Pareto front of the
    panel behind them."""
    # the Agg canvas named explicitly rather than matplotlib.use("Agg"): no process-wide backend switch
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    styles = {"fourier": ("C3", "o"), "linear": ("C0", "s"), "catmull-rom": ("C1", "^"), "bspline": ("C2", "v"),
              "cubic": ("C4", "D"), "d0c3-4ef": ("C5", "P"), "standard": ("k", "*")}
    zooms = sorted({r.zoom for r in rows})
    names = [p for p in PANELS if any(r.panel == p for r in rows)]
    figure = Figure(figsize=(5.2 * len(zooms), 4.2 * len(names)), layout="constrained")
    FigureCanvasAgg(figure)
    grid = figure.subplots(len(names), len(zooms), sharey="row", squeeze=False)
    for axes, name in zip(grid, names, strict=True):
        attribute, label, scale = _PANEL_AXES[name]
        for ax, zoom in zip(axes, zooms, strict=True):
            panel = [r for r in rows if r.zoom == zoom and r.panel == name and getattr(r, attribute) is not None]
            measured = [Row(r.method, r.sampling_distance, r.zoom, r.seconds, getattr(r, attribute), r.panel)
                        for r in panel]
            front = pareto_front(measured)
            ax.step([r.seconds for r in front], [r.error for r in front], where="post", color="0.6", lw=6,
                    alpha=0.45, zorder=1, label="Pareto front")
            for method in METHODS:
                mine = sorted((r for r in measured if r.method == method), key=lambda r: -(r.sampling_distance or 0))
                color, marker = styles.get(method, ("k", "x"))
                ax.plot([r.seconds for r in mine], [r.error for r in mine], color=color, marker=marker, zorder=2,
                        label=method, ms=9 if method == "standard" else 6)
            for r in (r for r in measured if r.method == METHODS[0]):  # one line's sampling distances
                ax.annotate(f"sd {r.sampling_distance:g}", (r.seconds, r.error), textcoords="offset points",
                            xytext=(0, -13), ha="center", fontsize=7, color="0.3")
            ax.set(xscale="log", yscale=scale, xlabel="seconds per frame", title=f"{name}, zoom {zoom:g}")
            ax.margins(x=0.06, y=0.1)  # room for the labels below the lowest line
            ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            ax.xaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.grid(True, which="both", alpha=0.25)
        axes[0].set_ylabel(label)
    grid[0][-1].legend(fontsize=8, loc="center right")
    figure.suptitle(title, fontsize=9)
    figure.savefig(path, dpi=110)
    return path


def run(out_dir: Path, quick: bool = False) -> list[Path]:
    """Measure every method at every setting; write accuracy.csv and accuracy_chart.png to out_dir."""
    settings = QUICK if quick else FULL
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = measure_all(settings)
    title = (f"x-ray of {len(blobs(settings.n))} Gaussian blobs on {settings.n}^3 (and in perspective); shaded composite and iso 0.5 of "
             f"rho_ml on {settings.ml_n}^3 (mirror); {len(settings.views)} oblique view(s)\neach line: sampling "
             f"distance (sd) {', '.join(f'{s:g}' for s in settings.sampling_distances)}; 'standard': one sample "
             "per slice; spectrum/prefilter not timed")
    return [write_csv(rows, out_dir / "accuracy.csv"), draw_chart(rows, out_dir / "accuracy_chart.png", title)]
