"""`fdrender bench stability`: every method where methods fail (aliased data, wrap-around, axis switches, special views, odd shapes, extreme settings), as CSV and markdown."""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np

from fdrender.errors import FdrenderError
from fdrender.io import phantoms
from fdrender.renderer import pipeline, view
from fdrender.run.prepare import prepare
from fdrender.scene import METHODS, WINDOWS, CameraSpec, RenderSpec, Scene, TFPoint, TransferFunction, VolumeSpec
from fdrender.verify import reference

COLUMNS = ("case", "method", "setting", "metric", "value", "tolerance", "status", "message", "seconds")
TF = TransferFunction(points=(TFPoint(0.0, (1.0, 1.0, 1.0), 0.0), TFPoint(1.0, (1.0, 0.5, 0.2), 0.5)))
ALIASED = ("rho_ml", "noise", "cube")
RINGING_BOUNDARIES = ("zero", "mirror")
RINGING_VIEW = {"azimuth": 30.0, "elevation": 20.0}
WRAP_ANGLES = ((90.0, 0.0), (60.0, 30.0), (120.0, -40.0))
# Views where the factorization has a special case: axis-aligned (zero shear), the poles (up = e x r
# from the azimuth alone), rolls, and exact principal-axis ties. "oblique" is the ordinary view they
# are compared with.
SPECIAL_VIEWS = {
    "oblique (30, 20)": {"azimuth": 30, "elevation": 20},
    "axis +x (0, 0)": {"azimuth": 0, "elevation": 0},
    "axis +y (90, 0)": {"azimuth": 90, "elevation": 0},
    "axis -x (180, 0)": {"azimuth": 180, "elevation": 0},
    "elevation +90": {"azimuth": 0, "elevation": 90},
    "elevation -90": {"azimuth": 0, "elevation": -90},
    "elevation +90, azimuth 37, roll 30": {"azimuth": 37, "elevation": 90, "roll": 30},
    "roll 90 (30, 20)": {"azimuth": 30, "elevation": 20, "roll": 90},
    "roll -135 (200, -35)": {"azimuth": 200, "elevation": -35, "roll": -135},
    "x/y tie (45, 0)": {"azimuth": 45, "elevation": 0},
    "x/y/z tie (45, 35.264)": {"azimuth": 45, "elevation": math.degrees(math.atan(1 / math.sqrt(2)))},
}
SHAPE_CAMERAS = ({"azimuth": 0, "elevation": 90}, {"azimuth": 33, "elevation": -47, "roll": 12},
                 {"azimuth": 90, "elevation": 0})
# looking along x, y or z: through the thin axis of a flat volume
THROUGH_AXIS = ({"azimuth": 0, "elevation": 0}, {"azimuth": 90, "elevation": 0}, {"azimuth": 0, "elevation": 90})
FLAT_OBLIQUE = {"azimuth": 33, "elevation": -47, "roll": 12}


@dataclass(frozen=True)
class Settings:
    ml: int  # the rho_ml lattice, n^3 (the 41)
    aliased: int  # the noise and cube volumes, n^3
    ringing_zoom: float  # pixels per voxel of the ringing renders: > 1 so samples fall between voxels
    blobs: int  # the Gaussian-blob volumes of the view, axis-switch and precision cases, n^3
    wrap_boundaries: tuple[str, ...]
    orbit: tuple[float, ...]  # azimuths through the x/y switch at 45
    views: tuple[str, ...]  # keys of SPECIAL_VIEWS, the oblique one first
    shapes: tuple[tuple[int, int, int], ...]  # (nx, ny, nz): tiny, odd, prime-sized and flat
    flats: tuple[tuple[int, int, int], ...]  # (nx, ny, nz): flat volumes x-rayed against the closed form
    zoom_n: int  # the zoom case's volume, n^3, one blob of sigma zoom_n / 10
    zooms: tuple[float, ...]
    sampling_n: int  # the sampling-distance case's volume, n^3, one blob of sigma sampling_n / 8
    sampling_distances: tuple[float, ...]


FULL = Settings(ml=41, aliased=32, ringing_zoom=2.0, blobs=32, wrap_boundaries=("periodic", "zero", "mirror"),
                orbit=tuple(range(40, 51)), views=tuple(SPECIAL_VIEWS),
                shapes=((1, 64, 64), (64, 1, 64), (64, 64, 1), (3, 64, 64), (2, 2, 2), (1, 1, 1), (1, 1, 64),
                        (7, 11, 13), (17, 5, 3)),
                flats=((1, 64, 64), (64, 1, 64), (3, 64, 64), (64, 64, 1)),
                zoom_n=40, zooms=(0.25, 0.5, 1.0, 2.0, 5.0, 20.0),
                sampling_n=24, sampling_distances=(2.0, 1.0, 0.5, 0.1, 0.01))
# every case, method and window at sizes a test can afford; the closed-form cases keep FULL's volumes so
# that one tolerance serves both
QUICK = Settings(ml=17, aliased=12, ringing_zoom=1.5, blobs=24, wrap_boundaries=("periodic",),
                 orbit=tuple(range(43, 48)),
                 views=("oblique (30, 20)", "axis +y (90, 0)", "elevation -90", "elevation +90, azimuth 37, roll 30",
                        "x/y/z tie (45, 35.264)"),
                 shapes=((1, 24, 24), (3, 24, 24), (2, 2, 2), (1, 1, 1), (7, 11, 13), (17, 5, 3)),
                 flats=((1, 64, 64), (3, 64, 64)),
                 zoom_n=40, zooms=(0.25, 4.0), sampling_n=24, sampling_distances=(2.0, 0.05))

# Tolerances, stated once. A table keyed by method is measured per method ("*": methods not measured yet).
RINGING_MAX = 1.0  # overshoot/undershoot beyond the data range, as a fraction of it: past this, broken
# Hann and Hamming fall smoothly to the Nyquist rate, so they may not ring more than no window (by this
# fraction of the range). Tukey keeps the inner part of the band flat and its taper rings by itself (the
# windowed cube overshoots by ~0.2 of its range even where the filter cannot): it is measured, not bounded.
SMOOTH_WINDOWS = ("hann", "hamming")
WINDOW_SLACK = 0.02
WINDOW_EFFECT = 1e-3  # the least change (of a data range of 1) a window must make to an aliased volume's MIP
WRAP_MAX = 1e-3  # of the frame's peak, far from the blob (its own tail there is < 1e-4)
# change across the switch / median change between neighbouring frames. Classic shear-warp samples the
# voxel slices of the principal axis, so at the switch every ray's samples move at once (1.4-1.5
# measured): its known flaw, bounded so that it cannot grow unseen
POPPING_MAX = {"standard": 2.0, "*": 1.5}
VIEW_RATIO_MAX = 3.0  # a special view's error / the same method's error at the ordinary oblique view
VIEW_FLOOR = 1e-5  # ... or below this relative RMS whatever the oblique view gets
# About twice the largest of the quick and full runs (bench/results/stability.md). The spatial methods'
# errors are their filters' on blobs of sigma 1.7-2.3 voxels (views), 4 (zoom) and 3 (sampling distance).
VIEW_ERROR = {"fourier": 2e-4, "linear": 0.08, "catmull-rom": 0.015, "bspline": 0.1, "cubic": 3e-3,
              "d0c3-4ef": 0.01, "standard": 0.1, "*": 0.1}
# the thin axis holds one sample where the closed form integrates the blob across it: 1 / (24 sigma^2) = 6.5e-4
FLAT_ERROR = {"fourier": 3e-3, "linear": 4e-3, "catmull-rom": 3e-3, "bspline": 7e-3, "cubic": 3e-3,
              "d0c3-4ef": 3e-3, "standard": 0.02, "*": 0.02}
ZOOM_ERROR = {"fourier": 1e-4, "linear": 0.03, "catmull-rom": 5e-4, "bspline": 0.04, "cubic": 1e-4,
              "d0c3-4ef": 3e-4, "standard": 0.04, "*": 0.05}
SAMPLING_ERROR = {"fourier": 1e-4, "linear": 0.03, "catmull-rom": 1e-3, "bspline": 0.05, "cubic": 2e-4,
                  "d0c3-4ef": 1e-3, "standard": 0.05, "*": 0.05}
PRECISION_MAX = 1e-5  # max |float32 - float64| / max |float64|


@dataclass(frozen=True)
class Outcome:
    """One measured case: a number against its tolerance, or why there is none."""

    case: str
    method: str
    setting: str
    metric: str
    value: float  # nan when the case was refused or raised
    tolerance: float
    status: str  # {'pass', 'fail', 'refused'}
    message: str  # the refusal or failure; empty on a pass
    seconds: float


class NonFinite(Exception):
    """A frame holds NaN or infinity: always a failure, never a refusal."""


class _Worse(Exception):
    """A relation a case's number must keep did not hold: a failure, with the number and why."""

    def __init__(self, message: str, value: float = math.nan):
        super().__init__(message)
        self.value = value


def tolerance(table: dict[str, float], method: str) -> float:
    return table.get(method, table["*"])


def frame(volume: np.ndarray, camera: CameraSpec, method: str, boundary: str = "zero", window: str = "none",
          **render) -> np.ndarray:
    """The (H, W, 4) frame of a (z, y, x) volume through prepare and render_frame; NonFinite on NaN/inf."""
    scene = Scene(volume=VolumeSpec(shape=volume.shape[::-1], boundary=boundary, window=window),
                  render=RenderSpec(method=method, **render), transfer_function=TF)
    rgba = pipeline.render_frame(prepare(scene, volume), scene, camera).rgba
    if not np.isfinite(rgba).all():
        raise NonFinite(f"{np.count_nonzero(~np.isfinite(rgba))} of {rgba.size} values are NaN or infinite")
    return rgba


def relative_rms(image: np.ndarray, ref: np.ndarray) -> float:
    return float(np.sqrt(np.sum((image - ref) ** 2) / np.sum(ref**2)))


def xray_error(volume_shape: tuple[int, int, int], blobs, camera: CameraSpec, method: str, boundary: str = "zero",
               **render) -> float:
    """Relative RMS of the x-ray of Gaussian blobs in an (nx, ny, nz) box against reference.gaussian_xray."""
    volume = phantoms.gaussian_blobs(volume_shape, (1, 1, 1), blobs).astype(np.float32)
    image = frame(volume, camera, method, boundary, mode="xray", **render)[..., 0]
    return relative_rms(image, reference.gaussian_xray(camera, image.shape[::-1], volume_shape, (1, 1, 1), blobs))


# --- aliased input: ringing ---------------------------------------------------------------------------

@lru_cache(maxsize=8)
def aliased_volume(name: str, n: int) -> np.ndarray:
    """(n, n, n) float32 data a band-limited interpolant must ring on: 'rho_ml' (aliased at 41^3),
    'noise' (uniform, seeded), 'cube' (1 inside the central half, 0 outside: hard edges)."""
    if name == "rho_ml":
        data = phantoms.marschner_lobb((n, n, n))
    elif name == "noise":
        data = np.random.default_rng(5).random((n, n, n))
    elif name == "cube":
        data = np.zeros((n, n, n))
        data[n // 4:n - n // 4, n // 4:n - n // 4, n // 4:n - n // 4] = 1.0
    else:
        raise ValueError(f"unknown aliased volume {name!r} (expected one of {', '.join(ALIASED)})")
    return np.ascontiguousarray(data, dtype=np.float32)


@lru_cache(maxsize=None)
def ringing_frames(method: str, name: str, boundary: str, window: str, settings: Settings) -> tuple[float, np.ndarray]:
    """The larger of the overshoot above the data's largest value and the undershoot below its smallest,
    over the MIP of the data and of its negative (the minimum along each ray), as a fraction of the data
    range; and the MIP itself."""
    data = aliased_volume(name, settings.ml if name == "rho_ml" else settings.aliased)
    camera = CameraSpec(zoom=settings.ringing_zoom, **RINGING_VIEW)
    beyond, images = 0.0, []
    for sign, limit in ((1.0, float(data.max())), (-1.0, -float(data.min()))):
        rgba = frame(sign * data, camera, method, boundary, window, mode="mip", sampling_distance=0.5)
        inside = rgba[..., 3] > 0  # rays that miss the box are 0, not a minimum
        beyond = max(beyond, float(rgba[..., 0][inside].max()) - limit)
        images.append(rgba[..., 0])
    return max(beyond, 0.0) / float(data.max() - data.min()), images[0]


def ringing_case(method: str, name: str, boundary: str, window: str, settings: Settings) -> tuple[float, float, str]:
    value, image = ringing_frames(method, name, boundary, window, settings)
    if window == "none":
        return value, RINGING_MAX, ""
    plain, plain_image = ringing_frames(method, name, boundary, "none", settings)
    # a low-pass changes every aliased volume's MIP; one that changes nothing was not applied
    if np.abs(image - plain_image).max() < WINDOW_EFFECT:
        raise _Worse("the window changes nothing in the frame (is volume.window applied for this method?)", value)
    if window in SMOOTH_WINDOWS and value > plain + WINDOW_SLACK:
        raise _Worse(f"the window rings more than no window ({value:.3g} > {plain:.3g} + {WINDOW_SLACK})", value)
    # a ratio to next to nothing (a filter that does not ring) says nothing
    return value, RINGING_MAX, f"{value / plain:.2f}x of no window" if plain > 0.01 else ""


# --- periodic wrap-around -----------------------------------------------------------------------------

def wrap_leak(method: str, boundary: str) -> float:
    """A blob (sigma 2) 4 sigma from the +x face of a 32x24x24 volume: the x-ray far from it (near the -x
    face, > 12 voxels from its ray), relative to the frame's peak, the largest over three shears."""
    shape = (32, 24, 24)
    centre = np.array([8.0, 0.0, 0.0])
    volume = phantoms.gaussian_blobs(shape, (1, 1, 1), [(tuple(centre), 2.0, 1.0)]).astype(np.float32)
    leak = 0.0
    for azimuth, elevation in WRAP_ANGLES:
        camera = CameraSpec(azimuth=azimuth, elevation=elevation, size=(60, 60))
        image = frame(volume, camera, method, boundary, mode="xray")[..., 0]
        forward = view.camera_frame(camera)[0]
        origins = view.pixel_origins(camera, (60, 60), (1, 1, 1))
        distance = np.linalg.norm(np.cross(origins - centre, forward), axis=-1)
        if not image[distance < 1].min() > 4.0:  # the blob itself: sqrt(2 pi) 2 = 5.0 through its centre
            raise _Worse(f"the blob is missing at (azimuth {azimuth:g}, elevation {elevation:g}): "
                         f"{image[distance < 1].min():.3g} on its ray, expected ~5.0")
        leak = max(leak, float(np.abs(image[distance > 12]).max() / image.max()))
    return leak


# --- principal-axis switch ----------------------------------------------------------------------------

def popping(method: str, settings: Settings, along: str = "azimuth") -> float:
    """Composite frames at settings.orbit angles through a principal-axis switch at 45: azimuth (elevation
    15, the x/y switch) or elevation (azimuth 0, the x/z switch). The RMS change between the two frame
    pairs around 45 over the median change between neighbours."""
    n = settings.blobs
    volume = phantoms.gaussian_blobs((n, n, n), (1, 1, 1), [((3.0, -2.0, 1.0), 3.0, 1.0),
                                                           ((-5.0, 4.0, -2.0), 2.5, 0.6)]).astype(np.float32)
    size = (2 * n - 4, 2 * n - 4)
    fixed = {"azimuth": {"elevation": 15}, "elevation": {"azimuth": 0}}[along]
    frames = [frame(volume, CameraSpec(size=size, **fixed, **{along: a}), method, mode="composite",
                    sampling_distance=0.5) for a in settings.orbit]
    changes = np.array([np.sqrt(np.mean((b - a) ** 2)) for a, b in zip(frames, frames[1:], strict=False)])
    at_switch = [i for i, a in enumerate(settings.orbit[:-1]) if a < 45 <= settings.orbit[i + 1] or a == 45]
    return float(changes[at_switch].max() / np.median(changes))


# --- special views ------------------------------------------------------------------------------------

def inner_blobs(n: int) -> list[reference.Blob]:
    """Gaussians of sigma up to n/14 kept 6 sigma inside the n^3 box: e^-18 at the faces, so the rays
    along a face (a tie of every axis-aligned view) see nothing a box edge could decide."""
    half = n / 2
    layout = [((0.0, 0.0, 0.0), 2.5, 1.0), ((0.7, -0.5, 0.4), 1.5, 0.8), ((-0.6, 0.6, -0.5), 2.0, -0.5),
              ((0.5, 0.8, -0.9), 1.8, 0.6)]
    out = []
    for fraction, sigma, amplitude in layout:
        sigma = min(sigma, n / 14)
        out.append((tuple(f * (half - 6 * sigma) for f in fraction), sigma, amplitude))
    return out


def view_error(method: str, view_name: str, settings: Settings) -> float:
    n = settings.blobs
    return xray_error((n, n, n), inner_blobs(n), CameraSpec(**SPECIAL_VIEWS[view_name]), method)


def view_case(method: str, view_name: str, settings: Settings) -> tuple[float, float, str]:
    value = view_error(method, view_name, settings)
    cap = tolerance(VIEW_ERROR, method)
    if view_name.startswith("oblique"):
        return value, cap, ""
    oblique = view_error(method, "oblique (30, 20)", settings)
    relative = max(VIEW_RATIO_MAX * oblique, VIEW_FLOOR)
    if value > relative:
        raise _Worse(f"{value:.3g} is more than {VIEW_RATIO_MAX:g}x the oblique view's {oblique:.3g}", value)
    return value, cap, f"{value / oblique:.2f}x of oblique"


# Perspective views (docs/design.md §1): the eye PERSPECTIVE_RADII box radii from the target, or one voxel unit
# outside a face ("face"), in views where the perspective factorization has its own cases.
PERSPECTIVE_RADII = 1.5
PERSPECTIVE_VIEWS = {
    "oblique (30, 20), eye 1.5 radii": ({"azimuth": 30, "elevation": 20}, PERSPECTIVE_RADII),
    "axis +x (0, 0), eye 1 voxel from the face": ({"azimuth": 0, "elevation": 0}, "face"),
    "elevation +90, eye 1 voxel from the face": ({"azimuth": 0, "elevation": 90}, "face"),
    "before the x/y switch (44.9, 0), eye 1.5 radii": ({"azimuth": 44.9, "elevation": 0}, PERSPECTIVE_RADII),
    "after the x/y switch (45.1, 0), eye 1.5 radii": ({"azimuth": 45.1, "elevation": 0}, PERSPECTIVE_RADII),
}


def perspective_case(method: str, view_name: str, settings: Settings) -> tuple[float, float, str]:
    """X-ray of the inner blobs in perspective against the closed form along each pixel's ray: within the method's
    view tolerance and VIEW_RATIO_MAX x its orthographic oblique error (in parentheses)."""
    n = settings.blobs
    angles, distance = PERSPECTIVE_VIEWS[view_name]
    if distance == "face":
        distance = n / 2 + 1.0
    else:
        distance = distance * n * math.sqrt(3) / 2
    camera = CameraSpec(**angles, projection="perspective", distance=distance)
    value = xray_error((n, n, n), inner_blobs(n), camera, method)
    oblique = view_error(method, "oblique (30, 20)", settings)
    if value > max(VIEW_RATIO_MAX * oblique, VIEW_FLOOR):
        raise _Worse(f"{value:.3g} is more than {VIEW_RATIO_MAX:g}x the orthographic oblique view's {oblique:.3g}", value)
    return value, tolerance(VIEW_ERROR, method), f"{value / oblique:.2f}x of oblique"


# --- tiny, odd, prime-sized and flat volumes ----------------------------------------------------------

def shape_frames(method: str, shape: tuple[int, int, int]) -> float:
    """Composite, x-ray and MIP of seeded noise from SHAPE_CAMERAS: the count of frames that show nothing
    (no pixel with A > 0); a NaN raises."""
    volume = np.random.default_rng(sum(shape)).random(shape[::-1]).astype(np.float32)
    empty = 0
    for mode in ("composite", "xray", "mip"):
        for camera in SHAPE_CAMERAS:
            empty += int(frame(volume, CameraSpec(**camera), method, mode=mode)[..., 3].max() <= 0)
    return float(empty)


def flat_error(method: str, shape: tuple[int, int, int], through: bool) -> float:
    """X-ray of a blob of sigma n/8 (nearly constant across the thin axis), mirror boundary, against the
    closed form clipped to the box: through the thin axis, or obliquely."""
    camera = CameraSpec(**(THROUGH_AXIS[int(np.argmin(shape))] if through else FLAT_OBLIQUE))
    return xray_error(shape, [((0.0, 0.0, 0.0), max(shape) / 8, 1.0)], camera, method, boundary="mirror")


# --- zoom, sampling distance, precision ---------------------------------------------------------------

def zoom_error(method: str, zoom: float, settings: Settings) -> float:
    """X-ray of one blob of sigma n/10 (5 sigma inside the box), a 32x32 image at the centre."""
    n = settings.zoom_n
    camera = CameraSpec(azimuth=30, elevation=20, zoom=zoom, size=(32, 32))
    return xray_error((n, n, n), [((0.3, -0.2, 0.1), n / 10, 1.0)], camera, method)


def low_pass_loss(sigma: float, zoom: float) -> float:
    """Relative RMS that an ideal low-pass at the pixel Nyquist rate (zoom / 2 cycles per voxel) takes from
    the x-ray of a Gaussian blob of std sigma voxels: sqrt(1 - erf(2 pi sigma f_c)^2), the energy of its
    2-D Gaussian spectrum outside the square |f_x|, |f_y| < f_c. Minification must lose this; zoom >= 1 nothing."""
    if zoom >= 1:
        return 0.0
    return math.sqrt(1 - math.erf(2 * math.pi * sigma * zoom / 2) ** 2)


def zoom_tolerance(method: str, zoom: float, settings: Settings) -> float:
    return tolerance(ZOOM_ERROR, method) + low_pass_loss(settings.zoom_n / 10, zoom)


def sampling_error(method: str, sampling_distance: float, settings: Settings) -> float:
    """X-ray of one blob of sigma n/8, 9x9 pixels at the centre: a band-limited integrand, so even the
    rectangle rule at sampling distance 2 is close."""
    n = settings.sampling_n
    camera = CameraSpec(azimuth=30, elevation=20, size=(9, 9))
    return xray_error((n, n, n), [((0.3, -0.2, 0.1), n / 8, 1.0)], camera, method,
                      sampling_distance=sampling_distance)


def precision_difference(method: str, mode: str, settings: Settings) -> float:
    """max |float32 - float64| over max |float64| of one view of a blob."""
    n = settings.blobs
    volume = phantoms.gaussian_blobs((n, n - 4, n + 4), (1, 1, 1), [((1.0, -2.0, 0.5), 3.0, 1.0)])
    camera = CameraSpec(azimuth=70, elevation=-30, roll=10)
    single = frame(volume.astype(np.float32), camera, method, mode=mode)
    double = frame(volume, camera, method, mode=mode, precision="float64")
    return float(np.abs(single - double).max() / np.abs(double).max())


# --- the run ------------------------------------------------------------------------------------------

def attempt(case: str, method: str, setting: str, metric: str,
            measure: Callable[[], float | tuple[float, float, str]], tol: float | None = None) -> Outcome:
    """Run one measurement; never raises. measure returns a value (checked against tol) or
    (value, tolerance, note). An FdrenderError is a refusal, anything else (NaN included) a failure."""
    started = time.perf_counter()

    def unmeasured(status: str, message: str, value: float = math.nan) -> Outcome:
        return Outcome(case, method, setting, metric, value, math.nan if tol is None else tol, status, message,
                       time.perf_counter() - started)

    try:
        result = measure()
    except FdrenderError as err:
        return unmeasured("refused", _one_line(err))
    except _Worse as err:
        return unmeasured("fail", _one_line(err), err.value)
    except Exception as err:  # noqa: BLE001 - the report records every other failure and goes on
        return unmeasured("fail", f"{type(err).__name__}: {_one_line(err)}")
    value, tol, note = result if isinstance(result, tuple) else (result, tol, "")
    seconds = time.perf_counter() - started
    if not math.isfinite(value):
        return Outcome(case, method, setting, metric, value, tol, "fail", "the measured value is not finite", seconds)
    status = "pass" if value <= tol else "fail"
    message = note if status == "pass" else f"{value:.3g} exceeds the tolerance {tol:.3g}" + (f"; {note}" if note else "")
    return Outcome(case, method, setting, metric, value, tol, status, message, seconds)


def _one_line(err: Exception) -> str:
    return " ".join(str(err).split()) or type(err).__name__


def measure_all(settings: Settings, methods=METHODS, windows=WINDOWS) -> list[Outcome]:
    """Every case for every method, in the order of the report."""
    out: list[Outcome] = []
    ringing_frames.cache_clear()
    for method in methods:
        for name in ALIASED:
            for boundary in RINGING_BOUNDARIES:
                for window in windows:
                    out.append(attempt("ringing", method, f"{name}, {boundary}, {window}",
                                       "overshoot beyond the data range / range",
                                       lambda m=method, d=name, b=boundary, w=window: ringing_case(m, d, b, w, settings)))
        for boundary in settings.wrap_boundaries:
            out.append(attempt("wrap-around", method, boundary, "x-ray far from the blob / peak",
                               lambda m=method, b=boundary: wrap_leak(m, b), WRAP_MAX))
        for along, fixed in (("azimuth", "elevation 15"), ("elevation", "azimuth 0")):
            out.append(attempt("axis switch", method, f"{along} {settings.orbit[0]:g}..{settings.orbit[-1]:g}, {fixed}",
                               "change at 45 / median change", lambda m=method, a=along: popping(m, settings, a),
                               tolerance(POPPING_MAX, method)))
        for view_name in settings.views:
            out.append(attempt("views", method, view_name, "x-ray relative RMS vs closed form",
                               lambda m=method, v=view_name: view_case(m, v, settings)))
        for view_name in PERSPECTIVE_VIEWS:
            out.append(attempt("perspective", method, view_name, "x-ray relative RMS vs closed form",
                               lambda m=method, v=view_name: perspective_case(m, v, settings)))
        for shape in settings.shapes:
            out.append(attempt("shapes", method, "x".join(map(str, shape)), "frames with nothing in view (of 9)",
                               lambda m=method, s=shape: shape_frames(m, s), 0.0))
        for shape in settings.flats:
            for through in (True, False):
                out.append(attempt("flat x-ray", method, f"{'x'.join(map(str, shape))}, "
                                   f"{'through the thin axis' if through else 'oblique'}, mirror",
                                   "x-ray relative RMS vs closed form",
                                   lambda m=method, s=shape, t=through: flat_error(m, s, t), tolerance(FLAT_ERROR, method)))
        for zoom in settings.zooms:
            out.append(attempt("zoom", method, f"zoom {zoom:g}", "x-ray relative RMS vs closed form",
                               lambda m=method, z=zoom: zoom_error(m, z, settings), zoom_tolerance(method, zoom, settings)))
        for sd in settings.sampling_distances:
            out.append(attempt("sampling distance", method, f"sampling distance {sd:g}",
                               "x-ray relative RMS vs closed form",
                               lambda m=method, s=sd: sampling_error(m, s, settings), tolerance(SAMPLING_ERROR, method)))
        for mode in ("xray", "composite"):
            out.append(attempt("precision", method, mode, "max |float32 - float64| / max",
                               lambda m=method, md=mode: precision_difference(m, md, settings), PRECISION_MAX))
    ringing_frames.cache_clear()  # the MIPs were kept only to compare windows with no window
    return out


# --- the report ---------------------------------------------------------------------------------------

CASES = {
    "ringing": "Aliased input: rho_ml (its 41^3 lattice is the classic aliased one), seeded uniform noise and a "
               "hard-edged cube (1 in the central half). MIP of the data and of its negative at (azimuth 30, "
               "elevation 20), sampling distance 0.5, zoom > 1: how far the interpolant goes above the largest "
               "voxel or below the smallest, as a fraction of the data range, for each window and boundary. "
               f"Tolerance {RINGING_MAX:g} (beyond it a render is broken); a window must change the frame (else it "
               f"was not applied), and {' and '.join(SMOOTH_WINDOWS)} must not ring more than no window + "
               f"{WINDOW_SLACK:g}; Tukey's flat band and short taper ring by themselves, so it is measured only. "
               "In parentheses: the value against no window.",
    "wrap-around": "A blob (sigma 2) 4 sigma from the +x face of a 32x24x24 volume, x-ray at three shears: the "
                   "largest value more than 12 voxels from the blob's ray (near the -x face) over the frame's "
                   f"peak. The blob's own tail there is < 1e-4; a wrap of the blob would be ~1. Tolerance {WRAP_MAX:g}.",
    "axis switch": "Composite orbits through azimuth 45 (elevation 15: the x/y principal-axis switch) and "
                   "elevation 45 (azimuth 0: the x/z switch), 1 degree steps, two Gaussian blobs: the RMS "
                   "change between neighbouring frames at the switch over the median "
                   "change. Tolerance 1.5 (no popping); classic shear-warp ('standard') 2.0: it samples the voxel "
                   "slices of the principal axis, so every ray's samples move at the switch.",
    "views": "X-ray of Gaussian blobs kept 6 sigma inside the box, against the closed form "
             "(reference.gaussian_xray), relative RMS: axis-aligned views, the poles, rolls and exact "
             f"principal-axis ties. Each must be within {VIEW_RATIO_MAX:g}x the same method's error at the "
             "ordinary oblique view (in parentheses) and within the method's tolerance (the last row).",
    "perspective": "X-ray of the same blobs in perspective (the eye 1.5 box radii from the target, or one voxel "
                   "unit outside a face), against the closed form along each pixel's ray: an oblique view, views "
                   "along an axis with the eye at the face, and 0.1 degrees either side of the x/y principal-axis "
                   f"switch. Each within {VIEW_RATIO_MAX:g}x the method's orthographic oblique error (in "
                   "parentheses) and the views' tolerance; 'standard' has no perspective (refused).",
    "shapes": "Tiny, odd, prime-sized and flat volumes of seeded noise, composite/x-ray/MIP from 3 views "
              "(a pole, an oblique roll, a side): frames with nothing in view. NaN/inf anywhere is a failure.",
    "flat x-ray": "Flat volumes (thin axis mirrored, so the data is constant across it), x-ray of a wide blob "
                  "against the closed form clipped to the box, relative RMS.",
    "zoom": "X-ray of one blob (sigma n/10) against the closed form, relative RMS, zoom 0.25 (minification) "
            "to 20. Below zoom 1 the tolerance adds what an ideal low-pass at the pixel Nyquist rate must "
            "take from the blob (low_pass_loss); cells show value / tolerance.",
    "sampling distance": "X-ray of one blob (sigma n/8) against the closed form, relative RMS, sampling "
                         "distance 2.0 to 0.01.",
    "precision": f"The same view in float32 and float64: max difference over max value. Tolerance {PRECISION_MAX:g}.",
}


def write_csv(outcomes: list[Outcome], path: Path) -> Path:
    with path.open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(COLUMNS)
        for o in outcomes:
            writer.writerow([o.case, o.method, o.setting, o.metric, f"{o.value:.4g}", f"{o.tolerance:.4g}", o.status,
                             o.message, f"{o.seconds:.3f}"])
    return path


def _cell(o: Outcome, show_tolerance: bool) -> str:
    if o.status == "refused":
        return "refused"
    if not math.isfinite(o.value):
        return "**fail**"
    text = f"{o.value:.3g}" + (f" / {o.tolerance:.2g}" if show_tolerance else "")
    if o.status == "fail":
        return f"**{text} fail**"
    note = o.message.split(" of ")[0] if o.message.endswith((" of no window", " of oblique")) else ""
    return f"{text} ({note})" if note else text


def summary(outcomes: list[Outcome]) -> str:
    """One line: how many cases passed, failed and were refused."""
    count = {status: sum(o.status == status for o in outcomes) for status in ("pass", "fail", "refused")}
    return f"{len(outcomes)} cases: {count['pass']} pass, {count['fail']} fail, {count['refused']} refused"


def write_markdown(outcomes: list[Outcome], path: Path, settings_name: str, seconds: float) -> Path:
    """A table per case (a row per setting, a column per method), then every failure and refusal in full."""
    methods = list(dict.fromkeys(o.method for o in outcomes))
    lines = ["# Stability where methods fail", "",
             f"Written by `fdrender bench stability{' --quick' if settings_name == 'quick' else ''}` "
             f"({settings_name} settings, {seconds:.0f} s): {summary(outcomes)}. Every case renders through "
             "`fdrender.run.prepare.prepare` and `render_frame`. A case passes when its number is finite and "
             "within its stated tolerance; an `FdrenderError` is a refusal (its message below), any other exception, NaN "
             "or infinity a failure. The numbers are in stability.csv.", ""]
    for case, text in CASES.items():
        mine = [o for o in outcomes if o.case == case]
        if not mine:
            continue
        by_key = {(o.setting, o.method): o for o in mine}
        settings_order = list(dict.fromkeys(o.setting for o in mine))
        varies = any(len({o.tolerance for o in mine if o.method == m and math.isfinite(o.tolerance)}) > 1
                     for m in methods)
        lines += [f"## {case}", "", text, "", f"{mine[0].metric}.", "",
                  "| setting | " + " | ".join(methods) + " |", "|---" * (len(methods) + 1) + "|"]
        for setting in settings_order:
            cells = [_cell(by_key[setting, m], varies) if (setting, m) in by_key else "" for m in methods]
            lines.append(f"| {setting} | " + " | ".join(cells) + " |")
        if not varies:
            tolerances = [next((f"{o.tolerance:.2g}" for o in mine if o.method == m and math.isfinite(o.tolerance)),
                               "") for m in methods]
            lines.append("| *tolerance* | " + " | ".join(tolerances) + " |")
        lines.append("")
    problems = [o for o in outcomes if o.status != "pass"]
    lines += ["## Failures and refusals", ""]
    lines += [f"- {o.status}: {o.case}, {o.method}, {o.setting}: {o.message}" for o in problems] or ["None."]
    path.write_text("\n".join(lines) + "\n")
    return path


def run(out_dir: Path, quick: bool = False) -> tuple[list[Path], list[Outcome]]:
    """Measure every case for every method; write stability.csv and stability.md to out_dir.

    Returns the paths written and the outcomes (the caller decides what a failure means).
    """
    settings = QUICK if quick else FULL
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    outcomes = measure_all(settings)
    seconds = time.perf_counter() - started
    paths = [write_csv(outcomes, out_dir / "stability.csv"),
             write_markdown(outcomes, out_dir / "stability.md", "quick" if quick else "full", seconds)]
    return paths, outcomes
