"""Geometry and accuracy together: x-ray renders of Gaussian blobs against their closed-form line integrals."""

import numpy as np
import pytest

from fdrender.io import phantoms
from fdrender.renderer import pipeline
from fdrender.run.prepare import prepare
from fdrender.scene import CameraSpec, RenderSpec, Scene, VolumeSpec
from fdrender.verify import reference

# A non-cubic volume with anisotropic spacing; every blob has sigma >= 2 voxels along each axis and
# stays 4 sigma inside the box, where the sampled Gaussian is band-limited to ~1e-9.
SHAPE = (48, 56, 36)
SPACING = (1.0, 0.8, 1.6)
BLOBS = [((0.0, 0.0, 0.0), 3.4, 1.0), ((5.0, -4.0, 3.0), 3.2, 0.7), ((-4.0, 5.0, -4.0), 3.3, -0.5)]

VIEWS = [
    dict(azimuth=30, elevation=20),
    dict(azimuth=45, elevation=0),  # exact 45 degrees: a tie between principal axes
    dict(azimuth=0, elevation=90),
    dict(azimuth=10, elevation=-90),
    dict(azimuth=100, elevation=35, roll=30),
    dict(azimuth=200, elevation=-50, zoom=2.5),
    dict(azimuth=-70, elevation=10, zoom=0.7),
]


def relative_rms(image, ref):
    return float(np.sqrt(np.mean((image - ref) ** 2)) / np.sqrt(np.mean(ref**2)))


@pytest.fixture(scope="module")
def prepared():
    for centre, sigma, _ in BLOBS:
        half = np.array(SHAPE) * np.array(SPACING) / 2
        assert np.all(np.abs(centre) + 4 * sigma <= half) and sigma >= 2 * max(SPACING)
    volume = phantoms.gaussian_blobs(SHAPE, SPACING, BLOBS)
    scene = Scene(volume=VolumeSpec(shape=SHAPE, spacing=SPACING),
                  render=RenderSpec(mode="xray", sampling_distance=0.25))
    return scene, prepare(scene, volume)


@pytest.mark.parametrize("view", VIEWS, ids=lambda v: "-".join(f"{k}{v[k]}" for k in v))
def test_xray_of_gaussians_matches_closed_form(prepared, view):
    """In views that stress the factorization (a 45-degree tie, both poles, roll, zoom in and out), the x-ray of
    Gaussian blobs on an anisotropic grid matches their closed-form line integrals within 2e-5 relative RMS, and R
    equals B (grey)."""
    scene, prep = prepared
    camera = CameraSpec(**{"zoom": 1.0, **view})
    frame = pipeline.render_frame(prep, scene, camera)
    height, width = frame.rgba.shape[:2]
    ref = reference.gaussian_xray(camera, (width, height), SHAPE, SPACING, BLOBS)
    assert ref.max() > 5  # the blobs are in view
    assert relative_rms(frame.rgba[..., 0], ref) <= 2e-5
    np.testing.assert_array_equal(frame.rgba[..., 0], frame.rgba[..., 2])


def test_xray_off_centre_target_and_explicit_size(prepared):
    """target moves the image centre and size sets the image's shape; an image seeing only part of the
    volume still matches the closed form within 2e-5."""
    scene, prep = prepared
    camera = CameraSpec(azimuth=60, elevation=15, zoom=3.0, size=(40, 30), target=(5.0, -4.0, 3.0))
    frame = pipeline.render_frame(prep, scene, camera)
    assert frame.rgba.shape == (30, 40, 4)
    ref = reference.gaussian_xray(camera, (40, 30), SHAPE, SPACING, BLOBS)
    assert relative_rms(frame.rgba[..., 0], ref) <= 2e-5


@pytest.mark.parametrize("boundary", ["periodic", "mirror"])
def test_other_boundaries_agree_for_data_that_vanishes_at_the_box(prepared, boundary):
    """With periodic and mirror boundaries the x-ray of blobs that vanish at the box also matches the closed form
    within 2e-5: the boundary changes nothing where the data is zero."""
    scene, prep = prepared
    volume = phantoms.gaussian_blobs(SHAPE, SPACING, BLOBS)
    other = Scene(volume=VolumeSpec(shape=SHAPE, spacing=SPACING, boundary=boundary), render=scene.render)
    camera = CameraSpec(azimuth=30, elevation=20)
    frame = pipeline.render_frame(prepare(other, volume), other, camera)
    ref = reference.gaussian_xray(camera, frame.rgba.shape[1::-1], SHAPE, SPACING, BLOBS)
    assert relative_rms(frame.rgba[..., 0], ref) <= 2e-5


def test_float64_is_more_accurate(prepared):
    """In float64 the x-ray at an exact principal-axis tie matches the closed form within 2e-7, a hundred times
    tighter than float32's bound: float32's error is its rounding, not the method's."""
    scene, _ = prepared
    volume = phantoms.gaussian_blobs(SHAPE, SPACING, BLOBS)
    precise = Scene(volume=scene.volume, render=RenderSpec(mode="xray", sampling_distance=0.25, precision="float64"))
    camera = CameraSpec(azimuth=45, elevation=0, zoom=1.5)
    frame = pipeline.render_frame(prepare(precise, volume), precise, camera)
    ref = reference.gaussian_xray(camera, frame.rgba.shape[1::-1], SHAPE, SPACING, BLOBS)
    assert relative_rms(frame.rgba[..., 0], ref) <= 2e-7


def test_warp_oversampling_removes_the_warp_error_at_zoom_1():
    """At zoom 1, blobs of sigma = 2 voxels are 2 pixels wide and the quintic warp limits the error
    (~1e-5); two intermediate samples per pixel bring it down to the sinc stages' ~2e-7."""
    shape, spacing = (40, 40, 40), (1.0, 1.0, 1.0)
    blobs = [((0, 0, 0), 2.0, 1.0), ((5, -4, 3), 2.0, 0.7), ((-4, 5, -4), 2.0, 0.5)]
    volume = phantoms.gaussian_blobs(shape, spacing, blobs)
    camera = CameraSpec(azimuth=30, elevation=20, zoom=1.0)
    errors = []
    for oversampling in (1.0, 2.0):
        scene = Scene(volume=VolumeSpec(shape=shape), render=RenderSpec(
            mode="xray", sampling_distance=0.25, warp_oversampling=oversampling))
        frame = pipeline.render_frame(prepare(scene, volume), scene, camera)
        ref = reference.gaussian_xray(camera, frame.rgba.shape[1::-1], shape, spacing, blobs)
        errors.append(relative_rms(frame.rgba[..., 0], ref))
    assert 3e-6 < errors[0] <= 2e-5
    assert errors[1] <= 1e-6
