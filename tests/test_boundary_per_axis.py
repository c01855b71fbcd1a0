"""volume.boundary per axis: the extension it builds, its spelling in scenes, and two methods one answer."""

import numpy as np
import pytest

from fdrender.renderer import pipeline, spectrum
from fdrender.run.load import parse_scene
from fdrender.run.prepare import prepare
from fdrender.scene import CameraSpec, RenderSpec, Scene, VolumeSpec
from fdrender.verify import raycast

SHAPE_XYZ = (24, 22, 20)


def test_preprocess_per_axis_is_each_axis_extended_alone():
    """A per-axis boundary (mirror x, zero y, periodic z) extends each axis as that mode alone would: equal to the
    extension built by hand with np.pad and a whole-sample mirror, with the same offset and extended_shape."""
    v = np.random.default_rng(1).normal(size=(5, 6, 7))  # (z, y, x)
    extended, offset = spectrum.preprocess(v, ("mirror", "zero", "periodic"), pad_value=-3.0)  # x, y, z
    lo, hi = spectrum._zero_pads(6)
    padded = np.pad(v, [(0, 0), (lo, hi), (0, 0)], constant_values=-3.0)
    expected = np.concatenate([padded, padded[:, :, -2:0:-1]], axis=2)  # whole-sample mirror of x: 2n - 2
    np.testing.assert_array_equal(extended, expected)
    assert offset == (0, lo, 0)
    assert extended.shape == spectrum.extended_shape(v.shape, ("mirror", "zero", "periodic")) == (5, 6 + lo + hi, 12)


@pytest.mark.parametrize("mode", ["zero", "mirror", "periodic"])
def test_one_mode_for_all_axes_is_the_plain_setting(mode):
    """One mode repeated for the three axes builds bit for bit the extension and offset of the single mode, and the
    scene parser stores it as the single mode."""
    v = np.random.default_rng(2).normal(size=(4, 5, 6))
    a, offset_a = spectrum.preprocess(v, mode, 1.5)
    b, offset_b = spectrum.preprocess(v, (mode,) * 3, 1.5)
    np.testing.assert_array_equal(a, b)
    assert offset_a == offset_b
    assert parse_scene({"volume": {"phantom": "marschner-lobb", "shape": [4, 4, 4], "boundary": [mode] * 3},
                        "render": {"mode": "mip"}}).volume.boundary == mode


def test_scene_spells_boundaries_in_xyz_order():
    """Scenes list boundaries in (x, y, z) order and axis_boundaries turns them into the arrays' (z, y, x), so the
    scene's x is the array's last axis."""
    scene = parse_scene({"volume": {"phantom": "marschner-lobb", "shape": [4, 4, 4],
                                    "boundary": ["periodic", "periodic", "zero"]}, "render": {"mode": "mip"}})
    assert scene.volume.boundary == ("periodic", "periodic", "zero")
    assert spectrum.axis_boundaries(scene.volume.boundary) == ("zero", "periodic", "periodic")  # (z, y, x)


def periodic_in_xy():
    """cos(2 pi x / Lx) cos(2 pi y / Ly) over a Gaussian in z: one period across x and y, so the sampled field
    continues smoothly across those faces of the box, while z ends in background."""
    nx, ny, nz = SHAPE_XYZ
    z, y, x = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    field = (0.2 + np.cos(2 * np.pi * x / nx) * np.cos(2 * np.pi * y / ny)) * np.exp(-0.5 * ((z - (nz - 1) / 2) / 3.0) ** 2)
    return field


def frame(volume, boundary, method="fourier", camera=None):
    camera = camera or CameraSpec(azimuth=30, elevation=20, size=(48, 48))
    scene = Scene(volume=VolumeSpec(shape=SHAPE_XYZ, boundary=boundary),
                  render=RenderSpec(mode="xray", method=method, sampling_distance=0.25, precision="float64"),
                  camera=camera)
    if method == "raycast":
        return raycast.raycast(volume, scene, camera).rgba[..., 0]
    return pipeline.render_frame(prepare(scene, volume), scene, camera).rgba[..., 0]


def relative_rms(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2)))


def test_per_axis_boundary_against_the_closed_form():
    """Looking down z, the x-ray is the periodic field times the Gaussian's integral over the box: exact for
    the sinc interpolant where x and y are periodic. Pixels within 5 of the box's faces are left out (the
    warp's filter reaches across the silhouette). Measured: 5.8e-4 with the per-axis boundary (the ringing
    of the Gaussian cut at z = +-10 voxels), 3.5e-2 with every face zero-padded (the cosines cut at the x
    and y faces), 1.4e-3 with every face mirrored."""
    from math import erf, pi, sqrt

    nx, ny, nz = SHAPE_XYZ
    size = (ny + 7, nx + 3)  # odd sizes: the rays pass half way between voxel columns
    top = CameraSpec(azimuth=0, elevation=90, size=size)  # image right = +y, image up = -x
    cols, rows = np.meshgrid(np.arange(size[0]), np.arange(size[1]))
    x = -((size[1] - 1) / 2 - rows) + (nx - 1) / 2  # index coordinates of each pixel's ray
    y = cols - (size[0] - 1) / 2 + (ny - 1) / 2
    inside = (np.abs(x - (nx - 1) / 2) < nx / 2 - 5) & (np.abs(y - (ny - 1) / 2) < ny / 2 - 5)  # the warp blurs the box edge
    gauss = 3.0 * sqrt(2 * pi) * erf(nz / 2 / (3.0 * sqrt(2)))
    expected = (0.2 + np.cos(2 * np.pi * x / nx) * np.cos(2 * np.pi * y / ny)) * gauss
    volume = periodic_in_xy()
    per_axis = frame(volume, ("periodic", "periodic", "zero"), camera=top)
    all_zero = frame(volume, "zero", camera=top)
    assert relative_rms(per_axis[inside], expected[inside]) < 1.5e-3
    assert relative_rms(all_zero[inside], expected[inside]) > 1e-2


def test_per_axis_boundary_two_methods_one_answer():
    """An oblique view: fourier and its spatial twin catmull-rom against the tricubic ray caster, which extends
    the volume the same way. Measured: 5.8e-3 both (the ray caster's B-spline smoothing)."""
    volume = periodic_in_xy()
    boundary = ("periodic", "periodic", "zero")
    reference = frame(volume, boundary, "raycast")
    assert relative_rms(frame(volume, boundary), reference) < 8e-3
    assert relative_rms(frame(volume, boundary, "catmull-rom"), reference) < 8e-3
