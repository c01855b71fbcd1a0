"""The warp filters on smooth images: the default must not be what limits the pipeline's accuracy."""

import numpy as np
import pytest

from fdrender.io import phantoms
from fdrender.renderer import pipeline
from fdrender.renderer.warp import MARGIN, warp
from fdrender.run.prepare import prepare
from fdrender.scene import CameraSpec, RenderSpec, Scene, VolumeSpec
from fdrender.verify import reference


def gaussians(sigma):
    return lambda r, c: (np.exp(-((r - 31.3) ** 2 + (c - 30.8) ** 2) / (2 * sigma**2))
                         + 0.5 * np.exp(-((r - 20.1) ** 2 + (c - 40.6) ** 2) / (2 * sigma**2)))


def rotated_grid(degrees=23.0):
    th = np.deg2rad(degrees)
    rr, cc = np.meshgrid(np.linspace(12, 50, 77), np.linspace(12, 50, 81), indexing="ij")
    return 31 + np.cos(th) * (rr - 31) - np.sin(th) * (cc - 31), 31 + np.sin(th) * (rr - 31) + np.cos(th) * (cc - 31)


# relative RMS error on Gaussians with sigma = 3 pixels, measured: bspline5 1.6e-6, bspline3 8.9e-5,
# d0c3-4ef 4.1e-4, catmull-rom 1.1e-3, linear 1.4e-2
@pytest.mark.parametrize("filter, low, high", [
    ("bspline5", 5e-7, 3e-6), ("bspline3", 3e-5, 2e-4), ("d0c3-4ef", 2e-4, 8e-4), ("catmull-rom", 5e-4, 2e-3),
    ("linear", 5e-3, 3e-2)])
def test_warp_error_on_features_three_pixels_wide(filter, low, high):
    """Each warp filter's relative RMS error on Gaussians 3 pixels wide, sampled on a rotated grid, lies in a band
    around its measured value (quintic B-spline 1.6e-6 up to linear 1.4e-2), so the default quintic is not what
    limits the pipeline."""
    f = gaussians(3.0)
    rows, cols = rotated_grid()
    image = f(*np.indices((64, 64)).astype(float))[None]
    ref = f(rows, cols)
    error = np.sqrt(np.mean((warp(image, rows, cols, filter)[0] - ref) ** 2)) / np.sqrt(np.mean(ref**2))
    assert low < error < high


def test_warp_is_exact_at_the_samples_and_zero_outside():
    """Every warp filter gives the image back at its own sample positions (2e-5, float32) and exactly 0 far outside
    the image, where nothing was sampled."""
    image = np.random.default_rng(1).normal(size=(2, 40, 40)).astype(np.float32)
    rows, cols = np.meshgrid(np.arange(5, 35.0), np.arange(3, 30.0), indexing="ij")
    for filter in ("bspline5", "bspline3", "catmull-rom", "d0c3-4ef", "linear"):
        np.testing.assert_allclose(warp(image, rows, cols, filter), image[:, 5:35, 3:30], atol=2e-5)
        outside = warp(image, np.full((2, 2), -10.0), np.full((2, 2), 70.0), filter)
        np.testing.assert_array_equal(outside, 0)


def test_d0c3_4ef_warp_reproduces_bicubics_and_reaches_three_pixels():
    """Its 6x6 taps reproduce a product of cubics wherever they stay on the image (rows and columns in
    [2, n - 3)), where Catmull-Rom does not; an impulse reaches exactly 3 pixels, the reach warp_surface
    dilates occlusions by."""
    from fdrender.renderer.warp import FILTERS

    def bicubic(r, c):
        return (0.5 + 0.1 * r - 0.012 * r**2 + 0.0003 * r**3) * (1 - 0.05 * c + 0.002 * c**2 - 0.00003 * c**3)

    r, c = np.indices((40, 36)).astype(float)
    rows, cols = rotated_grid(31.0)
    inside = (rows >= 2) & (rows < 37) & (cols >= 2) & (cols < 33)
    assert inside.sum() > 2000
    rows, cols = rows[inside][None], cols[inside][None]
    image = bicubic(r, c)[None]
    np.testing.assert_allclose(warp(image, rows, cols, "d0c3-4ef")[0], bicubic(rows, cols), atol=1e-13)  # 3.3e-15
    assert np.abs(warp(image, rows, cols, "catmull-rom")[0] - bicubic(rows, cols)).max() > 8e-6  # 2.4e-5: 3EF

    impulse = np.zeros((1, 40, 40))
    impulse[0, 20, 20] = 1.0
    grid_r, grid_c = np.meshgrid(np.arange(14, 27, 0.25), np.arange(14, 27, 0.25), indexing="ij")
    response = warp(impulse, grid_r, grid_c, "d0c3-4ef")[0]
    far = (np.abs(grid_r - 20) >= 3) | (np.abs(grid_c - 20) >= 3)
    assert np.all(response[far] == 0) and np.abs(response[~far]).max() == pytest.approx(1.0)
    third = (np.abs(grid_r - 20) > 2) & (np.abs(grid_c - 20) < 1)
    assert np.abs(response[third]).max() > 3e-3  # measured 9.5e-3: it does reach the third pixel
    assert FILTERS["d0c3-4ef"].reach == 3 <= MARGIN


BLOBS_2 = [((0, 0, 0), 2.0, 1.0), ((5, -4, 3), 2.0, 0.7), ((-4, 5, -4), 2.0, 0.5)]


def render_blobs_2(volume, warp_filter, camera, precision="float32"):
    scene = Scene(volume=VolumeSpec(shape=volume.shape), render=RenderSpec(
        mode="xray", sampling_distance=0.25, warp=warp_filter, precision=precision))
    return pipeline.render_frame(prepare(scene, volume), scene, camera).rgba[..., 0]


def test_render_with_the_d0c3_4ef_warp_lands_between_catmull_rom_and_the_quintic():
    """X-ray of Gaussian blobs of sigma = 2 voxels at zoom 1 (2 pixels wide, so the warp limits the
    error), the sinc stages unchanged, against the closed form: relative RMS error per warp filter."""
    volume = phantoms.gaussian_blobs((40, 40, 40), (1, 1, 1), BLOBS_2)
    camera = CameraSpec(azimuth=30, elevation=20, zoom=1.0)
    errors = {}
    for warp_filter in ("bspline5", "d0c3-4ef", "catmull-rom"):
        image = render_blobs_2(volume, warp_filter, camera)
        ref = reference.gaussian_xray(camera, image.shape[::-1], (40, 40, 40), (1, 1, 1), BLOBS_2)
        errors[warp_filter] = float(np.sqrt(np.mean((image - ref) ** 2) / np.mean(ref**2)))
    # measured: bspline5 1.2e-5, d0c3-4ef 1.3e-3, catmull-rom 2.7e-3
    assert 5e-6 < errors["bspline5"] < 3e-5
    assert 6e-4 < errors["d0c3-4ef"] < 2.5e-3
    assert 1.5e-3 < errors["catmull-rom"] < 5e-3
    assert errors["bspline5"] < errors["d0c3-4ef"] < 0.7 * errors["catmull-rom"]


def test_the_margin_covers_the_d0c3_4ef_warp(monkeypatch):
    """The intermediate image keeps MARGIN samples beyond what the final pixels need; the 6x6 warp
    needs 3 of them: a margin of 3 renders what 16 do (to rounding, in float64), a margin of 1 does not.
    The image's edge cuts through the blobs, so what lies beyond it counts."""
    volume = phantoms.gaussian_blobs((40, 40, 40), (1, 1, 1), BLOBS_2)
    camera = CameraSpec(azimuth=30, elevation=20, zoom=1.0, size=(30, 30), target=(8.0, 0.0, 0.0))
    images = {}
    for margin in (MARGIN, 3, 1):
        monkeypatch.setattr(pipeline, "MARGIN", margin)
        images[margin] = render_blobs_2(volume, "d0c3-4ef", camera, precision="float64")
    assert images[MARGIN].max() > 4  # the brightest blob is in view
    np.testing.assert_allclose(images[3], images[MARGIN], atol=1e-12)  # measured 1.8e-15
    assert np.abs(images[1] - images[MARGIN]).max() > 1e-5  # measured 7.4e-5


def test_warp_surface_takes_the_nearest_sample_across_an_occlusion():
    """Two surfaces, depth 3 and 10, meet at column 20: a smooth filter would blend their normals."""
    from fdrender.renderer.warp import warp_surface

    depth = np.where(np.arange(40)[None, :] < 20, 3.0, 10.0) * np.ones((40, 1))
    normal_x = np.where(np.arange(40)[None, :] < 20, 1.0, -1.0) * np.ones((40, 1))
    channels = np.stack([depth, normal_x])
    rows, cols = np.full((1, 5), 20.0), np.array([[10.0, 18.6, 19.4, 20.6, 30.0]])
    everywhere = np.ones(depth.shape, dtype=bool)
    for filter in ("bspline5", "d0c3-4ef"):
        out = warp_surface(channels, rows, cols, filter, jump=2.0, on_surface=everywhere)
        np.testing.assert_allclose(out[0], [[3, 3, 3, 10, 10]], atol=1e-6)  # one surface or the other
        np.testing.assert_allclose(out[1], [[1, 1, 1, -1, -1]], atol=1e-6)
    smooth = channels * 0 + np.linspace(0, 1, 40)[None, None, :]  # no jumps: exactly the warp
    np.testing.assert_allclose(warp_surface(smooth, rows, cols, "bspline5", jump=2.0, on_surface=everywhere),
                               warp(smooth, rows, cols, "bspline5"))
    off = everywhere.copy()
    off[:, 20:] = False  # the jump is between the surface and fill beside it: no occlusion
    np.testing.assert_allclose(warp_surface(channels, rows, cols, "bspline5", jump=2.0, on_surface=off),
                               warp(channels, rows, cols, "bspline5"))


def _scipy_warp(channels, rows, cols, order):
    """scipy's map_coordinates per channel: the B-spline warps' reference (what warp does without the kernels)."""
    from scipy import ndimage

    return np.stack([ndimage.map_coordinates(c.astype(np.float64), [rows, cols], order=order, mode="constant",
                                             cval=0.0, prefilter=order > 1) for c in channels]).astype(channels.dtype)


@pytest.mark.parametrize("filter, order", [("bspline5", 5), ("bspline3", 3), ("linear", 1)])
@pytest.mark.parametrize("count", [1, 4, 5])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_compiled_spline_warp_is_scipys_to_the_bit(filter, order, count, dtype):
    """Given the kernels, the B-spline warps sample through kernels.spline_sample: the bits of scipy's
    map_coordinates (float64 shows every bit of the sums), RGBA or any other channel count, at positions inside,
    on and just past the edges (where the taps mirror, and outside the image is 0), NaN, and on images one, two and
    three rows high (whose taps mirror more than once)."""
    from fdrender.renderer import modes

    rng = np.random.default_rng(7)
    channels = rng.standard_normal((count, 40, 37)).astype(dtype)
    rows, cols = rotated_grid(31.0)
    rows, cols = rows * 40 / 64, cols * 37 / 64
    edges = [-0.5, -1e-9, 0.0, 0.3, 1.7, 38.2, 39.0, 39.0 + 1e-9, np.nan]
    rows[0, :9], cols[1, :9] = edges, [c * 36 / 39 for c in edges]
    reference = _scipy_warp(channels, rows, cols, order)
    assert np.array_equal(warp(channels, rows, cols, filter), reference)  # no kernels: scipy itself
    kernels = modes.compiled_kernels()
    compiled = warp(channels, rows, cols, filter, kernels)
    assert compiled.dtype == dtype
    assert np.array_equal(compiled, reference, equal_nan=True)
    assert (compiled[:, 0, 0] == 0).all() and (compiled[:, 0, 8] == 0).all()  # outside, NaN
    for height in (1, 2, 3):
        flat = channels[:, :height]
        line_rows, line_cols = np.linspace(-0.2, height - 0.9, 50), np.linspace(-1, 37, 50)
        assert np.array_equal(warp(flat, line_rows, line_cols, filter, kernels),
                              _scipy_warp(flat, line_rows, line_cols, order))
