"""Stability where methods fail: wrap-around, axis switches, odd shapes, extreme settings.

Every case renders within a stated tolerance or fails with a clear message; none crashes or returns NaN.
"""

import csv
import math

import numpy as np
import pytest
from cli_support import run

from fdrender.errors import SceneError
from fdrender.io import phantoms
from fdrender.renderer import pipeline
from fdrender.run.prepare import prepare
from fdrender.scene import METHODS, WINDOWS, CameraSpec, RenderSpec, Scene, TFPoint, TransferFunction, VolumeSpec
from fdrender.verify import reference, stability

TF = TransferFunction(points=(TFPoint(0.0, (1.0, 1.0, 1.0), 0.0), TFPoint(1.0, (1.0, 0.5, 0.2), 0.5)))


def render(volume, camera, boundary="zero", **render):
    shape = volume.shape[::-1]
    scene = Scene(volume=VolumeSpec(shape=shape, boundary=boundary), render=RenderSpec(**render),
                  transfer_function=TF)
    return pipeline.render_frame(prepare(scene, volume.astype(np.float32)), scene, camera)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("angles", [(90, 0), (60, 30), (120, -40)])
def test_periodic_boundary_never_wraps_content_to_the_opposite_face(angles, method):
    """A blob 4 sigma from the +x face of a periodic volume (so the periodic data is smooth across the
    wrap): whatever the shear, nothing of it appears near the -x face. (Data that jumps at the wrap
    rings on both sides of the jump, as the periodic sinc interpolant must; that is not wrap-around.)"""
    shape = (32, 24, 24)
    volume = phantoms.gaussian_blobs(shape, (1, 1, 1), [((8.0, 0.0, 0.0), 2.0, 1.0)])
    frame = render(volume, CameraSpec(azimuth=angles[0], elevation=angles[1], size=(60, 60)),
                   boundary="periodic", mode="xray", method=method)
    from fdrender.renderer import view

    # where each pixel's ray is, along x, where it crosses the blob's depth: far from the blob means
    # near the -x face
    _, right, up = view.camera_frame(CameraSpec(azimuth=angles[0], elevation=angles[1]))
    origins = view.pixel_origins(CameraSpec(azimuth=angles[0], elevation=angles[1]), (60, 60), (1, 1, 1))
    distance = np.linalg.norm(np.cross(origins - np.array([8.0, 0.0, 0.0]),
                                       np.cross(right, up)), axis=-1)
    image = frame.rgba[..., 0]
    assert image[distance < 1].min() > 4.0  # the blob: sqrt(2 pi) 2 = 5.0 through its centre
    # the data is e^-8 (8e-4 of the peak) at the face, so the wrap holds a jump that small; its ringing
    # reaches 1.1e-4 of the peak at the far face (measured; 3.4e-4 for bspline, the most); a wrap of the blob
    # itself would be ~1
    assert image[distance > 12].max() < 1e-3 * image.max()


@pytest.mark.parametrize("method", METHODS)
def test_no_popping_when_the_orbit_crosses_a_principal_axis_switch(method):
    """Azimuth 40..50 in 1 degree steps crosses the x/y switch at 45: the change between neighbouring
    frames there is no larger than elsewhere (1.01 of the median for every resampling method). Classic
    shear-warp samples the voxel slices of the principal axis, so all its samples move at the switch: 1.47."""
    shape = (32, 32, 32)
    volume = phantoms.gaussian_blobs(shape, (1, 1, 1), [((3.0, -2.0, 1.0), 3.0, 1.0), ((-5.0, 4.0, -2.0), 2.5, 0.6)])
    frames = [render(volume, CameraSpec(azimuth=a, elevation=15, size=(60, 60)), mode="composite",
                     sampling_distance=0.5, method=method).rgba for a in np.arange(40, 51)]
    changes = np.array([np.sqrt(np.mean((b - a) ** 2)) for a, b in zip(frames, frames[1:], strict=False)])
    switch = changes[4:6]  # 44 -> 45 -> 46
    assert switch.max() < (1.6 if method == "standard" else 1.1) * np.median(changes)


@pytest.mark.parametrize("shape", [(1, 64, 64), (64, 1, 64), (2, 2, 2), (7, 11, 13), (3, 64, 64), (17, 5, 3)])
@pytest.mark.parametrize("mode", ["composite", "xray", "mip"])
def test_tiny_odd_prime_and_flat_volumes_render_finite_frames(shape, mode):
    """Volumes one or two samples thick, tiny, or of odd and prime sizes render finite frames with something in view,
    in every mode and from the top, an oblique rolled view and the side: shapes the FFT and the warp handle by
    special cases."""
    volume = np.random.default_rng(sum(shape)).random(shape[::-1])
    for camera in (CameraSpec(azimuth=0, elevation=90), CameraSpec(azimuth=33, elevation=-47, roll=12),
                   CameraSpec(azimuth=90, elevation=0)):
        frame = render(volume, camera, mode=mode)
        assert np.isfinite(frame.rgba).all()
        assert frame.rgba[..., 3].max() > 0  # something of the volume is in view


@pytest.mark.parametrize("zoom", [0.25, 0.5, 20.0])
def test_extreme_zoom_stays_finite_and_sane(zoom):
    """At zoom 0.25, 0.5 and 20 the x-ray of a Gaussian stays finite and its peak is the closed-form central line
    integral sqrt(2 pi) sigma, within 5 % (25 % when minifying, where the low pass takes its share)."""
    volume = phantoms.gaussian_blobs((16, 16, 16), (1, 1, 1), [((0.0, 0.0, 0.0), 2.5, 1.0)])
    frame = render(volume, CameraSpec(azimuth=30, elevation=20, zoom=zoom), mode="xray")
    peak = 1.0 * np.sqrt(2 * np.pi) * 2.5  # the central line integral
    assert np.isfinite(frame.rgba).all()
    assert frame.rgba[..., 0].max() == pytest.approx(peak, rel=0.05 if zoom >= 1 else 0.25)


@pytest.mark.parametrize("sampling_distance", [2.0, 1.0, 0.01])
def test_extreme_sampling_distances_integrate_the_same(sampling_distance):
    """At sampling distances 2, 1 and 0.01 the central x-ray of a band-limited Gaussian equals its closed-form line
    integral within 0.2 %: the rectangle rule is exact for it, and a tiny step does not accumulate error."""
    volume = phantoms.gaussian_blobs((16, 16, 16), (1, 1, 1), [((0.0, 0.0, 0.0), 2.5, 1.0)])
    frame = render(volume, CameraSpec(azimuth=30, elevation=20, size=(9, 9)), mode="xray",
                   sampling_distance=sampling_distance)
    # a band-limited integrand: the rectangle rule is exact well beyond its Nyquist rate
    assert frame.rgba[4, 4, 0] == pytest.approx(np.sqrt(2 * np.pi) * 2.5, rel=2e-3)


@pytest.mark.parametrize("method", METHODS)
def test_float32_and_float64_agree(method):
    """For every method, the float32 composite frame agrees with the float64 one within 2e-6, so single precision
    costs no visible accuracy."""
    volume = phantoms.gaussian_blobs((24, 20, 28), (1, 1, 1), [((1.0, -2.0, 0.5), 3.0, 1.0)])
    camera = CameraSpec(azimuth=70, elevation=-30, roll=10)
    single = render(volume, camera, mode="composite", method=method).rgba
    double = render(volume, camera, mode="composite", precision="float64", method=method).rgba
    np.testing.assert_allclose(single, double, atol=2e-6)


# Relative RMS of the x-ray of Gaussian blobs against the closed form at the special views below: measured
# (24^3, sigma 1.7) 6.9e-5-8.1e-5 fourier, 0.047 linear, 0.0075 catmull-rom, 0.068 bspline, 0.0013 cubic,
# 0.0045 d0c3-4ef, 0.052 standard (which is exact, 1e-7, where no axis is sheared), about 1.5x these.
SPECIAL_VIEW_RMS = {"fourier": 1.2e-4, "linear": 0.07, "catmull-rom": 0.011, "bspline": 0.1, "cubic": 2e-3,
                    "d0c3-4ef": 7e-3, "standard": 0.08}
SPECIAL_VIEWS = [{"azimuth": 0, "elevation": 90}, {"azimuth": 0, "elevation": -90}, {"azimuth": 0, "elevation": 0},
                 {"azimuth": 90, "elevation": 0}, {"azimuth": 37, "elevation": 90, "roll": 30},
                 {"azimuth": 30, "elevation": 20, "roll": 90}]


@pytest.mark.parametrize("method", METHODS)
def test_poles_axis_aligned_views_and_rolls_match_the_closed_form(method):
    """Views where the factorization has special cases (no shear, up from the azimuth alone at the poles,
    a roll) against reference.gaussian_xray; the blobs stay 6 sigma inside, so rays along a face see nothing."""
    n = 24
    blobs = stability.inner_blobs(n)
    volume = phantoms.gaussian_blobs((n, n, n), (1, 1, 1), blobs)
    for angles in SPECIAL_VIEWS:
        camera = CameraSpec(**angles)
        image = render(volume, camera, mode="xray", method=method).rgba[..., 0]
        ref = reference.gaussian_xray(camera, image.shape[::-1], (n, n, n), (1, 1, 1), blobs)
        assert np.sqrt(np.sum((image - ref) ** 2) / np.sum(ref**2)) < SPECIAL_VIEW_RMS[method], angles


@pytest.mark.parametrize("method", METHODS)
def test_the_two_poles_see_the_same_line_integrals_upside_down(method):
    """Elevation -90 looks along +z, +90 along -z; with the same azimuth the image right is the same and
    up = e x r flips, so the x-ray at -90 is the one at +90 with its rows reversed (1.5e-7 to 2.4e-7 of the
    peak measured, every method)."""
    volume = phantoms.gaussian_blobs((20, 18, 16), (1, 1, 1), [((2.0, -3.0, 1.0), 2.5, 1.0), ((-4.0, 2.0, 0.0), 2.0, 0.7)])
    top = render(volume, CameraSpec(azimuth=20, elevation=90), mode="xray", method=method).rgba[..., 0]
    bottom = render(volume, CameraSpec(azimuth=20, elevation=-90), mode="xray", method=method).rgba[..., 0]
    assert np.abs(top - bottom[::-1]).max() < 2e-6 * top.max()
    assert np.abs(top - bottom).max() > 0.1 * top.max()  # not symmetric by accident


def test_a_case_that_raises_is_recorded_never_raised():
    """FdrenderError: refused with its message; anything else, NaN included: failed with its type."""
    def refuse():
        raise SceneError("volume.window: not for this method")

    def crash():
        raise IndexError("index 7 is out of bounds")

    refused = stability.attempt("c", "m", "s", "metric", refuse, 1.0)
    crashed = stability.attempt("c", "m", "s", "metric", crash, 1.0)
    nan = stability.attempt("c", "m", "s", "metric", lambda: math.nan, 1.0)
    above = stability.attempt("c", "m", "s", "metric", lambda: 2.0, 1.0)
    within = stability.attempt("c", "m", "s", "metric", lambda: 0.5, 1.0)
    assert (refused.status, refused.message) == ("refused", "volume.window: not for this method")
    assert (crashed.status, crashed.message) == ("fail", "IndexError: index 7 is out of bounds")
    assert (nan.status, above.status, within.status) == ("fail", "fail", "pass")
    assert above.message == "2 exceeds the tolerance 1"


def test_a_frame_with_nan_is_a_failure(monkeypatch):
    """A render that returns a NaN pixel is recorded as a failure naming how many values are non-finite (1 of 324),
    never as a pass."""
    real = pipeline.render_frame

    def poisoned(*args, **kwargs):
        frame = real(*args, **kwargs)
        frame.rgba[0, 0, 0] = np.nan
        return frame

    monkeypatch.setattr(pipeline, "render_frame", poisoned)
    outcome = stability.attempt("c", "fourier", "s", "metric", lambda: stability.sampling_error("fourier", 1.0, stability.QUICK), 1.0)
    assert outcome.status == "fail"
    assert outcome.message == "NonFinite: 1 of 324 values are NaN or infinite"


def test_minification_tolerance_is_what_an_ideal_low_pass_must_take():
    """sqrt(1 - erf(2 pi sigma f_c)^2) with f_c = zoom / 2: sigma 4 at zoom 0.25 loses 4.2e-3; zoom >= 1 nothing."""
    assert stability.low_pass_loss(4.0, 0.25) == pytest.approx(math.sqrt(1 - math.erf(math.pi) ** 2))
    assert stability.low_pass_loss(4.0, 0.25) == pytest.approx(4.21e-3, rel=1e-2)
    assert stability.low_pass_loss(4.0, 1.0) == 0.0


# Hann's ringing on the 32^3 cube over none's: measured 0.064 fourier, 0.26 catmull-rom, 0.12 cubic, 0.20 d0c3-4ef
HANN_RINGING_RATIO = {"fourier": 0.1, "catmull-rom": 0.35, "cubic": 0.2, "d0c3-4ef": 0.3}


@pytest.mark.parametrize("method", list(HANN_RINGING_RATIO))
def test_windows_and_mirror_reduce_ringing(method):
    """The interpolating filters overshoot a hard-edged cube (the MIP of it and of its negative) by 0.21
    (catmull-rom) to 0.48 (fourier) of its range; a Hann window (a low-pass of the spectrum, or of the
    extended volume for the spatial methods) takes most of it away (fourier 0.48 -> 0.031). rho_ml at 41^3
    is not periodic: boundary = "mirror" removes the jump at the wrap and most of its ringing
    (fourier 0.25 -> 0.04, the spatial filters 0.12-0.21 -> 0.01-0.015)."""
    settings = stability.FULL
    cube, _ = stability.ringing_frames(method, "cube", "zero", "none", settings)
    hann, _ = stability.ringing_frames(method, "cube", "zero", "hann", settings)
    zero, _ = stability.ringing_frames(method, "rho_ml", "zero", "none", settings)
    mirror, _ = stability.ringing_frames(method, "rho_ml", "mirror", "none", settings)
    assert cube > 0.2
    assert hann < HANN_RINGING_RATIO[method] * cube
    assert mirror < 0.2 * zero


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    """`fdrender bench stability --quick`, once for the tests below."""
    out = tmp_path_factory.mktemp("stability")
    return out, run("bench", "stability", "--quick", "--out", str(out))


def test_quick_report_passes_every_case_for_every_method_and_window(quick_report):
    """`bench stability --quick` writes a CSV of stability.COLUMNS with no failed case: every pass within its stated
    tolerance, every refusal with a message, each method covering every case and ringing setting; the summary line
    counts them and the Markdown has a section per case."""
    out, result = quick_report
    with (out / "stability.csv").open(newline="") as file:
        rows = list(csv.DictReader(file))
    assert list(rows[0]) == list(stability.COLUMNS)
    failed = [r for r in rows if r["status"] == "fail"]
    assert not failed, failed
    assert result.exit_code == 0, result.stderr
    refused = sum(r["status"] == "refused" for r in rows)
    assert f"{len(rows)} cases: {len(rows) - refused} pass, 0 fail, {refused} refused" in result.output
    for r in rows:
        assert r["status"] in ("pass", "refused"), r
        if r["status"] == "pass":  # a number within its stated tolerance
            assert math.isfinite(float(r["value"])) and float(r["value"]) <= float(r["tolerance"]), r
        else:
            assert r["message"], r
    for method in METHODS:
        mine = [r for r in rows if r["method"] == method]
        assert {r["case"] for r in mine} == set(stability.CASES), method
        ringing = {r["setting"] for r in mine if r["case"] == "ringing"}
        assert ringing == {f"{d}, {b}, {w}" for d in stability.ALIASED for b in stability.RINGING_BOUNDARIES
                           for w in WINDOWS}
    markdown = (out / "stability.md").read_text()
    for case in stability.CASES:
        assert f"## {case}\n" in markdown
    assert "| setting | " + " | ".join(METHODS) + " |" in markdown
