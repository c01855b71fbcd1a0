"""Composite on each final pixel's own ray (fdrender/renderer/final_rays.py): the interpolation onto the rays, the
frame under a sharp transfer function against the converged per-pixel ray integral, and the rule that chooses it."""

import math
from dataclasses import replace

import numpy as np
import pytest

from fdrender.errors import FdrenderWarning
from fdrender.renderer import final_rays, kernels, pipeline
from fdrender.renderer.modes import composite
from fdrender.run.prepare import prepare
from fdrender.scene import (
    CameraSpec,
    RenderSpec,
    Scene,
    TFPoint,
    TransferFunction,
    VolumeSpec,
)
from fdrender.verify import accuracy, reference

N = 48  # the sharp chart panel's blobs (sigma 4 to 7 voxels: band-limited)
CAMERA = CameraSpec(azimuth=30, elevation=20, zoom=1.5, size=(36, 36))
SOFT = TransferFunction(points=(TFPoint(0.0, (1.0, 0.5, 0.2), 0.0), TFPoint(1.0, (0.2, 0.5, 1.0), 0.3)))


@pytest.fixture(scope="module")
def blobs():
    field = reference.GaussianBlobs(tuple(accuracy.sharp_blobs(N)))
    return field, field.sample((N,) * 3, (1.0, 1.0, 1.0)).astype(np.float32)


def scene_for(tf: TransferFunction, sampling_distance: float = 0.5, **render) -> Scene:
    return Scene(volume=VolumeSpec(shape=(N,) * 3), render=RenderSpec(sampling_distance=sampling_distance, **render),
                 transfer_function=tf)


def relative_rms(frame, ref) -> float:
    return float(np.sqrt(np.mean((frame - ref) ** 2)) / np.sqrt(np.mean(ref**2)))


def test_sampling_on_rays_reproduces_cubics_inside_and_beside_the_window():
    """The cubic Lagrange stencil reproduces a cubic in (i, j) to rounding wherever a ray sits, in the window or up to
    a sample beside it (the stencil moves inside, one-sided); each ray's weight is the share of the cell it keeps,
    and an opaque ray or one whose kept interval misses the cell gets weight 0 and value 0."""
    n_i, n_j = 9, 7
    i, j = np.meshgrid(np.arange(n_i, dtype=np.float64), np.arange(n_j, dtype=np.float64), indexing="ij")

    def cubic(a, b):
        return 0.3 + 0.2 * a - 0.05 * a**2 + 0.004 * a**3 - 0.1 * b + 0.02 * a * b**2 + 0.003 * b**3

    channels = np.stack([cubic(i, j), 2 * cubic(j, i)])  # two channels (the value and a gradient component)
    top, left = 3, 5  # the window's place in the intermediate image
    rows = top + np.array([0.0, 2.3, 4.5, 8.9, -0.7, 8.6, 4.0, 4.0, 1.0])
    cols = left + np.array([0.0, 1.7, 3.2, 6.0, 2.0, -0.5, 6.8, 3.0, 3.0])
    count = rows.size
    first_i, first_j = np.empty(count, dtype=np.int64), np.empty(count, dtype=np.int64)
    weights_i, weights_j = np.empty((count, 4)), np.empty((count, 4))
    kernels.lagrange_weights(rows, 4, first_i, weights_i)
    kernels.lagrange_weights(cols, 4, first_j, weights_j)
    k_in, k_out = np.full(count, -10.0), np.full(count, 10.0)
    k_in[6], k_out[7] = 2.25, 1.0  # ray 6 keeps the last three quarters of the cell [2, 3], ray 7 none of it
    transmittance = np.ones(count)
    transmittance[8] = 0
    out, weights = np.empty((2, count)), np.empty(count)
    kernels.sample_on_rays(channels, top, left, rows, cols, first_i, first_j, weights_i, weights_j, k_in, k_out,
                           2.0, 3.0, 1.0, transmittance, np.full(count, np.nan), -np.inf, np.inf, False,
                           kernels.block_sides(channels[0], -np.inf, np.inf), out, weights, count, 0, count)
    a, b = rows - top, cols - left
    kept = slice(0, 7)
    np.testing.assert_allclose(out[0, kept], cubic(a, b)[kept], rtol=0, atol=1e-12)
    np.testing.assert_allclose(out[1, kept], 2 * cubic(b, a)[kept], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(weights, [1, 1, 1, 1, 1, 1, 0.75, 0, 0])
    np.testing.assert_array_equal(out[:, 7:], 0)


def test_rays_whose_bounds_miss_the_visible_range_are_not_interpolated():
    """With `bounded` (the point rule), a ray whose stencil's blocks of samples, widened by the cubic's largest sum
    of |weights|, miss [visible_lo, visible_hi] gets a value well outside that range on the same side instead of its
    interpolant, and gradient 0: wherever the two differ the interpolant was invisible on that side too, and every
    other value, gradient and weight is the same bit. Windows of smooth data with spikes (the interpolant overshoots
    them), NaN and rays across the window's edge."""
    rng = np.random.default_rng(7)
    n_i, n_j, count = 40, 56, 4000
    i, j = np.meshgrid(np.arange(n_i), np.arange(n_j), indexing="ij")
    value = 100 * np.sin(i / 5.0) * np.cos(j / 7.0)
    value[rng.integers(0, n_i, 30), rng.integers(0, n_j, 30)] += rng.normal(0, 300, 30)
    value[3, 50] = np.nan
    channels = np.ascontiguousarray(np.concatenate([value[None], rng.normal(size=(3, n_i, n_j))]), dtype=np.float32)
    top, left = 5, 9
    rows, cols = top + rng.uniform(-2, n_i + 1, count), left + rng.uniform(-2, n_j + 1, count)
    first_i, first_j = np.empty(count, dtype=np.int64), np.empty(count, dtype=np.int64)
    weights_i, weights_j = np.empty((count, 4)), np.empty((count, 4))
    kernels.lagrange_weights(rows, 4, first_i, weights_i)
    kernels.lagrange_weights(cols, 4, first_j, weights_j)
    k_in, k_out = np.full(count, -10.0), np.full(count, 10.0)
    results = {}
    for visible in ((40.0, 90.0), (60.0, np.inf), (-np.inf, -60.0)):
        for bounded in (False, True):
            out, weights = np.empty((4, count), dtype=np.float32), np.empty(count, dtype=np.float32)
            largest = kernels.sample_on_rays(channels, top, left, rows, cols, first_i, first_j, weights_i, weights_j,
                                             k_in, k_out, 2.0, 3.0, 1.0, np.ones(count, dtype=np.float32),
                                             np.full(count, np.nan), *visible, bounded,
                                             kernels.block_sides(channels[0], *visible), out, weights, count, 0, count)
            # the largest norm of the gradient sampled, found as it is made, is the separate pass's to the bit
            assert largest == kernels.largest_gradient(out[1:].reshape(3, 1, count)) > 0
            results[bounded] = out, weights
        (exact, weights), (bounded, bounded_weights) = results[False], results[True]
        np.testing.assert_array_equal(bounded_weights, weights)
        np.testing.assert_array_equal(bounded[1:], exact[1:])
        differ = ~((bounded[0] == exact[0]) | (np.isnan(bounded[0]) & np.isnan(exact[0])))
        lo, hi = visible
        below, above = bounded[0][differ] < lo, bounded[0][differ] > hi
        assert np.all(below | above)
        assert np.all(exact[0][differ][below] < lo) and np.all(exact[0][differ][above] > hi)
        assert differ.sum() > count / 20, (visible, differ.sum())  # measured 210 to 357 of the 4000


def test_a_band_of_columns_samples_its_rays_as_the_whole_rows_do():
    """Rays in image rows 13 wide, sampled in columns 4 .. 9 only: out and weights hold those columns, row by row,
    with the same values and weights as where whole rows are sampled, the rays skipped by the bound among them."""
    rng = np.random.default_rng(5)
    channels = rng.normal(size=(4, 12, 40))
    channels[0] = np.linspace(-10, 10, 40)[None, :] + 0.1 * channels[0]  # blocks of low j miss [0.5, 0.6] below it
    channels = np.ascontiguousarray(channels, dtype=np.float32)
    height, width = 6, 13
    rows, cols = rng.uniform(-1, 13, height * width), rng.uniform(-1, 41, height * width)
    count = rows.size
    first_i, first_j = np.empty(count, dtype=np.int64), np.empty(count, dtype=np.int64)
    weights_i, weights_j = np.empty((count, 4)), np.empty((count, 4))
    kernels.lagrange_weights(rows, 4, first_i, weights_i)
    kernels.lagrange_weights(cols, 4, first_j, weights_j)
    k_in, k_out = rng.uniform(1, 3, count), rng.uniform(2, 4, count)
    results = []
    for col0, col1 in ((0, width), (4, 10)):
        out = np.full((4, height * (col1 - col0)), np.nan, dtype=np.float32)
        weights = np.full(height * (col1 - col0), np.nan, dtype=np.float32)
        kernels.sample_on_rays(channels, 0, 0, rows, cols, first_i, first_j, weights_i, weights_j, k_in, k_out, 2.0,
                               3.0, 1.0, np.ones(count, dtype=np.float32), np.full(count, np.nan), 0.5, 0.6, True,
                               kernels.block_sides(channels[0], 0.5, 0.6), out, weights, width, col0, col1)
        results.append((out.reshape(4, height, -1), weights.reshape(height, -1)))
    (whole, whole_weights), (band, band_weights) = results
    np.testing.assert_array_equal(band, whole[:, :, 4:10])
    np.testing.assert_array_equal(band_weights, whole_weights[:, 4:10])
    assert np.count_nonzero(band_weights) > 10 and not np.isnan(band).any()
    assert (band[0] == np.float32(0.5 - 1.5)).sum() > 5  # the stand-in below the range: the bound skipped these


def test_a_rounding_of_the_interpolant_is_inside_the_bound():
    """A stencil whose interpolant (in float64) lies below visible_lo by less than a float32 step rounds, in out's
    float32, to a value above it: such a ray is interpolated, not skipped (the bound's margin covers the rounding)."""
    largest = np.float32(0.48)
    step = float(np.spacing(largest))
    least = np.float32(largest - np.float32(2 * step))
    signs = np.sign([-1, 9, 9, -1])  # the weights at t = 0.5 on both axes
    value = np.full((16, 16), least, dtype=np.float32)
    for a in range(4):
        for b in range(4):
            value[4 + a, 4 + b] = largest if signs[a] == signs[b] else least
    channels = np.ascontiguousarray(np.stack([value] + [np.ones_like(value)] * 3))
    rows = cols = np.array([5.5])
    first_i, first_j, weights_i, weights_j = (np.empty(1, np.int64), np.empty(1, np.int64), np.empty((1, 4)),
                                              np.empty((1, 4)))
    kernels.lagrange_weights(rows, 4, first_i, weights_i)
    kernels.lagrange_weights(cols, 4, first_j, weights_j)
    lo = float(largest) + 0.8 * step
    for bounded in (False, True):
        out, weights = np.empty((4, 1), np.float32), np.empty(1, np.float32)
        kernels.sample_on_rays(channels, 0, 0, rows, cols, first_i, first_j, weights_i, weights_j, np.array([-10.0]),
                               np.array([10.0]), 2.0, 3.0, 1.0, np.ones(1, np.float32), np.full(1, np.nan), lo, np.inf,
                               bounded, kernels.block_sides(channels[0], lo, np.inf), out, weights, 1, 0, 1)
        assert float(out[0, 0]) > lo and np.all(out[1:, 0] == 1), (bounded, out[:, 0])


def test_the_point_rules_bounds_and_bands_change_no_bit_of_a_frame(blobs, monkeypatch):
    """A point-sampled frame on the final rays, shaded and not, raised from zoom 0.75 and at zoom 1.5: the same
    bits as when every ray of every row and column is interpolated. Also where the transfer function's points are
    not nodes of its classification table, whose linear pieces then give opacity a little beyond the points (the
    bounds are the table's): a peak of half-width 0.0201234567 over blobs that stay above 0.476, just below it."""
    field, _ = blobs
    low = CameraSpec(azimuth=30, elevation=20, zoom=0.75, size=(36, 36))
    off_nodes = accuracy.sharp_transfer_function(half_width=0.0201234567)
    off_nodes = replace(off_nodes, points=off_nodes.points + (TFPoint(1000.0, (0.1, 0.3, 1.0), 0.0),))
    volumes = {"sharp": blobs[1], "off nodes": np.maximum(blobs[1], np.float32(0.476))}
    cases = [("sharp", accuracy.sharp_transfer_function(), False), ("sharp", accuracy.sharp_transfer_function(), True),
             ("off nodes", off_nodes, False)]
    frames = {}
    for name, tf, shading in cases:
        scene = scene_for(tf, shading=shading)
        prepared = prepare(scene, volumes[name])
        for camera in (low, CAMERA):
            assert final_rays.chosen(prepared, scene, pipeline.frame_plan(prepared, scene, camera))
            frames[name, tf, shading, camera.zoom] = pipeline.render_frame(prepared, scene, camera).rgba
    compiled = final_rays.modes.compiled_kernels()

    class Unbounded:
        def __getattr__(self, name):
            return getattr(compiled, name)

        def sample_on_rays(self, *arguments):
            return compiled.sample_on_rays(*arguments[:18], False, *arguments[19:])

    monkeypatch.setattr(final_rays.modes, "compiled_kernels", Unbounded)
    monkeypatch.setattr(final_rays.FinalRays, "band", lambda self, c0, c1: (slice(0, self.row_in.size),
                                                                              slice(0, self.col_in.size)))
    for (name, tf, shading, zoom), frame in frames.items():
        scene = scene_for(tf, shading=shading)
        camera = low if zoom == low.zoom else CAMERA
        np.testing.assert_array_equal(pipeline.render_frame(prepare(scene, volumes[name]), scene, camera).rgba, frame)


def test_sharp_transfer_function_within_2e_2_of_the_per_pixel_ray_integral(blobs):
    """Blobs under a triangular opacity peak of half-width 0.02 at sampling distance 0.5 and default settings
    (integration "auto", which pre-integrates here): within 2e-2 relative RMS of the converged per-pixel ray
    integral (measured 5.3e-3, 5.2e-3 against a reference at step 1/128; the default step 1/32 is 9.0e-4 from that).
    The point rule on the same rays is 0.20 off, and the warp of a composited intermediate image, what the frame
    was before, 0.21: the classified image is sharper than its samples."""
    field, volume = blobs
    scene = scene_for(replace(accuracy.sharp_transfer_function(), integration=TransferFunction().integration))
    prepared = prepare(scene, volume)
    assert final_rays.chosen(prepared, scene, pipeline.plan_view(prepared, scene, CAMERA))
    assert composite.integration(prepared, scene) == "preintegrated"
    ref = reference.render(field, scene, CAMERA).rgba
    error = relative_rms(pipeline.render_frame(prepared, scene, CAMERA).rgba, ref)
    assert error < 2e-2, error
    point = replace(scene, transfer_function=replace(scene.transfer_function, integration="point"))
    assert relative_rms(pipeline.render_frame(prepared, point, CAMERA).rgba, ref) > 10 * error
    warped = relative_rms(_warped(prepared, scene), ref)
    assert warped > 10 * error, (warped, error)


def _warped(prepared, scene, camera=CAMERA) -> np.ndarray:
    saved = final_rays.SHARP
    final_rays.SHARP = math.inf
    try:
        return pipeline.render_frame(prepared, scene, camera).rgba
    finally:
        final_rays.SHARP = saved


def test_rule_keeps_the_warp_for_a_soft_transfer_function(blobs):
    """A transfer function that ramps over the whole value range (0.3 opacity per unit value) times the data's
    steepest gradient (0.195 per voxel unit) changes opacity by 0.06 per voxel unit: 0.03 per intermediate sample at
    zoom 2, below final_rays.SHARP, so the frame is warped as before, to the bit and at no extra cost. The sharp
    peak's measure is 83x that (2.44), far above it."""
    _, volume = blobs
    soft, sharp = scene_for(SOFT), scene_for(accuracy.sharp_transfer_function())
    prepared = prepare(soft, volume)
    zoom2 = CameraSpec(azimuth=30, elevation=20, zoom=2, size=(36, 36))
    plan = pipeline.plan_view(prepared, soft, zoom2)
    assert final_rays.change_per_sample(prepared, soft, plan) < final_rays.SHARP
    assert not final_rays.chosen(prepared, soft, plan)
    np.testing.assert_array_equal(pipeline.render_frame(prepared, soft, zoom2).rgba, _warped(prepared, soft, zoom2))
    assert final_rays.change_per_sample(prepared, sharp, plan) > 40 * final_rays.SHARP
    assert final_rays.chosen(prepared, sharp, plan)


def test_rule_leaves_low_rates_and_classic_shear_warp_to_the_warp(blobs):
    """Below final_rays.MIN_RATE intermediate samples per voxel unit (zoom 0.75 here) the slices' values are too
    coarse to interpolate onto the rays, and 'standard' is classic shear-warp: neither plan composites on the final
    rays, however sharp the transfer function (a frame raises the first's rate: the test below). A crop box does
    not matter: each final ray is cut to its own kept interval."""
    _, volume = blobs
    tf = accuracy.sharp_transfer_function()
    standard, sharp = scene_for(tf, method="standard"), scene_for(tf)
    cropped = Scene(volume=VolumeSpec(shape=(N,) * 3, crop=((-10.0, -10.0, -10.0), (10.0, 10.0, 10.0))),
                    render=RenderSpec(sampling_distance=0.5), transfer_function=tf)
    low = CameraSpec(azimuth=30, elevation=20, zoom=0.75, size=(36, 36))
    for scene, camera, expected in ((standard, CAMERA, False), (sharp, low, False), (sharp, CAMERA, True),
                                    (cropped, CAMERA, True)):
        prepared = prepare(scene, volume)
        assert final_rays.chosen(prepared, scene, pipeline.plan_view(prepared, scene, camera)) is expected


def test_sharp_frame_below_the_rate_is_raised_to_it_and_meets_the_target(blobs):
    """At zoom 0.75 (0.75 intermediate samples per voxel unit) the sharp peak's frame is planned at
    final_rays.MIN_RATE and composited on its final rays: within 2e-2 of the converged per-pixel ray integral at
    sampling distance 0.5 (measured 4.8e-3), where warping at its own rate, what it was before, is 0.34 off. A soft
    transfer function keeps its own rate, to the bit; so does a sharp frame whose raised image would exceed the
    memory limit, with a warning."""
    field, volume = blobs
    low = CameraSpec(azimuth=30, elevation=20, zoom=0.75, size=(36, 36))
    scene = scene_for(replace(accuracy.sharp_transfer_function(), integration=TransferFunction().integration))
    prepared = prepare(scene, volume)
    own = pipeline.plan_view(prepared, scene, low)
    assert final_rays.raised_rate(prepared, scene, own) == final_rays.MIN_RATE
    plan = pipeline.frame_plan(prepared, scene, low)
    assert final_rays.image_rate(prepared, plan) >= final_rays.MIN_RATE
    assert final_rays.chosen(prepared, scene, plan)
    ref = reference.render(field, scene, low).rgba
    error = relative_rms(pipeline.render_frame(prepared, scene, low).rgba, ref)
    assert error < 2e-2, error
    fixed, per_slice = pipeline.slab_costs(prepared, scene, plan)
    tight = replace(prepared, memory_limit=fixed + per_slice - 1)
    with pytest.warns(FdrenderWarning, match="memory limit"):
        warped = pipeline.render_frame(tight, scene, low).rgba
    assert relative_rms(warped, ref) > 10 * error
    # voxels 0.7 x 1 x 1: the grid planned at 1.5 measures 1.4999999999999998, which counts as 1.5
    shape, spacing = (24, 24, 24), (0.7, 1.0, 1.0)
    z, y, x = np.meshgrid(*(np.arange(24) - 11.5,) * 3, indexing="ij")
    anisotropic = Scene(volume=VolumeSpec(shape=shape, spacing=spacing), render=RenderSpec(sampling_distance=0.5),
                        transfer_function=accuracy.sharp_transfer_function())
    prepared = prepare(anisotropic, np.exp(-((0.7 * x) ** 2 + y**2 + z**2) / 32).astype(np.float32))
    plan = pipeline.frame_plan(prepared, anisotropic, replace(low, size=(24, 24)))
    assert final_rays.image_rate(prepared, plan) < final_rays.MIN_RATE
    assert final_rays.chosen(prepared, anisotropic, plan)
    # a third of SOFT's slope: 0.1 x 0.195 / 0.75 = 0.026 per intermediate sample at the frame's own rate
    soft = scene_for(TransferFunction(points=(SOFT.points[0], replace(SOFT.points[1], opacity=0.1))))
    prepared = prepare(soft, volume)
    assert final_rays.raised_rate(prepared, soft, pipeline.plan_view(prepared, soft, low)) is None
    assert pipeline.frame_plan(prepared, soft, low).grids == pipeline.plan_view(prepared, soft, low).grids


def test_sharpness_and_visible_range_of_a_transfer_function():
    """The steepest opacity or premultiplied colour slope per unit value (a step: inf), and the values outside which
    opacity is 0."""
    peak = accuracy.sharp_transfer_function(half_width=0.02)
    assert final_rays.sharpness(peak) == pytest.approx(0.5 / 0.02)
    assert final_rays.visible_range(peak) == (0.48, 0.52)
    assert final_rays.sharpness(SOFT) == pytest.approx(0.3)
    assert final_rays.visible_range(SOFT) == (0.0, math.inf)
    step = TransferFunction(points=(TFPoint(0.2, opacity=0.0), TFPoint(0.2, opacity=0.4)))
    assert final_rays.sharpness(step) == math.inf


@pytest.mark.parametrize("method", ["fourier", "cubic"])
def test_the_data_gradient_is_the_steepest_step_of_the_samples_read_plane_by_plane(method):
    """final_rays.data_gradient reads the samples a few z planes at a time (for fourier, the spectrum's inverse run
    by run): it is the largest neighbouring difference per axis of the whole samples (numpy's inverse), per the axis's
    spacing, combined over the axes, on anisotropic voxels and more planes than one run holds, the steepest step
    between two runs."""
    volume = np.random.default_rng(4).standard_normal((45, 21, 30)).astype(np.float32)
    spacing = (1.0, 2.0, 0.5)  # x, y, z
    scene = Scene(volume=VolumeSpec(shape=volume.shape, spacing=spacing), render=RenderSpec(method=method))
    # the steepest step, along z, between the last plane of the first run and the first of the second
    volume[final_rays.RUN_PLANES - prepare(scene, volume).spectrum.offset[0]:] += 40
    prepared = prepare(scene, volume)
    data = prepared.spectrum
    padded = (np.fft.irfftn(data.data, s=data.padded_shape, axes=(0, 1, 2)) if method == "fourier"
              else data.data)
    samples = padded[tuple(slice(o, o + n) for o, n in zip(data.offset, data.shape, strict=True))]
    assert samples.shape[0] > 2 * final_rays.RUN_PLANES
    unit = min(spacing)
    expected = math.sqrt(sum((float(np.abs(np.diff(samples.astype(np.float64), axis=a)).max())
                              / spacing[2 - a] * unit) ** 2 for a in range(3)))
    assert final_rays.data_gradient(prepared) == pytest.approx(expected, rel=1e-6)  # float32's inverse
