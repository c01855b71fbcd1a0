"""Classic shear-warp (render.method = "standard") against closed forms and the other methods.

It samples the voxel slices, bilinear in the slices and in the warp, with opacity corrected for the view's
step length |v'|."""

import math

import numpy as np
import pytest

from fdrender.io import phantoms
from fdrender.renderer import pipeline, view
from fdrender.run.prepare import prepare
from fdrender.scene import CameraSpec, RenderSpec, Scene, TFPoint, TransferFunction, VolumeSpec
from fdrender.verify import reference

TF = TransferFunction(points=(TFPoint(0.0, (0.2, 0.4, 1.0), 0.0), TFPoint(0.5, (1.0, 0.6, 0.2), 0.3),
                              TFPoint(1.0, (1.0, 1.0, 1.0), 0.8)))


def standard_scene(shape, mode="xray", spacing=(1.0, 1.0, 1.0), boundary="zero", tf=TF, **render):
    return Scene(volume=VolumeSpec(shape=shape, spacing=spacing, boundary=boundary), transfer_function=tf,
                 render=RenderSpec(method="standard", mode=mode, **render))


def render(scene, volume, camera):
    return pipeline.render_frame(prepare(scene, volume), scene, camera)


def relative_rms(image, ref):
    return float(np.sqrt(np.mean((image - ref) ** 2)) / np.sqrt(np.mean(ref**2)))


@pytest.mark.parametrize("angles", [(30, 20), (100, -40), (0, 90)])  # k = x, y and z
def test_one_sample_per_voxel_slice_and_per_voxel_in_the_slices(angles):
    """The plan samples the slices at whole k, |v'| apart along the ray, on the voxel grid in i and j,
    whatever the scene's sampling distance and warp oversampling say."""
    shape = (12, 10, 14)
    volume = phantoms.gaussian_blobs(shape, (1.0, 0.8, 1.6), [((0.0, 0.0, 0.0), 3.0, 1.0)])
    camera = CameraSpec(azimuth=angles[0], elevation=angles[1], zoom=3)
    plans = []
    for options in ({}, {"sampling_distance": 0.3, "warp_oversampling": 2.0}):
        scene = standard_scene(shape, spacing=(1.0, 0.8, 1.6), **options)
        plans.append(pipeline.plan_view(prepare(scene, volume), scene, camera))
    plan = plans[0]
    n_k = shape[plan.fact.k]
    order = np.arange(n_k) if plan.fact.front_to_back > 0 else np.arange(n_k)[::-1]
    np.testing.assert_array_equal(plan.positions, order)  # whole voxels, exactly
    assert plan.dk == 1 and plan.sampling_distance == plan.fact.step_length
    for grid in plan.grids:
        assert grid.m == grid.padded and grid.delta == 1
    for other in plans[1:]:
        np.testing.assert_array_equal(other.positions, plan.positions)
        assert other.sampling_distance == plan.sampling_distance and other.grids == plan.grids


def test_the_scene_warp_and_sampling_distance_do_not_change_the_frame():
    """Classic shear-warp ignores the scene's warp filter, sampling distance and warp oversampling: frames with them
    changed are bit-identical to the plain one."""
    shape = (12, 10, 14)
    volume = phantoms.gaussian_blobs(shape, (1, 1, 1), [((1.0, 0.0, -1.0), 2.5, 1.0)])
    camera = CameraSpec(azimuth=30, elevation=20, zoom=2)
    plain = render(standard_scene(shape, "composite"), volume, camera).rgba
    assert plain[..., 3].max() > 0.5
    for options in ({"warp": "bspline5", "sampling_distance": 0.25}, {"warp": "catmull-rom", "warp_oversampling": 3.0}):
        np.testing.assert_array_equal(render(standard_scene(shape, "composite", **options), volume, camera).rgba, plain)


@pytest.mark.parametrize("angles", [(0, 0), (90, 0), (0, 90), (180, 0)])  # k = x, y, z, and x back to front
@pytest.mark.parametrize("mode", ["xray", "mip"])
def test_axis_aligned_at_zoom_1_is_the_plain_sum_of_the_voxel_slices(angles, mode):
    """Rays through voxel centres along an axis: no interpolation anywhere, so the x-ray is the sum of the
    voxels on the ray times |v'| = 1 (the maximum, for mip), exactly (float64, then the frame's float32)."""
    shape = (7, 10, 9)  # the image sizes below share their parity, so pixels sit on voxel centres
    volume = np.random.default_rng(7).random(shape[::-1])
    camera = CameraSpec(azimuth=angles[0], elevation=angles[1], zoom=1)
    fact = view.factorize(camera, (1, 1, 1))
    size = tuple(shape[axis] + 4 for axis in _screen_axes(camera))  # (W, H): the parity of the voxel counts
    camera = CameraSpec(azimuth=angles[0], elevation=angles[1], zoom=1, size=size)
    frame = render(standard_scene(shape, mode, precision="float64"), volume, camera).rgba[..., 0]
    index = view.world_to_index(view.pixel_origins(camera, size, (1, 1, 1)), shape, (1, 1, 1))
    others = [a for a in (2, 1, 0) if a != fact.k]  # the (x, y, z) axes left in `along`, in array order
    np.testing.assert_array_equal(index[..., others], np.round(index[..., others]))  # through voxel centres
    along = (np.sum if mode == "xray" else np.max)(volume, axis=2 - fact.k)  # a[z, y, x]: array axis 2 - k
    want = np.zeros(frame.shape)
    lookup = [np.round(index[..., a]).astype(int) for a in others]
    inside = np.all([(c >= 0) & (c < shape[a]) for c, a in zip(lookup, others, strict=True)], axis=0)
    want[inside] = along[tuple(c[inside] for c in lookup)]
    assert inside.sum() == math.prod(shape) // shape[fact.k]  # every ray through the volume is in the image
    np.testing.assert_allclose(frame, want, rtol=2.0**-24, atol=0)  # the float32 frame's rounding, nothing more


def _screen_axes(camera):
    """The (x, y, z) index axes along the image's columns and rows of an axis-aligned view."""
    _, right, up = view.camera_frame(camera)
    return int(np.argmax(np.abs(right))), int(np.argmax(np.abs(up)))


SHAPE, SPACING = (48, 56, 36), (1.0, 0.8, 1.6)
BLOBS = [((0.0, 0.0, 0.0), 3.4, 1.0), ((5.0, -4.0, 3.0), 3.2, 0.7), ((-4.0, 5.0, -4.0), 3.3, -0.5)]


def test_xray_of_gaussians_is_worse_than_every_interpolating_filter():
    """Against the closed form (test_xray's blobs and anisotropic spacing): bilinear in the slices at voxel
    resolution and bilinear again in the warp, standard is further off than 'linear' at sampling distance
    1 (which interpolates once, at image resolution, and warps with the quintic): twice as far in oblique
    views. Only the approximating B-spline, which blurs every view alike, is worse."""
    volume = phantoms.gaussian_blobs(SHAPE, SPACING, BLOBS)
    settings = ((30, 1.0), (30, 2.0), (0, 1.0), (40, 1.0))  # (azimuth, zoom)
    errors = {}
    for azimuth, zoom in settings:
        camera = CameraSpec(azimuth=azimuth, elevation=20 if azimuth == 30 else 0, zoom=zoom)
        for method, sd in (("standard", 1.0), ("linear", 1.0), ("bspline", 1.0), ("catmull-rom", 1.0),
                           ("fourier", 0.5)):
            scene = Scene(volume=VolumeSpec(shape=SHAPE, spacing=SPACING),
                          render=RenderSpec(mode="xray", method=method, sampling_distance=sd))
            frame = render(scene, volume, camera)
            ref = reference.gaussian_xray(camera, frame.rgba.shape[1::-1], SHAPE, SPACING, BLOBS)
            errors[method, azimuth, zoom] = relative_rms(frame.rgba[..., 0], ref)
    # measured per setting: standard 3.23e-2, 3.24e-2, 1.86e-2, 2.10e-2; linear 1.75e-2, 1.73e-2,
    # 1.58e-2, 1.62e-2; bspline 3.38e-2, 3.38e-2, 3.52e-2, 3.58e-2; catmull-rom 1.3e-3 to 1.8e-3;
    # fourier ~3e-7
    for setting in settings:
        error = {method: errors[(method,) + setting] for method in ("standard", "linear", "bspline", "catmull-rom",
                                                                     "fourier")}
        assert 1e-2 < error["standard"] < 5e-2, (setting, error)
        assert error["bspline"] > error["standard"] > 1.1 * error["linear"] > 5 * error["catmull-rom"], (setting, error)
        assert error["catmull-rom"] > 1000 * error["fourier"], (setting, error)
    assert errors["standard", 30, 1.0] > 1.7 * errors["linear", 30, 1.0]  # oblique: two bilinear passes


BLOB_SHAPE, BLOB_SIGMA, ISO = (20, 20, 20), 3.0, 0.5
BLOB = [((0.0, 0.0, 0.0), BLOB_SIGMA, 1.0)]
BLOB_RADIUS = BLOB_SIGMA * np.sqrt(2 * np.log(1 / ISO))  # 3.53 voxels: where exp(-r^2 / 2 sigma^2) = iso


@pytest.mark.parametrize("angles", [(20, 10), (100, -40), (0, 90)])  # k = x, y and z
def test_every_mode_against_the_analytic_gaussian_sphere(angles):
    """test_spatial's Gaussian blob at zoom 3, every mode against its analytic answer (composite against
    fourier); the tolerances are about twice the worst measured over the three views. Beside 'linear'
    (test_spatial: Z 0.078, N 11.5, mip 0.039, xray 0.013, composite 0.012) standard's central
    differences give better normals where the warp is smooth, but the surface is warped from voxel-sized
    samples: its silhouette blurs over a voxel, and near it warp_surface takes the nearest sample."""
    camera = CameraSpec(azimuth=angles[0], elevation=angles[1], zoom=3.0, size=(32, 32))
    volume = phantoms.gaussian_blobs(BLOB_SHAPE, (1, 1, 1), BLOB)
    frames = {}
    for mode in ("iso", "mip", "xray", "composite"):
        scene = standard_scene(BLOB_SHAPE, mode, iso_value=ISO)
        frames[mode] = render(scene, volume, camera)
    forward, _, _ = view.camera_frame(camera)
    origins = view.pixel_origins(camera, (32, 32), (1.0, 1.0, 1.0))
    t_closest = -origins @ forward  # the blob is at the origin
    d2 = np.sum(origins**2, axis=-1) - t_closest**2
    r = np.sqrt(d2) / BLOB_RADIUS
    iso = frames["iso"]
    # measured: full coverage to r = 0.71, none beyond 1.34 (a voxel is 0.28)
    assert np.all(iso.rgba[..., 3][r < 0.6] == 1) and np.all(iso.rgba[..., 3][r > 1.5] == 0)
    t = t_closest - np.sqrt(np.clip(BLOB_RADIUS**2 - d2, 0, None))
    normal = (origins + t[..., None] * forward) / BLOB_RADIUS
    inner = r < 0.5
    rendered = np.stack([iso.aovs[name] for name in ("N.X", "N.Y", "N.Z")], axis=-1)
    angle = np.degrees(np.arccos(np.clip(np.sum(rendered * normal, axis=-1), -1, 1)))[inner]
    assert np.abs(iso.aovs["Z"] - t)[inner].max() < 0.7  # measured 0.34, 0.11, 0.078
    assert angle.max() < 20  # measured 9.3, 1.9, 0.76 degrees
    mip = frames["mip"].rgba[..., 0]
    assert np.abs(mip - np.exp(-d2 / (2 * BLOB_SIGMA**2))).max() < 0.09  # measured 0.043
    ref = reference.gaussian_xray(camera, (32, 32), BLOB_SHAPE, (1, 1, 1), BLOB)
    assert relative_rms(frames["xray"].rgba[..., 0], ref) < 0.05  # measured 0.023, 0.020, 0.013
    sinc_scene = Scene(volume=VolumeSpec(shape=BLOB_SHAPE), transfer_function=TF, render=RenderSpec(sampling_distance=0.25))
    sinc = render(sinc_scene, volume, camera).rgba
    assert np.abs(frames["composite"].rgba - sinc).max() < 0.06  # measured 0.029, 0.030, 0.029


def constant_scene(alpha, mode, shape):
    tf = TransferFunction(points=(TFPoint(0.0, (1.0, 0.5, 0.25), alpha), TFPoint(1.0, (1.0, 0.5, 0.25), alpha)))
    return standard_scene(shape, mode, boundary="periodic", tf=tf), np.full(shape[::-1], 0.5, dtype=np.float32)


@pytest.mark.parametrize("angles", [(0, 0), (40, 0), (30, 20), (100, -60), (0, 90)])
def test_constant_volume_integrates_the_exact_path_for_every_step_length(angles):
    """|v'| runs from 1 (axis-aligned) to 1.31 (azimuth 40) and beyond: each slice's sample stands for
    |v'| voxel units (cut to the box), so on the intermediate image the x-ray of 1 is the path length in
    the box, and the composite's alpha is 1 - (1 - alpha_tf)^length (optics.corrected_opacity),
    for every ray, whichever face it leaves by."""
    shape, alpha = (20, 24, 16), 0.05
    camera = CameraSpec(azimuth=angles[0], elevation=angles[1])
    images = {}
    for mode in ("xray", "composite"):
        scene, volume = constant_scene(alpha, mode, shape)
        volume[...] = 1.0
        prepared = prepare(scene, volume)
        plan = pipeline.plan_view(prepared, scene, camera)
        images[mode] = pipeline.intermediate_image(prepared, scene, plan)
    fact = plan.fact
    assert fact.step_length == pytest.approx(1 / np.abs(view.camera_frame(camera)[0]).max())  # 1 / |f_k|
    grid_i, grid_j = plan.grids
    origins = pipeline.intermediate_origins(plan)
    t_near, t_far = reference.box_interval(origins - (np.array(shape) - 1) / 2, np.array(fact.direction),
                                            shape, (1.0, 1.0, 1.0))
    length = np.clip(t_far - t_near, 0, None)  # index space, unit spacing: voxel units
    untied = np.ones(length.shape, dtype=bool)  # rays lying in a face are a tie rounding settles either way
    for axis in range(3):
        if fact.direction[axis] == 0:
            for face in (-0.5, shape[axis] - 0.5):
                untied &= np.abs(origins[..., axis] - face) > 1e-9
    assert length.max() >= min(shape)  # rays crossing the whole box
    np.testing.assert_allclose(images["xray"][0][untied], length[untied], atol=2e-5, rtol=2e-6)
    want_alpha = 1 - (1 - alpha) ** length
    np.testing.assert_allclose(images["composite"][3][untied], want_alpha[untied], atol=2e-6, rtol=1e-5)
    np.testing.assert_allclose(images["composite"][1][untied], 0.5 * want_alpha[untied], atol=2e-6, rtol=1e-5)


@pytest.mark.parametrize("azimuth", [0, 40])
def test_constant_slab_transmittance(azimuth):
    """The central pixel of the final frame: (1 - alpha)^(n_k |v'|) of the background is left."""
    shape, alpha = (40, 44, 36), 0.05
    scene, volume = constant_scene(alpha, "composite", shape)
    camera = CameraSpec(azimuth=azimuth, elevation=0, size=(9, 9))
    fact = view.factorize(camera, (1.0, 1.0, 1.0))
    transmittance = (1 - alpha) ** (shape[fact.k] * fact.step_length)
    centre = render(scene, volume, camera).rgba[4, 4]
    assert centre[3] == pytest.approx(1 - transmittance, rel=1e-5)
    np.testing.assert_allclose(centre[:3], np.array([1.0, 0.5, 0.25]) * (1 - transmittance), rtol=1e-5)


def test_gradients_are_central_differences():
    """v = x'^2 / 2 + 0.3 y' + 0.2 z' (voxel units about the centre), seen along -x at zoom 1 through voxel
    centres: the values along a ray are samples of a quadratic (the Hermite root is exact) and central
    differences give its gradient (x', 0.3, 0.2) exactly; forward differences (the linear filter's
    derivative at the samples) would put x' + 1/2, 8 degrees off at the hit."""
    shape, iso = (24, 11, 13), 18.0
    x, y, z = np.meshgrid(*(np.arange(n) - (n - 1) / 2 for n in shape), indexing="ij")
    volume = np.ascontiguousarray((x**2 / 2 + 0.3 * y + 0.2 * z).transpose(2, 1, 0))
    camera = CameraSpec(azimuth=0, elevation=0, zoom=1, size=(11, 13))
    frame = render(standard_scene(shape, "iso", iso_value=iso, precision="float64"), volume, camera)
    origins = view.pixel_origins(camera, (11, 13), (1, 1, 1))
    py, pz = origins[..., 1], origins[..., 2]
    x_hit = np.sqrt(2 * (iso - 0.3 * py - 0.2 * pz))  # the first crossing from the eye at +x
    inner = (np.abs(py) < 4) & (np.abs(pz) < 5)  # in-slice differences off the zero-padded faces
    assert np.all(frame.rgba[..., 3][inner] == 1)
    np.testing.assert_allclose(frame.aovs["Z"][inner], (origins[..., 0] - x_hit)[inner], atol=1e-9)
    gradient = np.stack([x_hit, np.full_like(x_hit, 0.3), np.full_like(x_hit, 0.2)], axis=-1)
    normal = -gradient / np.linalg.norm(gradient, axis=-1, keepdims=True)
    rendered = np.stack([frame.aovs[name] for name in ("N.X", "N.Y", "N.Z")], axis=-1)
    np.testing.assert_allclose(rendered[inner], normal[inner], atol=1e-6)  # float32 AOVs


RENDERS = {"composite": {}, "xray": {}, "mip": {}, "iso": {"iso_value": 0.5},
           "shaded": {"mode": "composite", "shading": True},
           "weighted": {"mode": "composite", "shading": True, "tf": TransferFunction(points=TF.points,
                                                                                     gradient_weight=(0.0, 0.2))}}


@pytest.mark.parametrize("shape", [(7, 11, 13), (17, 5, 3), (1, 16, 16), (2, 2, 2)])
@pytest.mark.parametrize("name", list(RENDERS))
def test_every_mode_renders_finite_frames_on_odd_shapes(shape, name):
    """Classic shear-warp renders finite frames with no NaN AOV on odd, flat and 2-voxel shapes in every mode, and
    draws something (except iso on volumes too thin for a crossing)."""
    volume = phantoms.gaussian_blobs(shape, (1, 1, 1), [((0.5, -0.5, 0.0), 1.5, 1.0)])
    options = {"mode": name, **RENDERS[name]}
    scene = standard_scene(shape, **options)
    for camera in (CameraSpec(azimuth=0, elevation=90), CameraSpec(azimuth=33, elevation=-47, roll=12, zoom=3)):
        frame = render(scene, volume, camera)
        assert np.isfinite(frame.rgba).all()
        # iso: a crossing needs two samples on a ray, one each side of the value, and a ray crossing a
        # volume one or two voxels thick may have no such pair (the 'linear' method misses it too)
        assert frame.rgba[..., 3].max() > 0 or (name == "iso" and min(shape) <= 2)
        for aov in frame.aovs.values():
            assert not np.isnan(aov).any()


@pytest.mark.parametrize("name", ["iso", "shaded"])
def test_images_do_not_depend_on_the_slab(name):
    """One slice per pass over the volume, or all at once: the same frame, bit for bit (gradient streams too)."""
    shape = (12, 10, 14)
    volume = phantoms.gaussian_blobs(shape, (1, 1, 1), [((1.0, 0.0, -1.0), 2.5, 1.0)])
    scene = standard_scene(shape, **{"mode": name, **RENDERS[name]})
    camera = CameraSpec(azimuth=30, elevation=20, zoom=2)
    whole = prepare(scene, volume)
    fixed, per_slice = pipeline.slab_costs(whole, scene, pipeline.plan_view(whole, scene, camera))
    one = prepare(scene, volume, memory_limit=fixed + per_slice)
    seen = []
    sliced = pipeline.render_frame(one, scene, camera, progress=lambda done, total: seen.append(done))
    assert seen[0] == 1  # one slice per pass
    frame = pipeline.render_frame(whole, scene, camera)
    assert frame.rgba[..., 3].max() > 0.5
    np.testing.assert_array_equal(sliced.rgba, frame.rgba)
    for aov in frame.aovs:
        np.testing.assert_array_equal(sliced.aovs[aov], frame.aovs[aov])
