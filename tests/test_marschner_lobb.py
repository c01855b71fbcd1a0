"""The paper's Figure 7 experiment: iso-surface normals of the Marschner–Lobb signal on 41³.

ρ_ml is sampled on 41³ with spacing 1 (world x = i − 20, so its coordinates are x_ml = world / 20) and
drawn as the iso-surface 0.5. At each pixel whose ray hits the surface (alpha = 1: silhouette pixels,
alpha < 1, mix surface and background and are excluded) the hit P + Z f is mapped back to ρ_ml's
coordinates, and the rendered normal N is compared with the analytic one, −∇ρ/|∇ρ| there.

The errors are not those of a sphere (tests/test_iso.py: 0.1°). ρ_ml is not band-limited at 41³ (its
rings reach 0.94 of the Nyquist frequency at r = 1), so even the exact sinc interpolant of the samples
has normals degrees away from the analytic ones where the gradient is small (the crests of the rings).
Each pixel's hit is solved on its own ray (modes/iso.py), so no occlusion edge blends two surfaces. The
bounds are regression guards on the mean and 95th percentile, and the boundary comparison is the paper's claim.

`python tests/test_marschner_lobb.py` prints the table of docs/accuracy.md and writes docs/ml_angular_error.png.
"""

from pathlib import Path

import numpy as np
import pytest

from fdrender.io import image, phantoms
from fdrender.renderer import pipeline
from fdrender.run.prepare import prepare
from fdrender.scene import CameraSpec, Scene, VolumeSpec
from fdrender.verify import paper
from fdrender.verify.paper import FIG7_VIEWS as VIEWS
from fdrender.verify.paper import FIG7_ZOOM as ZOOM
from fdrender.verify.paper import normal_errors as angular_errors

N = paper.FIG7_SIZE

# What tests/test_marschner_lobb.py measured (mean, 95th percentile in degrees) with boundary =
# "mirror", sampling distance 0.25, zoom 4, warp_oversampling 1, each hit solved on its pixel's ray (before
# that, with depth and gradient warped: 17.5/86.2, 13.6/60.8, 27.6/102.8, 14.5/71.3); the test allows a margin.
MEASURED_MIRROR = {
    (30, 25): (15.8, 74.7),
    (0, 90): (13.6, 60.8),
    (45, 0): (27.0, 100.2),
    (200, -40): (13.3, 65.1),
}
# the tricubic B-spline ("cubic", its hits solved on its own interpolant the same way) on the pixels both
# hit, measured: 17.9, 15.7, 28.7, 15.2 against fourier's 15.6, 13.6, 27.3, 13.1
# a regression must show in the mean; the 95th percentile of the oblique views sits near 100 degrees
# (occlusion edges, see above), where 1.5x would be no bound at all, so it gets a margin in degrees
MEAN_MARGIN = 1.25
P95_MARGIN_DEGREES = 15.0


def ml_scene(boundary: str, sampling_distance: float = 0.25, oversampling: float = 1.0) -> Scene:
    return paper.ml_iso_scene("fourier", boundary, sampling_distance, oversampling)


def prepare_ml(scene: Scene) -> pipeline.Prepared:
    return prepare(scene, phantoms.marschner_lobb((N, N, N)))


def statistics(prepared: pipeline.Prepared, scene: Scene, azimuth: float, elevation: float):
    """(mean, 95th percentile, pixels counted, angles) of one view."""
    camera = CameraSpec(azimuth=azimuth, elevation=elevation, zoom=ZOOM)
    angle, counted, off_surface = angular_errors(pipeline.render_frame(prepared, scene, camera), camera)
    errors = angle[counted]
    return float(errors.mean()), float(np.percentile(errors, 95)), int(counted.sum()), angle, counted, off_surface


@pytest.fixture(scope="module")
def mirror():
    scene = ml_scene("mirror")
    return scene, prepare_ml(scene)


@pytest.mark.parametrize("angles", VIEWS, ids=lambda v: f"az{v[0]}-el{v[1]}")
def test_mirror_normals_stay_within_what_was_measured(mirror, angles):
    """For each Figure 7 view with the mirror boundary, over 1000 surface pixels are counted and the mean and
    95th-percentile angle to the analytic normals stay within the margins of the measured values in MEASURED_MIRROR:
    a regression guard, not an accuracy claim."""
    scene, prepared = mirror
    mean, p95, counted, *_ = statistics(prepared, scene, *angles)
    assert counted > 1000
    expected_mean, expected_p95 = MEASURED_MIRROR[angles]
    assert mean < MEAN_MARGIN * expected_mean, f"mean {mean:.2f} deg (measured {expected_mean})"
    assert p95 < min(1.5 * expected_p95, expected_p95 + P95_MARGIN_DEGREES), \
        f"95th percentile {p95:.2f} deg (measured {expected_p95})"


@pytest.mark.parametrize("angles", [(30, 25), (200, -40)], ids=lambda v: f"az{v[0]}-el{v[1]}")
def test_mirror_normals_beat_the_tricubic_interpolant(mirror, angles):
    """On the pixels both hit, the band-limited interpolant's normals are closer to the analytic ones than
    the tricubic B-spline's (each hit exact on its own interpolant, so the comparison is of interpolants)."""
    scene, prepared = mirror
    cubic_scene = paper.ml_iso_scene("cubic", "mirror")
    cubic = prepare_ml(cubic_scene)
    *_, angle, counted, _ = statistics(prepared, scene, *angles)
    *_, cubic_angle, cubic_counted, _ = statistics(cubic, cubic_scene, *angles)
    both = counted & cubic_counted
    assert both.sum() > 10000
    assert angle[both].mean() < 0.95 * cubic_angle[both].mean(), (angle[both].mean(), cubic_angle[both].mean())


def test_mirror_extension_beats_zero_padding(mirror):
    """The paper's claim: ρ_ml_ext (whole-sample mirror) gives better normals than zero padding, whose
    walls at the box make false surfaces and bend the true one near the faces."""
    scene, prepared = mirror
    zero_scene = ml_scene("zero")
    zero = prepare_ml(zero_scene)
    for angles in [(30, 25), (200, -40)]:
        mirrored = statistics(prepared, scene, *angles)
        padded = statistics(zero, zero_scene, *angles)
        assert mirrored[0] < 0.8 * padded[0] and mirrored[1] <= padded[1], (angles, mirrored[:2], padded[:2])


def test_top_view_error_is_the_sampling_of_the_signal(mirror):
    """From the top the warp is the identity and the normals follow the sinc interpolant of the samples;
    sampling ρ_ml twice as finely (81³ over the same box) cuts the error more than half: 41³ is what
    limits it, not the renderer."""
    scene, prepared = mirror
    coarse = statistics(prepared, scene, 0, 90)[0]
    fine_scene = Scene(volume=VolumeSpec(shape=(81, 81, 81), spacing=(0.5, 0.5, 0.5), boundary="mirror"),
                       render=scene.render)
    fine = prepare(fine_scene, phantoms.marschner_lobb((81, 81, 81)))
    camera = CameraSpec(azimuth=0, elevation=90, zoom=ZOOM / 2)  # the same pixels
    angle, counted, _ = angular_errors(pipeline.render_frame(fine, fine_scene, camera), camera, spacing=0.5)
    assert counted.sum() > 20000 and angle[counted].mean() < 0.5 * coarse


def _table() -> None:  # pragma: no cover - run by hand, prints docs/accuracy.md's table
    docs = Path(__file__).resolve().parent.parent / "docs"
    rows = []
    for boundary in ("mirror", "zero", "periodic"):
        for oversampling in (1.0, 2.0):
            scene = ml_scene(boundary, oversampling=oversampling)
            prepared = prepare_ml(scene)
            for angles in VIEWS:
                mean, p95, counted, angle, hit, off = statistics(prepared, scene, *angles)
                on = hit & (off < 0.01)
                rows.append((boundary, oversampling, 0.25, angles, mean, p95, counted,
                             float(angle[on].mean()), float(np.percentile(angle[on], 95)), int(on.sum())))
                print(*rows[-1], flush=True)
                if boundary == "mirror" and oversampling == 1.0 and angles == VIEWS[0]:
                    _error_image(docs / "ml_angular_error.png", angle, hit)
                if boundary == "zero" and oversampling == 1.0 and angles == VIEWS[0]:
                    _error_image(docs / "ml_angular_error_zero.png", angle, hit)
    scene = ml_scene("mirror", sampling_distance=0.1)
    mean, p95, counted, angle, hit, off = statistics(prepare_ml(scene), scene, *VIEWS[0])
    on = hit & (off < 0.01)
    print("mirror", 1.0, 0.1, VIEWS[0], mean, p95, counted, float(angle[on].mean()),
          float(np.percentile(angle[on], 95)), int(on.sum()))


def _error_image(path: Path, angle: np.ndarray, counted: np.ndarray) -> None:  # pragma: no cover
    rgba = np.ones(angle.shape + (4,), dtype=np.float32)
    rgba[..., :3] = paper.error_image(angle, counted)
    image.write_frame(path, pipeline.Frame(rgba=rgba, mode="composite"))


if __name__ == "__main__":  # pragma: no cover
    _table()
