"""`fdrender bench accuracy`: seconds per frame against error for every method, as CSV and a chart.

Three panels, each measured for every method, sampling distance and zoom against an analytic reference
(fdrender.verify.reference):

- ``xray``: x-ray of Gaussian blobs in an n³ volume; error = relative RMS against the closed form.
- ``sharp``: unshaded composite of band-limited Gaussian blobs under a triangular opacity peak of half-width
  SHARP_HALF_WIDTH, point-sampled and pre-integrated (column `integration`), sampling distance 1 to 0.125, one
  view; error = relative RMS of the premultiplied RGBA frame against the converged per-pixel ray integral of the
  analytic field. (It replaced a shaded composite of ρ_ml on 41³, whose error was ρ_ml's aliasing at 41³, flat in
  every setting: it measured the data, not the renderer.)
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
timed), error (pooled over the views' pixels), normal_error (degrees; empty where the panel has no normals),
integration (the sharp panel's "point" or "preintegrated"; empty elsewhere).
"""

from __future__ import annotations

import csv
import math
import statistics
import time
from dataclasses import dataclass, replace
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

COLUMNS = ("panel", "method", "sampling_distance", "zoom", "seconds", "error", "normal_error", "integration")
PANELS = ("xray", "sharp", "iso", "perspective")
INTEGRATIONS = ("point", "preintegrated")
# The perspective panel's eye, in radii of the box (half its diagonal) from the target: a strong perspective.
PERSPECTIVE_DISTANCE = 1.5
REPEATS = 3  # timed renders per view, after one warm-up (FFTW plans, caches)
# Oblique views, none near a principal-axis tie, one with a roll.
VIEWS = ({"azimuth": 30, "elevation": 20}, {"azimuth": 110, "elevation": -35, "roll": 30},
         {"azimuth": 215, "elevation": 50})
# What 'standard' writes in the sampling-distance column: it has none of its own (one sample per slice).
SLICE = "slice"
ML_ISO = 0.5
# The sharp panel: a triangular opacity peak at SHARP_PEAK, its colour red, white, blue across it (so the
# pre-integrated colour matters too), on Gaussians of sigma 4 to 7 voxels (band-limited: the spectrum at Nyquist
# below 1e-30), 48^3 (the blobs of bench/preintegration.py).
SHARP_HALF_WIDTH = 0.02
SHARP_PEAK = 0.5
SHARP_BLOBS = (((-6.0, 3.0, -2.0), 7.0, 0.9), ((8.0, -5.0, 4.0), 5.0, 0.7), ((0.0, 9.0, 7.0), 4.0, 0.6),
               ((-3.0, -9.0, 5.0), 6.0, 0.8))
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
    ml_n: int = 41  # ρ_ml is sampled on ml_n^3 (spacing 1) for the iso panel
    reference_step: float = REFERENCE_STEP  # of the converged references, voxel units
    repeats: int = REPEATS
    sharp_n: int = 48  # the sharp panel's blobs on sharp_n^3, scaled from 48^3
    sharp_distances: tuple[float, ...] = (1.0, 0.5, 0.25, 0.125)
    # its reference's step: the composite's midpoint rule converges as step^2 (5.7e-5 from 1/128 to 1/256 here),
    # far below the best frame's 2.5e-3
    sharp_reference_step: float = 1 / 64


FULL = Settings(n=128, views=VIEWS, sampling_distances=(1.0, 0.5, 0.25), zooms=(1.0, 2.0))
# quick is for the tests of the bench itself: a coarse reference (ρ_ml on 17^3 is all aliasing anyway)
QUICK = Settings(n=24, views=VIEWS[:1], sampling_distances=(1.0, 0.5), zooms=(1.0, 2.0), ml_n=17,
                 reference_step=1 / 4, repeats=1, sharp_n=24, sharp_distances=(1.0, 0.5), sharp_reference_step=1 / 8)


@dataclass(frozen=True)
class Row:
    method: str
    sampling_distance: float | None  # None: 'standard', one sample per voxel slice
    zoom: float
    seconds: float  # per frame: the median of REPEATS renders, averaged over the views
    error: float  # relative RMS against the reference, pooled over the views' pixels
    panel: str = "xray"
    normal_error: float | None = None  # mean degrees (iso)
    integration: str = ""  # the sharp panel's transfer_function.integration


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


def sharp_blobs(n: int) -> list[reference.Blob]:
    """SHARP_BLOBS scaled from 48^3 to n^3 (centres and sigmas; the amplitudes kept, so the peak cuts the same shapes)."""
    scale = n / 48
    return [(tuple(c * scale for c in centre), sigma * scale, amplitude) for centre, sigma, amplitude in SHARP_BLOBS]


def sharp_transfer_function(integration: str = "point", half_width: float = SHARP_HALF_WIDTH) -> TransferFunction:
    """The sharp panel's triangular opacity peak (0.5 per voxel unit at SHARP_PEAK), red below, blue above."""
    red, blue = (1.0, 0.2, 0.1), (0.1, 0.3, 1.0)
    return TransferFunction(points=(
        TFPoint(0.0, red, 0.0), TFPoint(SHARP_PEAK - half_width, red, 0.0), TFPoint(SHARP_PEAK, (1.0, 1.0, 1.0), 0.5),
        TFPoint(SHARP_PEAK + half_width, blue, 0.0), TFPoint(1.0, blue, 0.0)), integration=integration)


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

    def scene(self, method: str, sampling_distance: float | None, integration: str = "") -> Scene:
        # 'standard' ignores the sampling distance; any valid value stands in for it
        render = RenderSpec(method=method, sampling_distance=sampling_distance or 1.0, **self.render)
        tf = self.transfer_function
        if integration:
            tf = replace(tf, integration=integration)
        return Scene(volume=self.volume_spec, render=render, transfer_function=tf)


def panels(settings: Settings) -> list[Panel]:
    n, m, b = settings.n, settings.ml_n, settings.sharp_n
    gaussians = reference.GaussianBlobs(tuple(blobs(n)))
    sharp = reference.GaussianBlobs(tuple(sharp_blobs(b)))
    ml = reference.MarschnerLobb((m, m, m), mirrored=True)  # what boundary 'mirror' extends the samples to
    ml_volume = VolumeSpec(shape=(m, m, m), boundary="mirror")
    blob_volume = phantoms.gaussian_blobs((n,) * 3, (1.0, 1.0, 1.0), blobs(n))  # the x-ray and perspective panels'
    return [
        Panel("xray", gaussians, blob_volume, VolumeSpec(shape=(n,) * 3), {"mode": "xray"}),
        Panel("sharp", sharp, sharp.sample((b,) * 3, (1.0, 1.0, 1.0)).astype(np.float32), VolumeSpec(shape=(b,) * 3),
              {"mode": "composite"}, sharp_transfer_function()),
        Panel("iso", ml, ml.sample(), ml_volume, {"mode": "iso", "iso_value": ML_ISO}),
        Panel("perspective", gaussians, blob_volume, VolumeSpec(shape=(n,) * 3), {"mode": "xray"}),
    ]


class References:
    """The converged reference frame of each (panel, view, zoom), computed once: it depends on neither the
    method nor the sampling distance."""

    def __init__(self, step: float = REFERENCE_STEP, steps: dict | None = None):
        self.step = step
        self.steps = steps or {}  # a panel's own step, where it is not `step`
        self.frames: dict = {}

    def frame(self, panel: Panel, scene: Scene, camera: CameraSpec) -> pipeline.Frame:
        key = (panel.name, camera)
        if key not in self.frames:
            step = self.steps.get(panel.name, self.step)
            self.frames[key] = reference.render(panel.field, scene, camera, fine_distance=step)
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
            references: References, prepared: pipeline.Prepared | None = None, integration: str = "") -> Row:
    """One method at one setting over every view (the sharp panel: the first); the spectrum (or prefilter) is
    computed once, untimed."""
    scene = panel.scene(method, sampling_distance, integration)
    prepared = prepared or prepare(scene, panel.volume)
    squared_error = squared_reference = total_seconds = 0.0
    angles = []
    views = settings.views[:1] if panel.name == "sharp" else settings.views
    for view in views:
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
    return Row(method, sampling_distance, zoom, total_seconds / len(views),
               math.sqrt(squared_error / squared_reference), panel.name, normal_error, integration)


def measure_all(settings: Settings) -> list[Row]:
    """A row per (panel, method, sampling distance, zoom), in that order; 'standard' once per zoom."""
    rows, references = [], References(settings.reference_step, {"sharp": settings.sharp_reference_step})
    for panel in panels(settings):
        integrations = INTEGRATIONS if panel.name == "sharp" else ("",)
        for method in METHODS:
            if panel.name == "perspective" and method == "standard":
                continue
            distances = settings.sharp_distances if panel.name == "sharp" else settings.sampling_distances
            distances = (None,) if method == "standard" else distances
            # the spectrum does not depend on the sampling distance or zoom: prepared once per method
            prepared = prepare(panel.scene(method, distances[0]), panel.volume)
            rows += [measure(panel, method, sd, zoom, settings, references, prepared, integration)
                     for integration in integrations for sd in distances for zoom in settings.zooms]
    return rows


def equal_error_speedups(rows: list[Row], levels: tuple[float, ...], panel: str = "sharp") -> list[tuple]:
    """Per zoom and error level: (zoom, level, fourier's fastest (seconds, row) reaching it, {spatial method:
    its fastest row reaching it, or None}) over the panel's settings (sampling distance and integration)."""
    out = []
    for zoom in sorted({r.zoom for r in rows if r.panel == panel}):
        mine = [r for r in rows if r.panel == panel and r.zoom == zoom]
        for level in levels:
            fastest = {}
            for method in METHODS:
                reaching = [r for r in mine if r.method == method and r.error <= level]
                fastest[method] = min(reaching, key=lambda r: r.seconds) if reaching else None
            out.append((zoom, level, fastest.pop("fourier"), fastest))
    return out


def write_speedups(rows: list[Row], path: Path, levels: tuple[float, ...] = (1e-1, 5e-2, 2e-2, 1e-2)) -> Path:
    """The sharp panel at equal error, as a Markdown table: each method's fastest setting that reaches each error,
    and its seconds over fourier's fastest there."""
    def setting(r: Row | None) -> str:
        if r is None:
            return "not reached"
        distance = "slice" if r.sampling_distance is None else f"sd {r.sampling_distance:g}"
        return f"{r.seconds:.3g} s ({distance}, {r.integration or 'point'}, {r.error:.1e})"

    others = [m for m in METHODS if m != "fourier"]
    lines = ["| zoom | error at most | fourier | " + " | ".join(others) + " |", "|" + "---|" * (3 + len(others))]
    for zoom, level, fourier, fastest in equal_error_speedups(rows, levels):
        cells = []
        for method in others:
            r = fastest[method]
            ratio = "" if r is None or fourier is None else f"; {r.seconds / fourier.seconds:.2f}x"
            cells.append(setting(r) + ratio)
        lines.append(f"| {zoom:g} | {level:g} | {setting(fourier)} | " + " | ".join(cells) + " |")
    path.write_text("\n".join(lines) + "\n")
    return path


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
            writer.writerow([r.panel, r.method, distance, f"{r.zoom:g}", f"{r.seconds:.4g}", f"{r.error:.3e}", normal,
                             r.integration])
    return path


# Each panel's y value, label and scale: the x-ray errors span decades, ρ_ml's a few tens of percent.
_PANEL_AXES = {
    "xray": ("error", "relative RMS error\n(x-ray of blobs vs closed form)", "log"),
    "sharp": ("error", "relative RMS error (composite of blobs,\npeak half-width 0.02, vs converged rays)", "log"),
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
    figure = Figure(figsize=(5.6 * len(zooms), 4.4 * len(names)), layout="constrained")
    FigureCanvasAgg(figure)
    grid = figure.subplots(len(names), len(zooms), sharey="row", squeeze=False)
    for axes, name in zip(grid, names, strict=True):
        attribute, label, scale = _PANEL_AXES[name]
        for ax, zoom in zip(axes, zooms, strict=True):
            panel = [r for r in rows if r.zoom == zoom and r.panel == name and getattr(r, attribute) is not None]
            measured = [Row(r.method, r.sampling_distance, r.zoom, r.seconds, getattr(r, attribute), r.panel,
                            integration=r.integration) for r in panel]
            front = pareto_front(measured)
            ax.step([r.seconds for r in front], [r.error for r in front], where="post", color="0.6", lw=6,
                    alpha=0.45, zorder=1, label="Pareto front")
            integrations = sorted({r.integration for r in measured}, key=lambda i: i != "preintegrated")
            for method in METHODS:
                for integration in integrations:  # the sharp panel: pre-integrated solid, point-sampled dashed
                    mine = sorted((r for r in measured if r.method == method and r.integration == integration),
                                  key=lambda r: -(r.sampling_distance or 0))
                    color, marker = styles.get(method, ("k", "x"))
                    ax.plot([r.seconds for r in mine], [r.error for r in mine], color=color, marker=marker, zorder=2,
                            label=method if integration == integrations[0] else None, ms=9 if method == "standard" else 6,
                            ls="--" if integration == "point" else "-", mfc="none" if integration == "point" else color)
            if "point" in integrations:
                ax.plot([], [], color="0.3", ls="-", label="pre-integrated")
                ax.plot([], [], color="0.3", ls="--", mfc="none", marker="o", label="point-sampled")
                ax.legend(fontsize=7, loc="lower left", ncols=2, framealpha=0.6)
            # one line's sampling distances
            for r in (r for r in measured if r.method == METHODS[0] and r.integration == integrations[0]):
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
    title = (f"x-ray of {len(blobs(settings.n))} Gaussian blobs on {settings.n}^3 (orthographic and in perspective) "
             f"and iso 0.5 of rho_ml on {settings.ml_n}^3 (mirror): {len(settings.views)} oblique view(s), sd "
             f"{', '.join(f'{s:g}' for s in settings.sampling_distances)}\nsharp: unshaded composite of "
             f"{len(SHARP_BLOBS)} blobs on {settings.sharp_n}^3 under a triangular opacity peak of half-width "
             f"{SHARP_HALF_WIDTH:g}, one view, sd {', '.join(f'{s:g}' for s in settings.sharp_distances)}\n"
             "'standard': one sample per slice; spectrum/prefilter not timed")
    return [write_csv(rows, out_dir / "accuracy.csv"), draw_chart(rows, out_dir / "accuracy_chart.png", title),
            write_speedups(rows, out_dir / "accuracy_sharp.md")]
