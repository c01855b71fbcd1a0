"""render.gradients: the shading gradients of each option against the analytic gradient of band-limited blobs,
the cheap options against the spectral one, the compiled differences against numpy's, and the frames' bits
whatever the slab budget."""

import itertools
from dataclasses import replace

import numpy as np
import pytest

from fdrender.errors import SceneError
from fdrender.renderer import final_rays, gradients, kernels, modes, pipeline, view
from fdrender.run.prepare import prepare
from fdrender.scene import (
    CameraSpec,
    LightingSpec,
    RenderSpec,
    Scene,
    TFPoint,
    TransferFunction,
    VolumeSpec,
    parse_scene,
)
from fdrender.verify.reference import GaussianBlobs

N = 32
FIELD = GaussianBlobs((((0.5, -0.3, 0.2), 3.0, 1.0), ((5.0, 4.0, -3.0), 2.5, 0.7), ((-6.0, 2.0, 5.0), 2.0, 0.8)))
TF = TransferFunction(points=(TFPoint(0.1, (0.2, 0.4, 1.0), 0.0), TFPoint(0.5, (1.0, 0.8, 0.5), 0.2),
                              TFPoint(0.9, (1.0, 0.3, 0.1), 0.0)))
OPTIONS = ("spectral", "slice", "differences")


def scene_of(option: str, azimuth: float = 30, zoom: float = 2.0) -> tuple[Scene, CameraSpec]:
    scene = Scene(volume=VolumeSpec(shape=(N, N, N)), transfer_function=TF, lighting=LightingSpec(),
                  render=RenderSpec(sampling_distance=0.5, shading=True, gradients=option))
    return scene, CameraSpec(azimuth=azimuth, elevation=20, zoom=zoom, size=(int(N * zoom), int(N * zoom)))


@pytest.fixture(scope="module")
def volume():
    return FIELD.sample((N, N, N), (1.0, 1.0, 1.0))


def captured(volume, option: str, azimuth: float = 30, zoom: float = 2.0):
    """Every composited sample of one frame: (world points (n, 3), gradients (n, 3), TF opacity of the exact value)."""
    scene, camera = scene_of(option, azimuth, zoom)
    prepared = prepare(scene, volume)
    plans, points, grads = [], [], []
    plan_view, accumulate = pipeline.plan_view, modes.accumulate
    centre = (N - 1) / 2

    def planned(*args, **kwargs):
        plans.append(plan_view(*args, **kwargs))
        return plans[-1]

    def kept(acc, values, rows, cols, weights, gradient=None, k=0.0, largest=None, path=None):
        plan = plans[-1]
        fact, (grid_i, grid_j) = plan.fact, plan.grids
        point = np.empty(values.shape + (3,))
        point[..., fact.i] = (grid_i.start + np.arange(rows.start, rows.stop) * grid_i.delta
                              + fact.slope[0] * (k - plan.k_ref))[:, None]
        point[..., fact.j] = (grid_j.start + np.arange(cols.start, cols.stop) * grid_j.delta
                              + fact.slope[1] * (k - plan.k_ref))[None, :]
        point[..., fact.k] = k
        points.append((point - centre).reshape(-1, 3))
        grads.append(np.moveaxis(np.asarray(gradient, dtype=np.float64), 0, -1).reshape(-1, 3))
        return accumulate(acc, values, rows, cols, weights, gradient, k, largest, path)

    # the intermediate image's samples are what this captures: the warp path, whatever the transfer function
    # (a sharp one composites on the final rays otherwise, renderer/final_rays.py)
    pipeline.plan_view, modes.accumulate, sharp = planned, kept, final_rays.SHARP
    final_rays.SHARP = np.inf
    try:
        frame = pipeline.render_frame(prepared, scene, camera)
    finally:
        pipeline.plan_view, modes.accumulate, final_rays.SHARP = plan_view, accumulate, sharp
    world, got = np.concatenate(points), np.concatenate(grads)
    opacity = np.interp(FIELD.value(world), [p.value for p in TF.points], [p.opacity for p in TF.points])
    return world, got, opacity, frame


def angles(exact: np.ndarray, got: np.ndarray) -> np.ndarray:
    cos = np.sum(exact * got, axis=1) / (np.linalg.norm(exact, axis=1) * np.linalg.norm(got, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


# measured (32³, zoom 2, sampling 0.5, float32): spectral 3e-5, slice 5e-5, differences 1e-4 degrees
@pytest.mark.parametrize("option, tolerance", [("spectral", 1e-3), ("slice", 1e-3), ("differences", 1e-3)])
def test_normals_match_the_analytic_gradient(volume, option, tolerance):
    """Where the transfer function gives a sample opacity (well inside it: 10 % of the peak), the gradient each option
    hands to shading points along the blobs' analytic gradient to within `tolerance` degrees on average and 0.05
    degrees at worst, and its length is the analytic one's to 1e-3: the differences of the zoomed, band-limited
    slices are as good a normal as the derivative theorem's."""
    world, got, opacity, _ = captured(volume, option)
    seen = opacity > 0.1 * 0.2
    exact = FIELD.gradient(world[seen])
    error = angles(exact, got[seen])
    assert seen.sum() > 10_000
    assert error.mean() < tolerance, error.mean()
    assert error.max() < 0.05, error.max()
    length = np.linalg.norm(got[seen], axis=1) / np.linalg.norm(exact, axis=1)
    np.testing.assert_allclose(length, 1, atol=1e-3)


@pytest.mark.parametrize("option", ["slice", "differences"])
@pytest.mark.parametrize("azimuth", [30, 120, 250])  # k = x and y, rays front to back and back to front
def test_cheap_gradients_agree_with_the_spectral_ones(volume, option, azimuth):
    """Two methods, one answer: at every visible sample the differences' gradient is the derivative theorem's to 1e-3
    of the largest gradient, and the frames agree to 1e-4 (RMS); invisible samples get gradient 0, which they never
    use (their opacity is 0)."""
    world, spectral, _, frame = captured(volume, "spectral", azimuth)
    _, cheap, _, cheap_frame = captured(volume, option, azimuth)
    value = FIELD.value(world)
    visible = (value > 0.11) & (value < 0.89)  # inside the transfer function's support, with room for the rounding
    scale = np.abs(spectral).max()
    assert np.abs(cheap[visible] - spectral[visible]).max() < 1e-3 * scale
    invisible = (value < 0.05) | (value > 0.95)
    assert invisible.sum() > 1000 and not np.any(cheap[invisible])
    rms = np.sqrt(np.mean((cheap_frame.rgba - frame.rgba) ** 2))
    assert rms < 1e-4, rms
    assert frame.rgba[..., 3].max() > 0.3


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("p", [2, 4, 6])
def test_compiled_differences_are_numpys(dtype, p):
    """kernels.difference_gradient computes gradients.difference_gradient's formula bit for bit (both in the planes'
    type, the sums in one order): in-slice and along-ray differences, half-width 4's own loop and the general one,
    windows wrapping around the period once or several times, rows and runs of columns with nothing visible
    (zeroed without differences) beside runs with something visible, 0 outside the visible range."""
    rng = np.random.default_rng(p)
    m_i, m_j = 20, 90
    planes = rng.standard_normal((2 * p + 1, m_i, m_j)).astype(dtype)
    planes[:, :, 40:75] += 10  # columns no value of which is visible: whole chunks of a window skip the differences
    planes[:, 5:7] += 10  # and whole rows
    planes = tuple(planes)
    whole_i = rng.integers(-30, 30, 2 * p + 1)
    whole_i[p] = 0  # the middle slice's rows 5 and 6, columns 40-74 are a's and b's + (0, 8)
    c = gradients.coefficients(p)
    # windows that wrap around the period at random offsets, and (small offsets, the narrow window) that do not
    for whole_j, along_ray, (h, w, first_i, first_j) in itertools.product(
            (rng.integers(-100, 100, 2 * p + 1), rng.integers(0, 10, 2 * p + 1)), (True, False),
            ((11, 9, 3, 15), (14, 80, 0, 8), (5, 200, 2, -3))):  # 200: wider than m_j
        whole_j[p] = 0
        k_values = rng.standard_normal((h, w)).astype(dtype)
        reference = np.empty((3, h, w), dtype=dtype)
        gradients.difference_gradient(planes, whole_i, whole_j, first_i, first_j, c, (1.7, 2.1), along_ray,
                                      (0.3, -0.6), -2.0, k_values, (-1.0, 1.5), (2, 0, 1),
                                      np.array([1.0, 2.0, 0.5]), reference)
        compiled = np.empty((3, h, w), dtype=dtype)
        largest = kernels.difference_gradient(planes, whole_i, whole_j, first_i, first_j, m_i, m_j, c, 1.7, 2.1,
                                              along_ray, 0.3, -0.6, -2.0, k_values, -1.0, 1.5, np.array([2, 0, 1]),
                                              1 / np.array([1.0, 2.0, 0.5]), 0, h, compiled)
        np.testing.assert_array_equal(compiled, reference)
        # the largest norm, folded in row by row, is the separate pass's, to the bit
        assert largest == kernels.largest_gradient(reference) > 0
        # in two pieces of rows (as the frame's two threads share a window), the same bits and largest norm
        halves = np.full((3, h, w), np.nan, dtype=dtype)
        pieces = [kernels.difference_gradient(planes, whole_i, whole_j, first_i, first_j, m_i, m_j, c, 1.7, 2.1,
                                              along_ray, 0.3, -0.6, -2.0, k_values, -1.0, 1.5, np.array([2, 0, 1]),
                                              1 / np.array([1.0, 2.0, 0.5]), start, stop, halves)
                  for start, stop in ((h // 2, h), (0, h // 2))]
        np.testing.assert_array_equal(halves, reference)
        assert max(pieces) == largest
        assert not (reference == 0).all()
        if w == 80:
            zero = (reference == 0).all(axis=0)
            assert zero[5:7].all() and not zero[7].all()  # rows with nothing visible
            assert zero[:, 32:64].all() and not zero[:, 20:32].all()  # a chunk with nothing visible


def test_compiled_differences_keep_the_visible_range_exactly():
    """A float32 value exactly at lo or hi is visible and its neighbours one ulp outside are not, though lo and hi
    are float64 numbers between float32 ones: the kernel rounds them inward to the planes' type, which keeps
    the same members (numpy's reference compares in float64)."""
    p = 4
    lo, hi = 0.1, 0.7  # neither is a float32
    values = np.array([np.nextafter(np.float32(lo), np.float32(0)), np.float32(lo), np.nextafter(np.float32(lo), np.float32(1)),
                       np.float32(0.5), np.nextafter(np.float32(hi), np.float32(0)), np.float32(hi),
                       np.nextafter(np.float32(hi), np.float32(1))], dtype=np.float32)
    plane = np.tile(np.linspace(0, 1, 40, dtype=np.float32), (12, 1))
    plane[4, :7] = values
    planes = tuple(plane + np.float32(0.01) * (t - p) for t in range(2 * p + 1))  # the middle one is plane
    whole = np.zeros(2 * p + 1, dtype=np.int64)
    c = gradients.coefficients(p)
    args = (whole, whole, 4, 0)
    reference = np.empty((3, 1, 40), dtype=np.float32)
    gradients.difference_gradient(planes, *args, c, (1.0, 1.0), True, (0.0, 0.0), 1.0, np.zeros((1, 1), np.float32),
                                  (lo, hi), (0, 1, 2), np.ones(3), reference)
    compiled = np.empty((3, 1, 40), dtype=np.float32)
    kernels.difference_gradient(planes, *args, 12, 40, c, 1.0, 1.0, True, 0.0, 0.0, 1.0, np.zeros((1, 1), np.float32),
                                lo, hi, np.array([0, 1, 2]), np.ones(3), 0, 1, compiled)
    np.testing.assert_array_equal(compiled, reference)
    seen = (compiled != 0).any(axis=0)[0, :7]
    assert seen.tolist() == [values[b] >= lo and values[b] <= hi for b in range(7)]
    assert (values[1] >= lo) != (values[0] >= lo)  # the case is at the edge


def test_differences_of_a_sine_are_its_derivative():
    """The order-2p central difference of sin(w x) at step 1 is w cos(w x) times 1 - O(w^2p): at w = pi/4 (a quarter
    of the zoomed grid's Nyquist, the voxels' Nyquist at zoom 4, half of it at zoom 2) the relative error is 1.2e-2
    for p = 2, 1.9e-4 for p = 4, 3.5e-6 for p = 6."""
    x, w = 0.3, np.pi / 4
    for p, tolerance in ((2, 1.5e-2), (4, 2.5e-4), (6, 5e-6)):
        c = gradients.coefficients(p)
        got = sum(c[t - 1] * (np.sin(w * (x + t)) - np.sin(w * (x - t))) for t in range(1, p + 1))
        assert abs(got / (w * np.cos(w * x)) - 1) < tolerance, (p, got)
    np.testing.assert_allclose(gradients.coefficients(1), [0.5])
    np.testing.assert_allclose(gradients.coefficients(2), [2 / 3, -1 / 12])


def test_row_offsets_are_the_windows():
    """gradients.whole_and_shift gives each slice the shift and zoomed rows view.slice_windows gives it, bit for bit:
    the differences along the ray read the very samples compositing reads."""
    scene, camera = scene_of("differences", 40)
    prepared = prepare(scene, FIELD.sample((N, N, N), (1.0, 1.0, 1.0)))
    plan = pipeline.plan_view(prepared, scene, camera)
    for axis, grid, slope in ((0, plan.grids[0], plan.fact.slope[0]), (1, plan.grids[1], plan.fact.slope[1])):
        windows = view.slice_windows(grid, slope, plan.positions, plan.cells, plan.k_ref)
        whole, shift = gradients.whole_and_shift(grid.start, grid.offset, grid.delta, slope, plan.positions, plan.k_ref)
        for w, window in enumerate(windows):
            assert shift[w] == window.shift
            np.testing.assert_array_equal(window.rows, (np.arange(window.first, window.stop) + whole[w]) % grid.m)


@pytest.mark.parametrize("option", ["slice", "differences"])
def test_frames_are_identical_at_three_budgets(volume, option):
    """Budgets for 1, about 12 and all slices per pass give bit-identical frames with the cheap gradients: the halo
    slices before and after the frame, and the batches held for the differences along the ray, do not depend on
    where a slab ends."""
    scene, camera = scene_of(option, 100)
    reference = prepare(scene, volume)
    plan = pipeline.plan_view(reference, scene, camera)
    frames = []
    for extra in (1, 12, 10**6):
        fixed, per_slice = pipeline.slab_costs(reference, scene, plan)
        frames.append(pipeline.render_frame(prepare(scene, volume, memory_limit=fixed + extra * per_slice), scene,
                                            camera).rgba)
    for frame in frames[1:]:
        np.testing.assert_array_equal(frame, frames[0])
    assert frames[0][..., 3].max() > 0.3


def test_an_unknown_option_is_refused():
    """render.gradients takes one of the four names, with the usual one-line message."""
    with pytest.raises(SceneError) as info:
        parse_scene({"volume": {"phantom": "marschner-lobb"}, "render": {"gradients": "fast"},
                     "transfer_function": {"points": [{"value": 0, "opacity": 0.1}]}})
    assert ('render.gradients: unknown value (got "fast"; expected one of "auto", "spectral", "slice", "differences")'
            in str(info.value))



def test_auto_takes_differences_where_the_grids_are_fine_enough(volume):
    """"auto" (the default) takes the differences at zoom 2 and sampling 0.5 (the chart's case where they matched the
    derivative theorem), the in-slice differences with the k stream at sampling 1, and the derivative theorem at zoom
    1; "standard" keeps its own central differences whatever the key says; a frame that shades nothing needs none."""
    assert RenderSpec().gradients == "auto"
    chosen = {}
    for zoom, distance in ((2.0, 0.5), (2.0, 1.0), (1.0, 0.5), (1.5, 0.25)):
        scene, camera = scene_of("auto", zoom=zoom)
        scene = replace(scene, render=replace(scene.render, sampling_distance=distance))
        chosen[zoom, distance] = pipeline.gradient_option(scene, pipeline.plan_view(prepare(scene, volume), scene,
                                                                                    camera))
    assert chosen == {(2.0, 0.5): "differences", (2.0, 1.0): "slice", (1.0, 0.5): "spectral", (1.5, 0.25): "spectral"}
    scene, camera = scene_of("differences")
    standard = replace(scene, render=replace(scene.render, method="standard"))
    assert pipeline.gradient_option(standard, pipeline.plan_view(prepare(standard, volume), standard, camera)) \
        == "spectral"
    unshaded = replace(scene, render=replace(scene.render, shading=False))
    assert pipeline.gradient_option(unshaded, pipeline.plan_view(prepare(unshaded, volume), unshaded, camera)) is None
