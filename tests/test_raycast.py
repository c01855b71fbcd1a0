"""The spatial-domain ray caster, against closed-form x-rays and against the shear-warp pipeline.

The ray caster marches each pixel's ray through the volume and shares no view code with the shear-warp
factorization, so agreeing with the pipeline (two methods, one answer) checks the pipeline's geometry
independently."""

import numpy as np
import pytest

from fdrender.io import phantoms
from fdrender.renderer import pipeline, view
from fdrender.run.prepare import prepare
from fdrender.scene import (
    CameraSpec,
    RenderSpec,
    Scene,
    TFPoint,
    TransferFunction,
    VolumeSpec,
)
from fdrender.verify import raycast, reference

# Anisotropic and non-cubic; sigma = 3 voxels along the coarsest axis, every blob 4 sigma inside the box.
SHAPE = (32, 32, 28)
SPACING = (1.0, 0.9, 1.15)
BLOBS = [((0.0, 0.0, 0.0), 3.45, 1.0), ((2.0, 0.5, -2.0), 3.45, 0.6)]
ISOTROPIC = ((32, 32, 32), (1.0, 1.0, 1.0), [((0.0, 0.0, 0.0), 3.0, 1.0), ((3.0, -2.0, 1.0), 3.0, 0.6)])

VIEWS = [
    {"azimuth": 30, "elevation": 20},
    {"azimuth": 10, "elevation": 90},
    {"azimuth": 100, "elevation": 35, "roll": 30},
    {"azimuth": 60, "elevation": 15, "zoom": 2.5, "size": (40, 30), "target": (2.0, -1.0, 1.0)},
]
# Both sides of the switch of principal axis (x to y at 45 degrees), and a steep rolled view.
SWITCH_VIEWS = [
    {"azimuth": 44, "elevation": 10},
    {"azimuth": 46, "elevation": 10},
    {"azimuth": -120, "elevation": 60, "roll": 20, "zoom": 1.5},
]
# Linear over the data's range: the classified field stays smooth, so the image has no kinks that the
# pipeline's warp filter would smear (a kinked transfer function differs by ~4e-3 for that reason alone).
SMOOTH_TF = TransferFunction(points=(TFPoint(0.0, (0.1, 0.3, 1.0), 0.0), TFPoint(1.5, (1.0, 0.5, 0.1), 0.5)))


def relative_rms(image, ref):
    return float(np.sqrt(np.mean((image - ref) ** 2)) / np.sqrt(np.mean(ref**2)))


def view_id(v):
    return "-".join(f"{k}{v[k]}" for k in v if k in ("azimuth", "elevation", "roll", "zoom", "target"))


def blob_scene(mode, sampling_distance=0.25, shape=SHAPE, spacing=SPACING, boundary="zero", **render):
    return Scene(volume=VolumeSpec(shape=shape, spacing=spacing, boundary=boundary),
                 render=RenderSpec(mode=mode, sampling_distance=sampling_distance, precision="float64", **render),
                 transfer_function=SMOOTH_TF)


@pytest.mark.parametrize("data", ["isotropic", "anisotropic"])
@pytest.mark.parametrize("camera_view", VIEWS, ids=view_id)
def test_xray_of_gaussians_matches_closed_form(data, camera_view):
    """The ray caster's x-ray of Gaussian blobs is within 1e-4 relative RMS of their closed-form line integrals,
    on isotropic and anisotropic grids. Measured: 4.0e-5 .. 6.2e-5 isotropic, 3.2e-5 .. 3.9e-5 anisotropic
    (tricubic on sigma = 3 voxels)."""
    shape, spacing, blobs = ISOTROPIC if data == "isotropic" else (SHAPE, SPACING, BLOBS)
    for centre, sigma, _ in blobs:
        assert np.all(np.abs(centre) + 4 * sigma <= np.array(shape) * spacing / 2)
        assert sigma >= 3 * max(spacing)
    camera = CameraSpec(**{"size": (56, 56), **camera_view})
    frame = raycast.raycast(phantoms.gaussian_blobs(shape, spacing, blobs), blob_scene("xray", 0.5, shape, spacing),
                            camera)
    ref = reference.gaussian_xray(camera, camera.size, shape, spacing, blobs)
    assert ref.max() > 5
    assert relative_rms(frame.rgba[..., 0], ref) <= 1e-4


@pytest.mark.parametrize("boundary", ["periodic", "mirror"])
def test_boundaries_agree_for_data_that_vanishes_at_the_box(boundary):
    """For Gaussians that vanish at the box, the ray caster's periodic and mirror boundaries also match the
    closed-form x-ray within 1e-4 relative RMS: the boundary changes nothing where the data is zero."""
    camera = CameraSpec(azimuth=30, elevation=20, size=(56, 56))
    frame = raycast.raycast(phantoms.gaussian_blobs(SHAPE, SPACING, BLOBS), blob_scene("xray", boundary=boundary),
                            camera)
    ref = reference.gaussian_xray(camera, camera.size, SHAPE, SPACING, BLOBS)
    assert relative_rms(frame.rgba[..., 0], ref) <= 1e-4


def test_constant_volume_integrates_to_the_chord_exactly():
    """The end samples' shares tile the ray's part in the box: x-ray = value * chord, in voxel units,
    whatever the sampling distance; and the background pad_value is what the 'zero' boundary sees."""
    camera = CameraSpec(azimuth=37, elevation=-23, roll=11, size=(48, 40))
    scene = Scene(volume=VolumeSpec(shape=(20, 16, 12), spacing=SPACING, pad_value=2.5),
                  render=RenderSpec(mode="xray", sampling_distance=0.7))
    frame = raycast.raycast(np.full((12, 16, 20), 2.5), scene, camera)
    forward = view.camera_frame(camera)[0]
    origins = view.pixel_origins(camera, camera.size, SPACING)
    near, far = reference.box_interval(origins, forward, (20, 16, 12), SPACING)
    chord = np.clip(far - near, 0, None) / min(SPACING)
    assert chord.max() > 10 and (chord == 0).any()
    np.testing.assert_allclose(frame.rgba[..., 0], 2.5 * chord, rtol=2e-7, atol=1e-6)  # float32 frame
    np.testing.assert_array_equal(frame.rgba[..., 3], chord > 0)


@pytest.fixture(scope="module")
def blob_volume():
    return phantoms.gaussian_blobs(SHAPE, SPACING, BLOBS)


# (mode, sampling distance, tolerance). Measured relative RMS over the three views: xray 2.7e-5 .. 4.0e-5
# (the ray caster's own tricubic error); mip 8e-5 .. 9e-5 at 0.125 (2.2e-4 at 0.25, 7.7e-4 at 0.5: the
# samples lie at other t in the two, and a maximum of samples converges as sd^2); composite below.
TWO_METHODS = [("xray", 0.25, 1e-4), ("mip", 0.125, 2e-4)]


@pytest.mark.parametrize("mode, sampling_distance, tolerance", TWO_METHODS)
@pytest.mark.parametrize("camera_view", SWITCH_VIEWS, ids=view_id)
def test_ray_caster_and_shear_warp_agree(blob_volume, mode, sampling_distance, tolerance, camera_view):
    """Two methods, one answer: x-ray and MIP frames from the ray caster and the shear-warp pipeline have identical
    coverage and agree within the measured tolerances, on both sides of a principal-axis switch and in a steep rolled
    view."""
    scene = blob_scene(mode, sampling_distance)
    camera = CameraSpec(**{"size": (56, 56), **camera_view})
    cast = raycast.raycast(blob_volume, scene, camera).rgba
    warped = pipeline.render_frame(prepare(scene, blob_volume), scene, camera).rgba
    np.testing.assert_array_equal(cast[..., 3], warped[..., 3])  # the same box coverage
    assert cast[..., 0].max() > 0.5
    assert relative_rms(warped[..., 0], cast[..., 0]) <= tolerance


@pytest.mark.parametrize("camera_view", SWITCH_VIEWS, ids=view_id)
def test_ray_caster_and_shear_warp_agree_on_composite(blob_volume, camera_view):
    """Two methods, one answer for composite too: ray caster and shear-warp agree within 2e-5 (alpha) and
    1e-4 (colour) relative RMS, 2e-4 at most. Measured: alpha 5.0e-6 .. 5.6e-6, colour 2.1e-5 .. 2.6e-5
    relative RMS (max 3.4e-5), over a half-transparent background."""
    scene = blob_scene("composite", background=(0.1, 0.1, 0.2, 0.5))
    camera = CameraSpec(**{"size": (56, 56), **camera_view})
    cast = raycast.raycast(blob_volume, scene, camera).rgba
    warped = pipeline.render_frame(prepare(scene, blob_volume), scene, camera).rgba
    assert cast[..., 3].max() > 0.9 and cast[..., 3].min() == pytest.approx(0.5)
    assert relative_rms(warped[..., 3], cast[..., 3]) <= 2e-5
    assert relative_rms(warped[..., :3], cast[..., :3]) <= 1e-4
    assert np.abs(warped - cast).max() <= 2e-4


@pytest.mark.parametrize("boundary", ["zero", "periodic"])
@pytest.mark.parametrize("camera_view", SWITCH_VIEWS + [{"azimuth": 0, "elevation": 90},
                                                        {"azimuth": 46, "elevation": 10, "zoom": 2.0, "target": (3, -4, 2)}],
                         ids=view_id)
def test_a_single_voxel_lands_on_the_same_pixel(boundary, camera_view):
    """A single bright voxel peaks at the same pixel in the ray caster and the pipeline, within 0.55 pixels of its
    analytic projection, for zero and periodic boundaries and zoomed, off-centre and top views."""
    shape = (32, 30, 28)
    voxel = np.array((21, 9, 17))
    volume = np.zeros(shape[::-1])
    volume[tuple(voxel[::-1])] = 1.0
    scene = Scene(volume=VolumeSpec(shape=shape, spacing=SPACING, boundary=boundary),
                  render=RenderSpec(mode="mip", sampling_distance=0.25, precision="float64"))
    camera = CameraSpec(**{"size": (64, 64), **camera_view})
    cast = raycast.raycast(volume, scene, camera).rgba[..., 0]
    warped = pipeline.render_frame(prepare(scene, volume), scene, camera).rgba[..., 0]
    # where the voxel centre projects: P = target + ((c - (W-1)/2) r + ((H-1)/2 - q) u) h / zoom
    _, right, up = view.camera_frame(camera)
    centre = (voxel - (np.array(shape) - 1) / 2) * SPACING - np.array(camera.target)
    scale = camera.zoom / min(SPACING)
    projected = np.array([(64 - 1) / 2 - centre @ up * scale, centre @ right * scale + (64 - 1) / 2])
    peak = np.unravel_index(cast.argmax(), cast.shape)
    assert peak == np.unravel_index(warped.argmax(), warped.shape)
    assert np.all(np.abs(np.array(peak) - projected) <= 0.55)
    assert cast.max() > 0.5 and warped.max() > 0.5


def test_unsupported_modes_are_refused():
    """The ray caster refuses iso mode with a ValueError naming it, rather than rendering something else."""
    with pytest.raises(ValueError, match="iso"):
        raycast.raycast(np.zeros((4, 4, 4)), Scene(render=RenderSpec(mode="iso", iso_value=0.5)), CameraSpec())
