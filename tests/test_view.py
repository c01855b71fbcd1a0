"""The camera and pixel conventions of docs/design.md §1, checked against hand-derived expectations."""

import numpy as np
import pytest

from fdrender.backend import fft
from fdrender.io import phantoms
from fdrender.renderer import pipeline, view
from fdrender.run.prepare import prepare
from fdrender.scene import CameraSpec, RenderSpec, Scene, VolumeSpec
from fdrender.verify import reference


def test_camera_frame_at_azimuth_0_elevation_0():
    """At azimuth 0 and elevation 0 the camera looks along -x with right +y and up +z, as the convention defines, to
    1e-15."""
    forward, right, up = view.camera_frame(CameraSpec(azimuth=0, elevation=0, roll=0))
    np.testing.assert_allclose(forward, [-1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(right, [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(up, [0, 0, 1], atol=1e-15)


def test_camera_frame_from_above_and_with_roll():
    """From above, forward is -z, right +y and up -x (u = e × r, defined at the pole); a roll of 90 degrees turns
    right to +z and up to -y, counter-clockwise."""
    forward, right, up = view.camera_frame(CameraSpec(azimuth=0, elevation=90))
    np.testing.assert_allclose(forward, [0, 0, -1], atol=1e-15)
    np.testing.assert_allclose(right, [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(up, [-1, 0, 0], atol=1e-15)  # u = e x r, defined at the pole
    _, right, up = view.camera_frame(CameraSpec(azimuth=0, elevation=0, roll=90))
    np.testing.assert_allclose(right, [0, 0, 1], atol=1e-15)  # counter-clockwise: r' = u
    np.testing.assert_allclose(up, [0, -1, 0], atol=1e-15)


def test_pixel_origins_follow_the_pixel_convention():
    """Pixel origins are centred on the target and spaced h / zoom (0.25 here): the top-left and bottom-right pixels
    of a 5 x 4 image land where the convention puts them, worked by hand."""
    camera = CameraSpec(azimuth=0, elevation=0, zoom=2.0, target=(1.0, 2.0, 3.0))
    origins = view.pixel_origins(camera, (5, 4), (0.5, 1.0, 1.0))
    np.testing.assert_allclose(origins[0, 0], [1.0, 2.0 - 2 * 0.25, 3.0 + 1.5 * 0.25])  # top left
    np.testing.assert_allclose(origins[3, 4], [1.0, 2.0 + 2 * 0.25, 3.0 - 1.5 * 0.25])  # bottom right


def test_ray_samples_are_centred_and_cells_tile_the_box():
    """Ray samples are evenly spaced by sampling distance / step length, centred on the box, and their cells tile it
    exactly from -0.5 to n - 0.5 without gaps."""
    positions, cells, dk = view.ray_samples(10, 1.25, 0.7)
    assert dk == pytest.approx(0.7 / 1.25)
    np.testing.assert_allclose(np.diff(positions), dk)
    np.testing.assert_allclose(positions[0] + positions[-1], 9.0)
    np.testing.assert_allclose(cells[1:, 0], cells[:-1, 1])  # contiguous
    assert cells[0, 0] == -0.5 and cells[-1, 1] == 9.5
    assert positions[0] > -0.5 and positions[-1] < 9.5


def test_cell_weights_are_the_share_of_the_cell_inside_the_box():
    """A sample's weight is the share of its cell where the ray is inside the box along both i and j, the overlap of
    the two intervals (1, 0.75 and 0.5, worked by hand), and 1 where the cell lies wholly inside."""
    cell, dk = (2.0, 3.0), 1.0
    inside_i = np.array([[-np.inf, np.inf], [2.25, np.inf], [-np.inf, 2.5]])
    inside_j = np.array([[-np.inf, np.inf], [2.0, 2.75]])
    assert view.cell_weights(cell, dk, inside_i[:1], inside_j[:1]) == 1.0
    np.testing.assert_allclose(view.cell_weights(cell, dk, inside_i, inside_j),
                               [[1.0, 0.75], [0.75, 0.5], [0.5, 0.5]])


@pytest.mark.parametrize("slope", [0.0, 1e-13, 0.37, -0.81, 1.0])
def test_slice_windows_are_slice_window_of_every_slice(slope):
    """The frame's windows computed at once are slice_window's, bit for bit, in and beyond the box."""
    grid = view.SliceGrid(n=20, padded=26, offset=3, m=54, delta=26 / 54, start=-7.3, count=71)
    positions, cells, _ = view.ray_samples(30, 1.3, 0.45)
    positions, cells = np.concatenate([positions, [-40.0, 75.0]]), np.concatenate([cells, [[-41, -39], [74, 76]]])
    for slices in ((positions, cells), (positions[::-1], cells[::-1])):
        for k, cell, window in zip(*slices, view.slice_windows(grid, slope, *slices, 14.5), strict=True):
            expected = view.slice_window(grid, slope, k, cell, 14.5)
            assert (window.first, window.stop, window.shift) == (expected.first, expected.stop, expected.shift)
            assert isinstance(window.first, int) and isinstance(window.stop, int)
            np.testing.assert_array_equal(window.rows, expected.rows)
            np.testing.assert_array_equal(window.inside, expected.inside)
            assert window.inside.shape == expected.inside.shape


def blob_centroid(camera, centre):
    """Where a small blob at world `centre` lands in an x-ray image: (column, row)."""
    shape, spacing = (32, 32, 32), (1.0, 1.0, 1.0)
    volume = phantoms.gaussian_blobs(shape, spacing, [(centre, 2.0, 1.0)])
    scene = Scene(volume=VolumeSpec(shape=shape), render=RenderSpec(mode="xray", sampling_distance=0.5))
    image = pipeline.render_frame(prepare(scene, volume), scene, camera).rgba[..., 0]
    rows, cols = np.indices(image.shape)
    return (cols * image).sum() / image.sum(), (rows * image).sum() / image.sum(), image.shape


@pytest.mark.parametrize("camera, centre, expect_offset", [
    # eye on +x: image right is +y, image up is +z; zoom 2 doubles the offsets
    (CameraSpec(azimuth=0, elevation=0, zoom=2), (0, 6, 0), (12, 0)),
    (CameraSpec(azimuth=0, elevation=0, zoom=2), (0, 0, 6), (0, -12)),
    # eye on +y: right is -x
    (CameraSpec(azimuth=90, elevation=0), (-6, 0, 0), (6, 0)),
    # from above (eye on +z, azimuth 0): right is +y, up is -x
    (CameraSpec(azimuth=0, elevation=90), (-6, 0, 0), (0, -6)),
    # roll 90: image right is +z
    (CameraSpec(azimuth=0, elevation=0, roll=90), (0, 0, 6), (6, 0)),
])
def test_world_directions_land_where_the_convention_says(camera, centre, expect_offset):
    """A blob offset along a world axis shows up at the image offset the camera convention predicts (image right and
    up per view, zoom doubling offsets), measured by the x-ray's centroid to 1e-3 pixels."""
    col, row, shape = blob_centroid(camera, centre)
    height, width = shape
    assert col - (width - 1) / 2 == pytest.approx(expect_offset[0], abs=1e-3)
    assert row - (height - 1) / 2 == pytest.approx(expect_offset[1], abs=1e-3)


def test_default_size_fits_the_box_from_any_direction():
    """The default image is square: zoom times the box diagonal in voxel units, rounded up, plus a 2-pixel margin;
    worked by hand, 99 pixels for a 10×20×60 box at zoom 1.5."""
    assert view.default_size((10, 20, 30), (1.0, 1.0, 2.0), 1.5) == (99, 99)  # ceil(1.5 * sqrt(100 + 400 + 3600)) + 2


# Minification: at zoom < 1 the slice spectra are truncated to the output's band (an ideal low-pass, not aliasing)


@pytest.mark.parametrize("sample, m", [
    (0.5, 72), (1.0, 40), (1.02, 40),  # magnifying or near 1: m > n' = 36 (even), as before
    (1.1, 35), (2.0, 18), (4.0, 9), (100.0, 1),  # minifying: m = the fast length >= n' / sample, < n'
])
def test_slice_grid_truncates_only_when_minifying(sample, m):
    """The slice grid keeps at least the padded length (m > 36) when magnifying or near zoom 1, and truncates to the
    fast length >= n' / sample when minifying, never coarser than asked, with its start and count following from
    delta."""
    grid = view.slice_grid(32, 36, 2, sample, (0.0, 31.0), (-0.5, 31.5), 16, fft.next_fast_length)
    assert grid.m == m
    assert grid.delta == pytest.approx(36 / m)
    assert grid.delta <= sample  # never coarser than asked: the warp does not minify any more
    assert grid.start == pytest.approx(-16 * grid.delta)
    assert grid.count == int(np.ceil(31.0 / grid.delta)) + 33


def render_xray(volume, camera, boundary="zero", sampling_distance=1.0, warp_oversampling=1.0):
    shape = volume.shape[::-1]
    scene = Scene(volume=VolumeSpec(shape=shape, boundary=boundary),
                  render=RenderSpec(mode="xray", sampling_distance=sampling_distance,
                                    warp_oversampling=warp_oversampling))
    return pipeline.render_frame(prepare(scene, volume), scene, camera).rgba[..., 0]


def relative_rms(image, ref):
    return float(np.sqrt(np.mean((image - ref) ** 2)) / np.sqrt(np.mean(ref**2)))


@pytest.mark.parametrize("zoom, oversampling, tolerance", [(0.5, 1.0, 1.5e-5), (0.25, 1.0, 1.1e-4),
                                                           (0.25, 2.0, 1.5e-5)])
def test_minified_xray_of_a_wide_gaussian_matches_the_closed_form(zoom, oversampling, tolerance):
    """sigma = 6 voxels is band-limited at 4 voxels per pixel (its spectrum is 1.5e-5 at that Nyquist),
    so the low-pass leaves the closed form; what is left is the quintic warp's error on a blob 1.5
    intermediate samples wide (measured 1.2e-5 at zoom 0.5, 8.8e-5 at 0.25; 1.1e-5 with two intermediate
    samples per pixel). The old grid at voxel rate measured 3.7e-6 / 3.8e-6: smooth data was never
    aliased, the price of a coarser intermediate image."""
    shape, blobs = (48, 48, 48), [((0.0, 0.0, 0.0), 6.0, 1.0)]
    camera = CameraSpec(azimuth=30, elevation=20, zoom=zoom)
    image = render_xray(phantoms.gaussian_blobs(shape, (1, 1, 1), blobs), camera, warp_oversampling=oversampling)
    ref = reference.gaussian_xray(camera, image.shape[::-1], shape, (1, 1, 1), blobs)
    assert relative_rms(image, ref) <= tolerance


def low_passed_gaussian(x, centre, sigma, period, bins):
    """The ideal low-pass (frequencies p / period, |p| <= bins) of a unit Gaussian's samples, periodic
    in `period`, from its continuous spectrum (the samples' aliases are below 1e-30 for sigma >= 2)."""
    p = np.arange(-bins, bins + 1)
    spectrum = np.sqrt(2 * np.pi) * sigma * np.exp(-2 * (np.pi * sigma * p / period) ** 2)
    return (spectrum * np.exp(2j * np.pi * np.outer(x - centre, p) / period)).real.sum(axis=1) / period


@pytest.mark.parametrize("zoom, size, sigma", [(0.5, 15, 1.5), (0.25, 7, 2.5)])
def test_minified_xray_is_the_ideal_low_pass_of_the_closed_form(zoom, size, sigma):
    """Gaussians of sigma 1.5 and 2.5 voxels are far from band-limited at 2 and 4 voxels per pixel. Seen along x,
    with the pixels on the intermediate samples (n' = 36 = 2 * 18 = 4 * 9, the image inside the box),
    the x-ray is the closed form low-passed to the m/2 bins the slices keep, exactly."""
    shape = (32, 32, 32)
    camera = CameraSpec(azimuth=0, elevation=0, zoom=zoom, size=(size, size))
    image = render_xray(phantoms.gaussian_blobs(shape, (1, 1, 1), [((0.0, 0.0, 0.0), sigma, 1.0)]), camera)
    pixels = 15.5 + (np.arange(size) - (size - 1) / 2) / zoom  # index of y (columns) and z (rows, reversed)
    bins = int(36 * zoom) // 2
    profile = low_passed_gaussian(pixels, 15.5, sigma, 36, bins)
    want = np.sqrt(2 * np.pi) * sigma * np.outer(profile[::-1], profile)  # the integral along x, times y, z
    unfiltered = np.sqrt(2 * np.pi) * sigma * np.outer(*[np.exp(-(pixels - 15.5) ** 2 / (2 * sigma**2))] * 2)
    assert relative_rms(want, unfiltered) > 0.025  # the low-pass is visible: 0.027 and 0.100 (measured)
    assert relative_rms(image, want) <= 1e-6  # measured 1.2e-7 and 1.0e-7: float32


def test_minified_noise_does_not_alias():
    """Periodic uniform noise seen along x at zoom 0.25: the x-ray is the sum along x, whose low-passed
    truth keeps the frequencies up to 4 of 32 per axis (the 8-sample grid's band, Nyquist joined).
    The render is that truth; the unfiltered interpolant at the same pixels (what the warp sampled
    from a voxel-rate intermediate image before) fluctuates about three times as much: aliases."""
    n, size = 32, 7
    noise = np.random.default_rng(5).random((n, n, n))
    camera = CameraSpec(azimuth=0, elevation=0, zoom=0.25, size=(size, size))
    image = render_xray(noise, camera, boundary="periodic")
    columns = 15.5 + (np.arange(size) - (size - 1) / 2) * 4  # y of the columns, z of the rows reversed
    spectrum = np.fft.fft2(noise.sum(axis=2))  # (z, y): the integral along x of the periodic interpolant
    p = np.fft.fftfreq(n, 1 / n)
    phase_z = np.exp(2j * np.pi * np.outer(columns[::-1], p) / n)
    phase_y = np.exp(2j * np.pi * np.outer(columns, p) / n)
    interpolant = (phase_z @ spectrum @ phase_y.T).real / n**2
    spectrum[np.abs(p) > 4, :] = 0  # bins +-4 kept in full: their sum is the joined Nyquist bin
    spectrum[:, np.abs(p) > 4] = 0
    truth = (phase_z @ spectrum @ phase_y.T).real / n**2
    assert relative_rms(image, truth) <= 1e-6  # measured 1.0e-7
    fluctuation = np.std(image - image.mean()) / np.std(interpolant - interpolant.mean())
    assert fluctuation < 0.4  # measured 0.32: sqrt(9^2 / 32^2) = 0.28 of white noise's bins kept


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_compiled_cell_paths_are_numpys_bits(dtype):
    """view.cell_path through kernels.cell_paths (one pass, no float64 weights array) gives the bits of numpy's
    cell_weights cast to the values' type and times the sampling distance in it, on windows whose rows and columns
    cut the cell or not (infinite intervals: rays parallel to a face), cells of zero length included; without the
    kernels it is numpy's, a 0-d path where nothing cuts the cell."""
    from fdrender.renderer import modes

    kernels = modes.compiled_kernels()
    rng = np.random.default_rng(11)
    for _ in range(80):
        rows, cols = rng.integers(1, 30, 2)
        c0 = rng.uniform(-1, 5)
        c1 = c0 + rng.choice([0.0, 0.3, 1.0, rng.uniform(0, 2)])

        def intervals(count):
            inside = np.sort(np.stack([rng.uniform(c0 - 1, c1 + 0.2, count), rng.uniform(c0 - 0.2, c1 + 1, count)], 1), 1)
            inside[rng.random(count) < 0.5] = [-np.inf, np.inf]
            return inside

        inside_i, inside_j = intervals(rows), intervals(cols)
        dk, distance = rng.uniform(0.1, 1.5), rng.uniform(0.1, 2)
        want = np.asarray(view.cell_weights((c0, c1), dk, inside_i, inside_j), dtype=dtype) * np.dtype(dtype).type(distance)
        got = view.cell_path((c0, c1), dk, inside_i, inside_j, distance, dtype, kernels)
        assert got.dtype == dtype
        np.testing.assert_array_equal(got, np.broadcast_to(want, got.shape))
        np.testing.assert_array_equal(view.cell_path((c0, c1), dk, inside_i, inside_j, distance, dtype), want)
    whole = np.tile([-np.inf, np.inf], (4, 1))
    assert view.cell_path((0.0, 0.5), 0.5, whole, whole, 0.25, np.float32, kernels).ndim == 0
