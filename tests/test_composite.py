"""Compositing against closed forms, and the compiled kernels against the numpy formulas they repeat."""

import numpy as np
import pytest

from fdrender.renderer import modes, optics, pipeline, view
from fdrender.renderer.modes import composite as composite_mode
from fdrender.renderer.modes import iso as iso_mode
from fdrender.run.prepare import prepare
from fdrender.scene import CameraSpec, LightingSpec, LightSpec, RenderSpec, Scene, TFPoint, TransferFunction, VolumeSpec
from fdrender.verify import reference

# Central rays stay >= 18 pixels from the box's silhouette: the quintic warp's ringing from that step
# decays as 0.43 per pixel (2.6e-4 at 8 pixels), and these tests are about compositing, not the warp.
SHAPE = (40, 44, 36)


def constant_scene(alpha, sd, color=(1.0, 0.5, 0.25), mode="composite", shape=SHAPE):
    tf = TransferFunction(points=(TFPoint(0.0, color, alpha), TFPoint(1.0, color, alpha)))
    scene = Scene(volume=VolumeSpec(shape=shape, boundary="periodic"),
                  render=RenderSpec(mode=mode, sampling_distance=sd), transfer_function=tf)
    return scene, np.full(shape[::-1], 0.5, dtype=np.float32)


@pytest.mark.parametrize("alpha, sd", [(0.05, 0.5), (0.2, 0.3), (0.01, 1.7)])
@pytest.mark.parametrize("view_angles", [(0, 0), (30, 20), (90, -90)])
def test_constant_slab_transmittance(alpha, sd, view_angles):
    """A ray crossing L voxel units of constant density keeps (1 - alpha)^L of the background."""
    scene, volume = constant_scene(alpha, sd)
    camera = CameraSpec(azimuth=view_angles[0], elevation=view_angles[1], zoom=1.0, size=(9, 9))
    frame = pipeline.render_frame(prepare(scene, volume), scene, camera)
    fact = view.factorize(camera, (1.0, 1.0, 1.0))
    length = SHAPE[fact.k] * fact.step_length  # central rays enter and leave through the k faces
    transmittance = (1 - alpha) ** length
    centre = frame.rgba[4, 4]
    assert centre[3] == pytest.approx(1 - transmittance, rel=1e-5)
    np.testing.assert_allclose(centre[:3], np.array([1.0, 0.5, 0.25]) * (1 - transmittance), rtol=1e-5)


def test_opacity_correction_is_independent_of_the_sampling_distance():
    """2 voxel units of alpha_tf = 0.3 are 1 - 0.7^2 opaque, however finely they are sampled."""
    for sd in (0.25, 0.5, 2.0):
        alpha = optics.corrected_opacity(np.array([0.3]), sd)
        np.testing.assert_allclose(1 - (1 - alpha) ** (2 / sd), 1 - 0.7**2)
    assert optics.corrected_opacity(np.array([1.0]), 0.5)[0] == 1.0


@pytest.mark.parametrize("compiled", [False, True])
def test_an_opaque_transfer_function_gives_a_finite_image(compiled, monkeypatch):
    """opacity 1 (a common preset) is log1p(-1) = -inf; on the samples outside the box (no path) that
    made NaN, which the warp spread over the whole frame. A ray through the opaque cube is opaque."""
    monkeypatch.setattr(modes, "kernels_pay", lambda acc, samples: compiled)
    scene, volume = constant_scene(1.0, 0.5)
    camera = CameraSpec(azimuth=30, elevation=20, size=(80, 80))
    frame = pipeline.render_frame(prepare(scene, volume), scene, camera)
    assert np.all(np.isfinite(frame.rgba))
    np.testing.assert_allclose(frame.rgba[40, 40], [1.0, 0.5, 0.25, 1.0], rtol=1e-6)
    assert frame.rgba[0, 0, 3] == 0  # outside the box: nothing
    alpha = optics.corrected_opacity(np.array([1.0, 1.0, 0.5], dtype=np.float32), np.array([0.5, 0.0, 0.0]))
    np.testing.assert_array_equal(alpha, [1.0, 0.0, 0.0])
    assert optics.corrected_opacity(np.array([1.0]), 0.0)[0] == 0


def test_background_is_composited_under():
    """The background shows unchanged outside the volume and under a constant slab with its transmittance 0.9^L
    (L = 40 voxels), checked against the closed-form colour."""
    scene, volume = constant_scene(0.1, 0.5)
    scene = Scene(volume=scene.volume, transfer_function=scene.transfer_function,
                  render=RenderSpec(mode="composite", sampling_distance=0.5, background=(0.0, 0.0, 1.0, 1.0)))
    camera = CameraSpec(azimuth=0, elevation=0, size=(90, 90))
    frame = pipeline.render_frame(prepare(scene, volume), scene, camera)
    np.testing.assert_allclose(frame.rgba[0, 0], [0, 0, 1, 1])  # outside the volume: the background
    t = 0.9 ** SHAPE[0]
    np.testing.assert_allclose(frame.rgba[45, 45], [1 - t, 0.5 * (1 - t), 0.25 * (1 - t) + t, 1], rtol=1e-5)


def test_mip_of_a_constant_is_the_constant_and_outside_is_uncovered():
    """MIP of a constant 0.5 volume is 0.5 with full coverage on a central ray, and zero colour and coverage outside
    the box."""
    scene, volume = constant_scene(0.1, 0.5, mode="mip")
    camera = CameraSpec(azimuth=10, elevation=10, size=(90, 90))
    frame = pipeline.render_frame(prepare(scene, volume), scene, camera)
    assert frame.rgba[45, 45, 0] == pytest.approx(0.5, rel=1e-6)
    assert frame.rgba[45, 45, 3] == 1 and frame.rgba[0, 0, 3] == 0 and frame.rgba[0, 0, 0] == 0


def test_xray_of_a_constant_is_value_times_path_length():
    """The x-ray of a constant 0.5 along an axis is 0.5 times the 40-voxel path, at a sampling distance (0.37) that
    does not divide it."""
    scene, volume = constant_scene(0.1, 0.37, mode="xray")
    camera = CameraSpec(azimuth=0, elevation=0, size=(9, 9))
    frame = pipeline.render_frame(prepare(scene, volume), scene, camera)
    assert frame.rgba[4, 4, 0] == pytest.approx(0.5 * SHAPE[0], rel=1e-6)


@pytest.mark.parametrize("angles", [(30, 20), (45, 45), (100, -60), (0, 90), (0, 0)])
def test_xray_of_a_constant_is_the_exact_path_length_whichever_face_rays_leave_by(angles):
    """Samples near the side faces count the share of their interval inside the box, so the quadrature
    is exact for every ray. Checked on the intermediate image: the path length of a box has kinks
    along its projected edges, which the final warp (like any interpolation) cannot reproduce."""
    shape = (20, 24, 16)
    scene, volume = constant_scene(0.1, 0.5, mode="xray", shape=shape)
    volume[...] = 1.0
    prepared = prepare(scene, volume)
    plan = pipeline.plan_view(prepared, scene, CameraSpec(azimuth=angles[0], elevation=angles[1]))
    value = pipeline.intermediate_image(prepared, scene, plan)[0]
    grid_i, grid_j = plan.grids
    fact = plan.fact
    origins = pipeline.intermediate_origins(plan)
    # in index space with unit spacing, the ray origin + t d has path length t |d| = t
    t_near, t_far = reference.box_interval(origins - (np.array(shape) - 1) / 2, np.array(fact.direction),
                                            shape, (1.0, 1.0, 1.0))
    # a ray lying exactly in a face (possible only along an axis it does not move along) is a tie
    # that rounding may settle either way
    untied = np.ones(value.shape, dtype=bool)
    for axis in range(3):
        if fact.direction[axis] == 0:
            for face in (-0.5, shape[axis] - 0.5):
                untied &= np.abs(origins[..., axis] - face) > 1e-9
    length = np.clip(t_far - t_near, 0, None)
    np.testing.assert_allclose(value[untied], length[untied], atol=2e-5, rtol=2e-6)


def test_mip_edge_stays_within_the_data():
    """Where no ray had a sample the maximum is undefined; the warp must not blend 0 into the edge."""
    scene, volume = constant_scene(0.1, 0.5, mode="mip")
    volume[...] = -1.5
    frame = pipeline.render_frame(prepare(scene, volume), scene, CameraSpec(azimuth=30, elevation=20))
    covered = frame.rgba[..., 3] == 1
    np.testing.assert_allclose(frame.rgba[..., 0][covered], -1.5, atol=1e-4)
    assert np.all(frame.rgba[..., 0][~covered] == 0)


def test_composite_frames_are_valid_premultiplied_rgba():
    """The warp filter overshoots at edges; the frame still has 0 <= colour <= alpha <= 1."""
    tf = TransferFunction(points=(TFPoint(0.0, (1, 1, 1), 0.0), TFPoint(0.5, (1, 0.2, 0.1), 1.0)))
    shape = (16, 16, 16)
    volume = np.zeros(shape, np.float32)
    volume[4:12, 4:12, 4:12] = 1.0  # a hard-edged cube: as much overshoot as a warp can make
    scene = Scene(volume=VolumeSpec(shape=shape), render=RenderSpec(sampling_distance=0.5), transfer_function=tf)
    frame = pipeline.render_frame(prepare(scene, volume), scene, CameraSpec(azimuth=30, elevation=20, zoom=3))
    rgb, alpha = frame.rgba[..., :3], frame.rgba[..., 3:]
    assert alpha.min() >= 0 and alpha.max() <= 1 and alpha.max() > 0.99
    assert np.all(rgb >= 0) and np.all(rgb <= alpha)


def test_zero_boundary_pads_with_the_background_value():
    """CT air is -1000, not 0: padding with it keeps a constant volume constant up to its faces."""
    scene, volume = constant_scene(0.1, 0.5, mode="xray")
    volume[...] = -1000.0
    camera = CameraSpec(azimuth=0, elevation=0, size=(9, 9))
    for pad, exact in ((0.0, False), (-1000.0, True)):
        padded = Scene(volume=VolumeSpec(shape=SHAPE, boundary="zero", pad_value=pad), render=scene.render)
        value = pipeline.render_frame(prepare(padded, volume), padded, camera).rgba[4, 4, 0]
        assert (value == pytest.approx(-1000.0 * SHAPE[0], rel=1e-5)) == exact


def test_iso_crossing_is_the_root_of_the_hermite_curve():
    """Quadratics through a root r in (0, 1), monotone on [0, 1]: the cubic Hermite curve of their end
    values and slopes is the quadratic itself, so the crossing is r to rounding. (Before Newton's exact
    roots were kept, 602 of these 2000 were bisected away from r, by up to 0.06.)"""
    rng = np.random.default_rng(5)
    r, b = rng.uniform(0.02, 0.98, 2000), rng.uniform(0.5, 2, 2000)
    c = rng.uniform(-0.4, 0.4, 2000) * b
    f = lambda u: (u - r) * (b + c * u)  # noqa: E731
    slope = lambda u: b + c * (2 * u - r)  # noqa: E731
    u = iso_mode._hermite_root(f(0.0), f(1.0), slope(0.0), slope(1.0))
    np.testing.assert_allclose(u, r, rtol=0, atol=1e-12)  # measured 3.3e-16


# --- the compiled kernels (fdrender.renderer.kernels) against the numpy formulas they repeat -----------------------

# Values below the first point, at every point, between them and above the last: each branch of np.interp.
KERNEL_TF = (TFPoint(0.1, (0.2, 0.4, 1.0), 0.0), TFPoint(0.5, (1.0, 0.8, 0.5), 0.3),
             TFPoint(0.8, (0.9, 0.1, 0.0), 0.9), TFPoint(1.5, (1.0, 0.3, 0.1), 0.05))
GRID, TOP, LEFT = (30, 34), 3, 5  # the intermediate image, and where the slices' windows start in it


def kernel_slices(dtype, count=12, seed=7, gradient_dtype=None):
    """Slices of samples (with exact TF points among them), gradients (some exactly zero: flat samples;
    float64 beside float32 samples where the spacing is a numpy float64) and weights (scalar inside,
    arrays where rays enter or leave the box)."""
    rng = np.random.default_rng(seed)
    shape = (GRID[0] - TOP - 2, GRID[1] - LEFT - 1)
    slices = []
    for s in range(count):
        values = rng.uniform(-0.2, 1.8, shape)
        values.flat[rng.integers(0, values.size, 40)] = rng.choice([p.value for p in KERNEL_TF], 40)
        gradient = rng.normal(0, 0.5, (3,) + shape)
        gradient[:, rng.uniform(size=shape) < 0.05] = 0
        weights = 1.0 if s % 3 else rng.uniform(0, 1, shape)
        slices.append((values.astype(dtype), gradient.astype(gradient_dtype or dtype), weights, float(s) * 0.7))
    return slices


def accumulated(mode, dtype, compiled, slices, lights=None, gradient_weight=None, iso_value=0.5):
    tf = TransferFunction(points=KERNEL_TF, gradient_weight=gradient_weight)
    acc = modes.new_accumulator(mode, GRID, dtype, 0.8, tf, compiled, lights=lights, voxel_unit=0.9,
                                    iso_value=iso_value, step=np.array([0.3, -0.45, 1.0]))
    for values, gradient, weights, k in slices:
        rows, cols = slice(TOP, TOP + values.shape[0]), slice(LEFT, LEFT + values.shape[1])
        modes.accumulate(acc, values, rows, cols, weights, gradient, k)
    return acc


TWO_LIGHTS = LightingSpec(ambient=0.15, diffuse=0.6, specular=0.4, shininess=20.0,
                          lights=(LightSpec(direction=(1.0, 0.5, 0.2)), LightSpec(direction=(-1.0, 0.3, -0.4),
                                                                                   color=(1.0, 0.8, 0.6))))


TYPES = [(np.float32, None), (np.float64, None), (np.float32, np.float64)]  # samples, gradient (None: the same)


@pytest.mark.parametrize("dtype, gradient_dtype", TYPES)
@pytest.mark.parametrize("gradient_weight", [None, (0.2, 0.9)])
def test_compiled_composite_is_numpys_to_the_bit(dtype, gradient_dtype, gradient_weight):
    """Unshaded, the kernels make numpy's operations in numpy's order (np.interp's segment and slope, the
    gradient weight in the gradient's type, numpy's own opacity correction, the blend in the precision):
    the same bits."""
    slices = kernel_slices(dtype, gradient_dtype=gradient_dtype)
    reference = accumulated("composite", dtype, False, slices, gradient_weight=gradient_weight)
    compiled = accumulated("composite", dtype, True, slices, gradient_weight=gradient_weight)
    inside = reference.transmittance[TOP:-2, LEFT:-1]
    assert inside.min() > 0 and 0.01 < np.median(inside) < 0.5  # translucent: every slice counts
    np.testing.assert_array_equal(compiled.color, reference.color)
    np.testing.assert_array_equal(compiled.transmittance, reference.transmittance)


@pytest.mark.parametrize("dtype, gradient_dtype", TYPES)
@pytest.mark.parametrize("lighting", [LightingSpec(), TWO_LIGHTS], ids=["headlight", "two-lights"])
@pytest.mark.parametrize("gradient_weight", [None, (0.2, 0.9)])
def test_compiled_shaded_composite_agrees_with_numpy(dtype, gradient_dtype, lighting, gradient_weight):
    """Shaded, numpy's normals go through BLAS (tensordot) and the kernel's integer shininess through
    repeated squaring, not pow: both within float64 rounding, so the float32 colours agree to their last
    bit or so (measured: identical)."""
    lights = optics.frame_lights(lighting, np.array([0.2, 0.3, -0.93]) / np.linalg.norm([0.2, 0.3, -0.93]))
    slices = kernel_slices(dtype, gradient_dtype=gradient_dtype)
    reference = accumulated("composite", dtype, False, slices, lights, gradient_weight)
    compiled = accumulated("composite", dtype, True, slices, lights, gradient_weight)
    tolerance = 4 * np.finfo(dtype).eps
    np.testing.assert_allclose(compiled.color, reference.color, rtol=tolerance, atol=tolerance)
    np.testing.assert_array_equal(compiled.transmittance, reference.transmittance)


def test_compiled_composite_of_opaque_rays():
    """Rays that reach the transmittance floor are flushed to 0, and stay 0 in both (the shaded kernel
    skips them: they add colour x 0)."""
    lights = optics.frame_lights(LightingSpec(), np.array([0.0, 0.0, -1.0]))
    slices = [(np.full(values.shape, 0.8, values.dtype), gradient, weights, k)
              for values, gradient, weights, k in kernel_slices(np.float32, count=60)]
    for shading in (None, lights):
        reference = accumulated("composite", np.float32, False, slices, shading)
        compiled = accumulated("composite", np.float32, True, slices, shading)
        inside = reference.transmittance[TOP:TOP + slices[0][0].shape[0], LEFT:LEFT + slices[0][0].shape[1]]
        assert np.all(inside == 0)
        np.testing.assert_array_equal(compiled.transmittance, reference.transmittance)
        np.testing.assert_allclose(compiled.color, reference.color, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("dtype, gradient_dtype", TYPES)
@pytest.mark.parametrize("iso_value", [0.5, 0.1])  # 0.1 is not a float32: compared in the precision
def test_compiled_iso_crossings_agree_with_numpy(dtype, gradient_dtype, iso_value):
    """The compiled iso kernel finds the same hits as numpy (some but not all rays hit), crossing positions within
    1e-12 and gradients within float rounding, and the rest of the accumulator bit for bit."""
    slices = kernel_slices(dtype, count=6, gradient_dtype=gradient_dtype)
    reference = accumulated("iso", dtype, False, slices, iso_value=iso_value)
    compiled = accumulated("iso", dtype, True, slices, iso_value=iso_value)
    assert 100 < reference.hit.sum() < reference.hit.size
    np.testing.assert_array_equal(compiled.hit, reference.hit)
    np.testing.assert_allclose(compiled.hit_k, reference.hit_k, rtol=0, atol=1e-12)  # measured 2e-16
    np.testing.assert_allclose(compiled.hit_gradient, reference.hit_gradient, rtol=1e-6, atol=1e-7)
    for name in ("value", "gradient", "last_k"):
        np.testing.assert_array_equal(getattr(compiled, name), getattr(reference, name))


def test_compiled_hermite_root_is_numpys():
    """The compiled Hermite root agrees with numpy's within 1e-15 on random curves, roots at an end and curves
    without a change of sign included."""
    from fdrender.renderer import kernels

    rng = np.random.default_rng(5)
    d0, d1 = rng.uniform(-1, 0, 500), rng.uniform(0, 1, 500)
    d0[:3], d1[:3] = 0.0, (1.0, 0.0, -0.5)  # a root at an end; no change of sign
    m0, m1 = rng.uniform(-2, 2, 500), rng.uniform(-2, 2, 500)
    expected = iso_mode._hermite_root(d0, d1, m0, m1)
    got = np.array([kernels.hermite_root(*args) for args in zip(d0, d1, m0, m1, strict=True)])
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-15)


def test_compiled_classification_is_np_interp():
    """The compiled transfer-function lookup is np.interp bit for bit: at, just below and above every point, far
    outside, at NaN, at random values, and for a single point."""
    from fdrender.renderer import kernels

    for points in (KERNEL_TF, KERNEL_TF[1:2]):  # and a single point: every value takes it
        xs, table, slopes = optics.tf_tables(TransferFunction(points=points))
        values = np.concatenate([xs, np.nextafter(xs, -np.inf), np.nextafter(xs, np.inf), [-1e30, 1e30, np.nan],
                                 np.random.default_rng(1).uniform(-1, 2, 200)])
        for channel in range(4):
            got = np.array([kernels._interp(x, xs, table[channel], slopes[channel]) for x in values])
            np.testing.assert_array_equal(got, np.interp(values, xs, table[channel]))


def test_the_kernels_start_no_threading_layer():
    """numba's threading layers spin-wait like OpenMP and would fight FFTW's threads (docs/design.md §3)."""
    import numba

    slices = kernel_slices(np.float32, count=2)
    lights = optics.frame_lights(LightingSpec(), np.array([0.0, 0.0, -1.0]))
    for mode, shading in (("composite", None), ("composite", lights), ("iso", None)):
        accumulated(mode, np.float32, True, slices, shading, (0.2, 0.9))
    with pytest.raises(ValueError, match="not initialized"):
        numba.threading_layer()


def test_numpy_composites_until_the_kernels_pay_for_their_start_up(monkeypatch):
    """A process that has not loaded the kernels composites with numpy until it has spent about what
    numba's start-up costs (estimated from sample counts), then with the kernels; True and False force."""
    used = []
    monkeypatch.setattr(modes, "_compiled_kernels", None)
    monkeypatch.setattr(composite_mode, "_composite_table_compiled", lambda *args: used.append("kernels"))

    def numpy_classify(values, path, table):
        used.append("numpy")
        return np.zeros((3,) + values.shape, values.dtype), np.zeros_like(values)

    monkeypatch.setattr(optics, "classify_table", numpy_classify)
    values = np.full((10, 10), 0.5, np.float32)
    per_slice = values.size * modes._NUMPY_SECONDS_PER_SAMPLE["composite"]
    monkeypatch.setattr(modes, "_numpy_seconds", modes._KERNELS_START_UP - 1.5 * per_slice)
    for compiled in (None, None, None, False, True):
        acc = modes.new_accumulator("composite", (10, 10), np.float32, 0.5, TransferFunction(KERNEL_TF), compiled)
        modes.accumulate(acc, values, slice(0, 10), slice(0, 10), 1.0)
    assert used == ["numpy", "numpy", "kernels", "numpy", "kernels"]
