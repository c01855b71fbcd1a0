"""The paper's Figures 5, 6 and 7 reproduced: zoom and sub-sample shift of a ρ_ml slice, iso-surface normals of ρ_ml, by every method, as CSV and charts.

Artner et al. (EuroVis 2005) zoom the 41×41 slice z = 0 of ρ_ml by f = 2…10 (Figure 5) and shift it by a
fraction of a sample (Figure 6), and compare the RMS error against ρ_ml itself. Both experiments here:

- The slice is used as it is, i.e. periodically extended, as the frequency-domain method sees it; ρ_ml is
  not periodic on [-1, 1], so every method meets a jump at the wrap-around, and the masks keep it out.
- Positions are in input samples: input sample x is the coordinate −1 + 2x/40 (the lattice of
  phantoms.marschner_lobb). Output sample m of a zoom by f lies at m/f (fourier_zoom_shift's convention,
  shift 0); a shift s moves every sample to x + s along x (the last array axis), zoom 1.
- The masked border is counted in *input* samples (our reading of the paper's "15 samples"): an output
  sample counts when its position lies in [border, 40 − border] along both axes. Figure 5 keeps [15, 25]²
  (coordinates [−0.25, 0.25]², the central dome and the first ring), Figure 6 keeps [7, 33]². The other
  reading, 15 *output* samples (15/f input samples, shrinking with f), is written beside it
  (paper_fig5_output_border.csv, the chart's right panel): the ranking of the methods depends on it.

Figure 7 renders the iso-surface ρ_ml = 0.5 of the 41³ samples with every method (scene.METHODS, "standard"
included) and three boundaries: periodic (ρ_ml as the FFT sees it), mirror (ρ_ml_ext, whole-sample
symmetric extension) and zero padding (our default); at each hit pixel (alpha = 1) the rendered normal is
compared with ρ_ml's analytic one at the hit. Mean and 95th percentile per view go to paper_fig7.csv, the
angular-error pictures of the first view (black 0°, white ≥ 20°, the paper's scale) to paper_fig7.png.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from fdrender.io.phantoms import marschner_lobb_field, marschner_lobb_gradient
from fdrender.renderer import fourier, pipeline, spatial, view
from fdrender.run.prepare import prepare
from fdrender.scene import METHODS as METHODS_3D
from fdrender.scene import CameraSpec, RenderSpec, Scene, VolumeSpec

SIZE = 41
METHODS = ("fourier", *spatial.FILTERS)  # Figures 5 and 6 (2-D: "standard" is "linear" there)
ZOOMS = tuple(range(2, 11))
SHIFTS = tuple(round(0.1 * k, 1) for k in range(1, 10))
ZOOM_BORDER = 15
SHIFT_BORDER = 7


def coordinate(x, n: int = SIZE) -> np.ndarray:
    """The ρ_ml coordinate of position x (in input samples) on the n-sample lattice −1 + 2i/(n − 1)."""
    return -1.0 + 2.0 * np.asarray(x, dtype=np.float64) / (n - 1)


def ml_slice(n: int = SIZE) -> np.ndarray:
    """The (n, n) slice z = 0 of ρ_ml on its lattice, indexed [y, x]."""
    lattice = coordinate(np.arange(n), n)
    return marschner_lobb_field(lattice[None, :], lattice[:, None], 0.0)


def resample(image: np.ndarray, method: str, out_shape: tuple[int, int], shift: tuple[float, float]) -> np.ndarray:
    """Sample the periodic extension of a real 2-D image at (m + shift) · n / M with `method`.

    method : {'fourier', 'linear', 'catmull-rom', 'bspline', 'cubic', 'd0c3-4ef'}. shift in output samples per axis.
    """
    shifts = np.array([shift], dtype=np.float64)
    if method == "fourier":
        spectrum = np.fft.rfft2(image).astype(np.complex128)[None]
        return fourier.fourier_zoom_shift(spectrum, image.shape, out_shape, shifts)[0]
    if method not in spatial.FILTERS:
        raise ValueError(f"unknown method {method!r} (expected one of {', '.join(METHODS)})")
    coefficients = spatial.prefilter(np.asarray(image, dtype=np.float64), method)  # 2-D: no filter across slices
    return spatial.spatial_zoom_shift(coefficients[None], out_shape, shifts, method)[0]


def masked_rms(result: np.ndarray, reference: np.ndarray, rows: np.ndarray, cols: np.ndarray,
               border: float, n: int = SIZE) -> float:
    """RMS of result − reference over the samples whose positions (rows, cols; input samples) lie in
    [border, n − 1 − border] along both axes."""
    keep_i = (rows >= border) & (rows <= n - 1 - border)
    keep_j = (cols >= border) & (cols <= n - 1 - border)
    difference = (result - reference)[np.ix_(keep_i, keep_j)]
    return float(np.sqrt(np.mean(difference**2)))


def resample_error(image: np.ndarray, method: str, factor: int, shift: float, border: float) -> float:
    """RMS error against ρ_ml (z = 0) of `image` zoomed by `factor` and shifted by `shift` input samples
    along x: the common measurement of both figures."""
    n = image.shape[0]
    m = n * factor
    result = resample(image, method, (m, m), (0.0, shift * factor))
    rows = np.arange(m) / factor
    cols = (np.arange(m) + shift * factor) / factor
    reference = marschner_lobb_field(coordinate(cols, n)[None, :], coordinate(rows, n)[:, None], 0.0)
    return masked_rms(result, reference, rows, cols, border, n)


def figure5_rows(image: np.ndarray | None = None, factors=ZOOMS, border: float = ZOOM_BORDER,
                 output_border: bool = False) -> list[tuple]:
    """(method, factor, rms) for every method and zoom factor (Figure 5).

    output_border : {False, True}. True: border counts output samples (border / f input samples).
    """
    image = ml_slice() if image is None else image
    return [(method, f, resample_error(image, method, f, 0.0, border / f if output_border else border))
            for method in METHODS for f in factors]


def figure6_rows(image: np.ndarray | None = None, shifts=SHIFTS, border: float = SHIFT_BORDER) -> list[tuple]:
    """(method, shift, rms) for every method and sub-sample shift along x, zoom 1 (Figure 6)."""
    image = ml_slice() if image is None else image
    return [(method, s, resample_error(image, method, 1, s, border)) for method in METHODS for s in shifts]


def write_csv(path: Path, header: tuple[str, str, str], rows: list[tuple]) -> Path:
    """Write rows under header; the rms to 6 significant digits."""
    with open(path, "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(header)
        writer.writerows((method, x, f"{rms:.6g}") for method, x, rms in rows)
    return path


def plot(path: Path, panels: list[tuple[list[tuple], str]], xlabel: str) -> Path:
    """A chart per (rows, title) side by side: rms against the second column, one line per method, log y."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot

    figure, axes = pyplot.subplots(1, len(panels), figsize=(6.0 * len(panels), 4.4), dpi=100, squeeze=False)
    for ax, (rows, title) in zip(axes[0], panels, strict=True):
        for method in METHODS:
            points = [(x, rms) for m, x, rms in rows if m == method]
            ax.plot(*zip(*points, strict=True), marker="o", label=method)
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("RMS error against ρ_ml")
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path)
    pyplot.close(figure)
    return path


# Figure 7: iso-surface normals of ρ_ml (41³, spacing 1: world x = i − 20, ρ_ml's coordinate x / 20)
FIG7_SIZE = 41
FIG7_HALF = (FIG7_SIZE - 1) / 2
FIG7_ISO = 0.5
FIG7_VIEWS = ((30, 25), (0, 90), (45, 0), (200, -40))
FIG7_ZOOM = 4.0
FIG7_SAMPLING_DISTANCE = 0.25
# the paper's two signals and our default: ρ_ml as the FFT sees it (periodic), ρ_ml_ext (the whole-sample
# mirrored extension), and zero padding
FIG7_BOUNDARIES = {"periodic": "ρ_ml (periodic)", "mirror": "ρ_ml_ext (mirror)", "zero": "zero padding"}
# the angular-error images: black 0°, white this or more (the paper's 255 = 20°)
ERROR_FULL_SCALE = 20.0
NO_HIT_COLOR = (0.1, 0.15, 0.3)
QUICK_METHODS = ("fourier", "cubic", "standard")


def ml_iso_scene(method: str = "fourier", boundary: str = "mirror", sampling_distance: float = FIG7_SAMPLING_DISTANCE,
                 oversampling: float = 1.0, shape: int = FIG7_SIZE) -> Scene:
    """The iso-surface ρ_ml = 0.5 on shape³ samples spanning [-FIG7_HALF, FIG7_HALF]³ world."""
    spacing = 2 * FIG7_HALF / (shape - 1)
    return Scene(volume=VolumeSpec(shape=(shape,) * 3, spacing=(spacing,) * 3, boundary=boundary),
                 render=RenderSpec(method=method, mode="iso", iso_value=FIG7_ISO, sampling_distance=sampling_distance,
                                   warp_oversampling=oversampling))


def normal_errors(frame: pipeline.Frame, camera: CameraSpec, spacing: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Of an iso render of ρ_ml on [-FIG7_HALF, FIG7_HALF]³ world: (degrees between the rendered and the
    analytic normal at the hit (H, W), the pixels counted, |ρ(hit) − iso| (H, W)).

    Counted: alpha = 1 (silhouette pixels mix surface and background). The hit P + Z f is mapped to
    ρ_ml's coordinates and the analytic normal −∇ρ/|∇ρ| taken there.
    """
    height, width = frame.rgba.shape[:2]
    forward = view.camera_frame(camera)[0]
    depth = frame.aovs["Z"]
    counted = (frame.rgba[..., 3] >= 1) & np.isfinite(depth)
    hit = view.pixel_origins(camera, (width, height), (spacing,) * 3) + np.where(counted, depth, 0)[..., None] * forward
    x, y, z = np.moveaxis(hit / FIG7_HALF, -1, 0)
    gradient = np.stack(marschner_lobb_gradient(x, y, z), axis=-1)
    analytic = -gradient / np.linalg.norm(gradient, axis=-1, keepdims=True)
    rendered = np.stack([frame.aovs[name] for name in ("N.X", "N.Y", "N.Z")], axis=-1)
    angle = np.degrees(np.arccos(np.clip(np.sum(rendered * analytic, axis=-1), -1, 1)))
    off_surface = np.abs(marschner_lobb_field(x, y, z) - FIG7_ISO)
    return np.where(counted, angle, 0), counted, np.where(counted, off_surface, np.inf)


def error_image(angle: np.ndarray, counted: np.ndarray) -> np.ndarray:
    """(H, W, 3) grey angular-error picture: black 0°, white ERROR_FULL_SCALE or more; NO_HIT_COLOR elsewhere."""
    grey = np.clip(angle / ERROR_FULL_SCALE, 0, 1)[..., None]
    return np.where(counted[..., None], grey, np.array(NO_HIT_COLOR))


def figure7_rows(methods=None, views=FIG7_VIEWS, boundaries=tuple(FIG7_BOUNDARIES)):
    """(rows (boundary, method, azimuth, elevation, mean°, p95°, pixels), {(boundary, method): error picture of
    the first view}) for every method on ρ_ml's iso-surface."""
    from fdrender.io.phantoms import marschner_lobb

    methods = METHODS_3D if methods is None else methods
    volume = marschner_lobb((FIG7_SIZE,) * 3)
    rows, pictures = [], {}
    for boundary in boundaries:
        for method in methods:
            scene = ml_iso_scene(method, boundary)
            prepared = prepare(scene, volume)
            for n, (azimuth, elevation) in enumerate(views):
                camera = CameraSpec(azimuth=azimuth, elevation=elevation, zoom=FIG7_ZOOM)
                angle, counted, _ = normal_errors(pipeline.render_frame(prepared, scene, camera), camera)
                errors = angle[counted]
                rows.append((boundary, method, azimuth, elevation, float(errors.mean()),
                             float(np.percentile(errors, 95)), int(counted.sum())))
                if n == 0:
                    pictures[(boundary, method)] = error_image(angle, counted)
    return rows, pictures


def plot_pictures(path: Path, pictures: dict, title: str) -> Path:
    """The error pictures on a grid: a row per boundary, a column per method."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot

    boundaries = list(dict.fromkeys(b for b, _ in pictures))
    methods = list(dict.fromkeys(m for _, m in pictures))
    figure, axes = pyplot.subplots(len(boundaries), len(methods), figsize=(2.9 * len(methods), 3.0 * len(boundaries) + 0.6),
                                   dpi=100, squeeze=False)
    for r, boundary in enumerate(boundaries):
        for c, method in enumerate(methods):
            ax = axes[r][c]
            ax.imshow(pictures[(boundary, method)], interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(method, fontsize=9)
            if c == 0:
                ax.set_ylabel(FIG7_BOUNDARIES.get(boundary, boundary), fontsize=9)
    figure.suptitle(title, fontsize=10)
    figure.tight_layout()
    figure.savefig(path)
    pyplot.close(figure)
    return path


def write_figure7_csv(path: Path, rows) -> Path:
    with open(path, "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(("boundary", "method", "azimuth", "elevation", "mean_deg", "p95_deg", "pixels"))
        writer.writerows((b, m, az, el, f"{mean:.4g}", f"{p95:.4g}", n) for b, m, az, el, mean, p95, n in rows)
    return path


def run(out_dir: Path, quick: bool = False) -> list[Path]:
    """Write paper_fig5.csv, paper_fig5_output_border.csv, paper_fig6.csv, paper_fig7.csv and their charts
    paper_fig5.png, paper_fig6.png, paper_fig7.png to out_dir; return the paths.

    quick : Figure 7 with three methods, two boundaries and one view (for tests); Figures 5 and 6 whole.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    image = ml_slice()
    zoom, shift = figure5_rows(image), figure6_rows(image)
    zoom_out = figure5_rows(image, output_border=True)
    normals, pictures = (figure7_rows(QUICK_METHODS, FIG7_VIEWS[:1], ("periodic", "mirror")) if quick
                         else figure7_rows())
    header = ("method", "factor", "rms")
    return [
        write_csv(out_dir / "paper_fig5.csv", header, zoom),
        write_csv(out_dir / "paper_fig5_output_border.csv", header, zoom_out),
        write_csv(out_dir / "paper_fig6.csv", ("method", "shift", "rms"), shift),
        plot(out_dir / "paper_fig5.png",
             [(zoom, f"Figure 5: 41² slice of ρ_ml zoomed by f, {ZOOM_BORDER} input samples masked"),
              (zoom_out, f"the same, {ZOOM_BORDER} output samples ({ZOOM_BORDER}/f input samples) masked")],
             "zoom factor f"),
        plot(out_dir / "paper_fig6.png",
             [(shift, f"Figure 6: 41² slice of ρ_ml shifted along x, {SHIFT_BORDER} samples masked")],
             "shift along x (samples)"),
        write_figure7_csv(out_dir / "paper_fig7.csv", normals),
        plot_pictures(out_dir / "paper_fig7.png", pictures,
                      f"Figure 7: angular error of the normals of ρ_ml = {FIG7_ISO} on 41³, az {FIG7_VIEWS[0][0]} "
                      f"el {FIG7_VIEWS[0][1]}, zoom {FIG7_ZOOM:g} (black 0°, white ≥ {ERROR_FULL_SCALE:g}°; blue: "
                      "no hit or alpha < 1)"),
    ]
