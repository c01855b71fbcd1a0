"""fdrender.verify.reference: analytic fields and their renders, checked in closed form and against the pipeline.

The renders are checked in closed form, against fine numerical integrals, and against the pipeline where the
pipeline must be exact (band-limited periodic data) or where it cannot be (ρ_ml, with the errors measured)."""

import math

import numpy as np
import pytest

from fdrender.io import phantoms
from fdrender.renderer import final_rays, pipeline, view
from fdrender.run.prepare import prepare
from fdrender.scene import CameraSpec, RenderSpec, Scene, TFPoint, TransferFunction, VolumeSpec
from fdrender.verify import reference

# Odd sizes: an odd-length DFT has no Nyquist bin, so every cosine below it is resampled exactly. The
# spacing is anisotropic so the world <-> index conversions are exercised.
SHAPE, SPACING = (21, 25, 19), (1.0, 0.9, 1.1)
TERMS = (((2, -3, 1), 0.3, 0.3), ((0, 1, 4), 0.2, -1.0), ((5, 0, -2), 0.1, 2.0), ((-3, 6, 7), 0.08, 0.5))
COSINES = reference.CosineSum(SHAPE, SPACING, TERMS, offset=0.6)
# Values of COSINES lie in [-0.08, 1.28]; opacities stay low so no ray becomes opaque (the pipeline stops
# compositing a region once every ray in it is, at transmittance 2^-24).
TF = TransferFunction(points=(TFPoint(0.0, (0.1, 0.3, 1.0), 0.0), TFPoint(0.6, (1.0, 0.5, 0.1), 0.08),
                              TFPoint(1.5, (1.0, 1.0, 0.5), 0.2)))
OBLIQUE = [dict(azimuth=30, elevation=20), dict(azimuth=100, elevation=-35, roll=30, zoom=1.7)]
BLOBS = (((1.0, -0.5, 0.3), 3.0, 1.0), ((3.0, 2.0, -2.0), 2.5, -0.4))


def relative_rms(image, ref):
    return float(np.sqrt(np.mean((image - ref) ** 2)) / np.sqrt(np.mean(ref**2)))


def cosine_scene(mode, sampling_distance=0.5, **render):
    return Scene(volume=VolumeSpec(shape=SHAPE, spacing=SPACING, boundary="periodic"),
                 render=RenderSpec(mode=mode, sampling_distance=sampling_distance, precision="float64", **render),
                 transfer_function=TF)


@pytest.fixture(scope="module")
def cosine_volume():
    return COSINES.sample()


def test_fields_gradients_match_central_differences():
    """Each analytic field's gradient (Gaussian blobs, the cosine sum, rho_ml and its mirrored extension, beyond the
    folds too) agrees with central differences of its own values to 1e-8 relative, so the normals the references use
    are right."""
    rng = np.random.default_rng(7)
    points = rng.uniform(-11, 11, size=(200, 3))
    points[:5] = [[21.0, 3.0, -20.4], [-20.7, 20.2, 0.0], [0.0, 0.0, 20.3], [5.0, -21.0, 1.0], [0, 0, 0]]  # past the folds
    step = 1e-5
    fields = [reference.GaussianBlobs(BLOBS), COSINES, reference.MarschnerLobb(), reference.MarschnerLobb(mirrored=True)]
    for field in fields:
        numeric = np.stack([(field.value(points + step * e) - field.value(points - step * e)) / (2 * step)
                            for e in np.eye(3)], axis=-1)
        gradient = field.gradient(points)
        assert np.abs(gradient).max() > 0.05
        np.testing.assert_allclose(gradient, numeric, atol=1e-8 * np.abs(gradient).max() + 1e-9)


def test_sampled_fields_are_the_volumes_the_renderer_is_given():
    """A field's sample() is reference.sample on its lattice, rho_ml's is phantoms.marschner_lobb exactly, and
    sampling the same box twice as finely keeps the field the same in world space."""
    np.testing.assert_allclose(COSINES.sample(), reference.sample(COSINES, SHAPE, SPACING), rtol=0, atol=1e-14)
    ml = reference.MarschnerLobb()
    np.testing.assert_allclose(ml.sample(), phantoms.marschner_lobb(), rtol=0, atol=0)
    # world voxel centre (i - 20) maps to the phantom lattice -1 + 2i/40
    np.testing.assert_allclose(reference.sample(ml, (41, 41, 41), (1.0, 1.0, 1.0)), phantoms.marschner_lobb(), atol=1e-14)
    # the same box sampled twice as finely (81^3, spacing 0.5): the field is the same in world space
    fine = reference.MarschnerLobb((81, 81, 81), (0.5, 0.5, 0.5))
    p = np.array([[3.0, -7.5, 11.25]])
    assert fine.value(p) == pytest.approx(ml.value(p), abs=1e-15)


def test_cosine_sums_refuse_frequencies_at_or_above_nyquist():
    """A cosine term at or above the grid's Nyquist frequency, which the samples would alias, and a non-integer
    frequency, which is not periodic on the box, are refused; one just below is accepted."""
    with pytest.raises(ValueError, match="Nyquist"):
        reference.CosineSum((8, 9, 9), (1, 1, 1), (((4, 0, 0), 1.0, 0.0),))  # 2|k| = n: aliased
    reference.CosineSum((8, 9, 9), (1, 1, 1), (((3, 4, -4), 1.0, 0.0),))  # 2|k| < n: accepted
    with pytest.raises(ValueError, match="integers"):
        reference.CosineSum((8, 9, 9), (1, 1, 1), (((1.5, 0, 0), 1.0, 0.0),))


@pytest.mark.parametrize("camera_view", OBLIQUE, ids=["az30", "az100-roll30-zoom1.7"])
def test_xray_closed_forms_equal_a_fine_numerical_integral(camera_view):
    """Gaussians (erf) and cosines (sinc) in closed form against Gauss-Legendre on steps of 1/8 voxel:
    measured below 1e-15 relative. The Gaussian x-ray is reference.gaussian_xray's, pixel for pixel."""
    camera = CameraSpec(size=(40, 36), **camera_view)
    blobs = reference.GaussianBlobs(BLOBS)
    for field in (blobs, COSINES):
        scene = cosine_scene("xray")
        exact = reference.render(field, scene, camera).rgba
        numeric = reference.render(field, scene, camera, closed_form=False, fine_distance=1 / 8).rgba
        assert np.abs(exact[..., 0]).max() > 5
        np.testing.assert_allclose(exact, numeric, rtol=0, atol=1e-12 * np.abs(exact).max())
    frame = reference.render(blobs, cosine_scene("xray"), camera)
    np.testing.assert_array_equal(frame.rgba[..., 0], reference.gaussian_xray(camera, (40, 36), SHAPE, SPACING, BLOBS))
    origins = view.world_to_index(view.pixel_origins(camera, (40, 36), SPACING), SHAPE, SPACING)
    direction = view.factorize(camera, SPACING).direction
    np.testing.assert_array_equal(frame.rgba[..., 3], view.box_coverage(origins, direction, SHAPE))


def test_mip_of_a_gaussian_is_its_peak_along_each_ray():
    """A single Gaussian's maximum along a ray is a exp(-d^2 / 2 sigma^2) where the closest point is inside
    the box: the converged MIP (fine samples, then golden-section search) reaches it to 1e-12."""
    centre, sigma, amplitude = BLOBS[0]
    camera = CameraSpec(azimuth=30, elevation=20, size=(30, 30), zoom=2.0)
    frame = reference.render(reference.GaussianBlobs((BLOBS[0],)), cosine_scene("mip"), camera)
    forward = view.camera_frame(camera)[0]
    origins = view.pixel_origins(camera, (30, 30), SPACING)
    to_centre = np.asarray(centre) - origins
    d2 = np.sum(to_centre**2, axis=-1) - (to_centre @ forward) ** 2  # every closest point is inside here
    np.testing.assert_allclose(frame.rgba[..., 0], amplitude * np.exp(-d2 / (2 * sigma**2)), rtol=1e-12)


def test_converged_composite_converges_as_the_step_squared():
    """On a smooth field and transfer function the opacity-corrected midpoint rule's error falls 4x per
    halving of the step (measured 3.98x and 4.00x): unshaded, 'converged' is within 3e-7 of its limit at
    1/32. Shading puts a kink wherever a normal turns edge-on (it is turned towards the eye), and the
    error then falls irregularly: measured 7.6e-5, 4.2e-5 and 1.3e-5 between successive halvings."""
    smooth = TransferFunction(points=(TFPoint(-0.5, (0.1, 0.3, 1.0), 0.05), TFPoint(1.0, (1.0, 0.5, 0.1), 0.6)))
    camera = CameraSpec(azimuth=30, elevation=20, size=(12, 12), zoom=0.5)
    field = reference.GaussianBlobs(BLOBS)
    for shading in (False, True):
        scene = Scene(volume=VolumeSpec(shape=SHAPE, spacing=SPACING), transfer_function=smooth,
                      render=RenderSpec(mode="composite", sampling_distance=0.5, shading=shading))
        renders = [reference.render(field, scene, camera, fine_distance=step).rgba
                   for step in (1 / 8, 1 / 16, 1 / 32, 1 / 64)]
        steps = [np.abs(a - b).max() for a, b in zip(renders[:-1], renders[1:], strict=True)]
        assert renders[-1][..., 3].max() > 0.5
        if not shading:
            assert 3.5 < steps[0] / steps[1] < 4.5 and 3.5 < steps[1] / steps[2] < 4.5
            assert steps[2] * 4 / 3 < 5e-7  # what remains at 1/32, by the same ratio: measured 3.0e-7
        else:
            assert steps[2] < 2e-5 and steps[2] < steps[0] / 3


@pytest.fixture
def warp_path(monkeypatch):
    """Composite into the intermediate image and warp it, whatever the transfer function (final_rays.SHARP = inf):
    the tests of the intermediate image and of the warp."""
    monkeypatch.setattr(final_rays, "SHARP", math.inf)


def intermediate_rays(plan, shape, spacing):
    """World origins of the rays of the pipeline's intermediate image (on the plane k = k_ref)."""
    return (pipeline.intermediate_origins(plan) - (np.array(shape) - 1) / 2) * np.array(spacing)


@pytest.mark.parametrize("mode, render", [("xray", {}), ("mip", {}), ("composite", {}), ("composite", {"shading": True})],
                         ids=["xray", "mip", "composite", "shaded"])
@pytest.mark.parametrize("sampling_distance", [1.0, 0.37])
@pytest.mark.parametrize("camera_view", OBLIQUE, ids=["az30", "az100-roll30-zoom1.7"])
def test_pipeline_resamples_a_band_limited_field_exactly(cosine_volume, mode, render, sampling_distance, camera_view,
                                                        warp_path):
    """fourier, boundary 'periodic', float64: the intermediate image (before the warp) is the same-quadrature
    reference on its own rays. Measured: 9e-16 relative RMS, 3e-14 at most (xray, whose values reach 40),
    at oblique views and fractional sampling distances. Rays that graze a face (a chord below 1e-6) are
    left out: whether a ray lying in the face is inside is a tie the two settle differently. composite
    classifies through the frame's table, whose opacity is within 1e-7 of the exact rule the reference
    applies (optics.classification_table): measured 2.7e-8 relative RMS, 4.1e-8 of the largest value at most."""
    scene = cosine_scene(mode, sampling_distance, **render)
    prepared = prepare(scene, cosine_volume)
    plan = pipeline.plan_view(prepared, scene, CameraSpec(**camera_view))
    rendered = pipeline.intermediate_image(prepared, scene, plan)
    rays = intermediate_rays(plan, SHAPE, SPACING)
    channels, _ = reference.trace(COSINES, scene, rays, plan.forward, quadrature="slices")
    near, far = reference.box_interval(rays, plan.forward, SHAPE, SPACING)
    inside = far - near > 1e-6
    assert inside.sum() > 300
    rms, most = (1e-7, 1e-7) if mode == "composite" else (1e-12, 1e-10)
    assert relative_rms(rendered[:, inside], channels[:, inside]) < rms
    assert np.abs(rendered[:, inside] - channels[:, inside]).max() < most * np.abs(channels).max()


def test_pipeline_frame_at_an_identity_warp_is_the_reference_to_float32(monkeypatch):
    """Axis-aligned at zoom 1, isotropic, with FFT-friendly axes (no zoom) and pixels on voxel centres
    inside the box, every pixel is an intermediate sample and the warp is the identity: the float32 frame
    is the same-quadrature reference rounded (measured 6e-8, one float32 step). The x-ray also equals the
    closed form: along an axis every ray crosses whole periods, on which equispaced samples integrate a
    cosine below Nyquist exactly. The composite frame is held to the warp (final_rays.SHARP = inf): the rule,
    which does not look for identity warps, would zoom its slices to final_rays.MIN_RATE and interpolate them onto
    the rays."""
    monkeypatch.setattr(final_rays, "SHARP", math.inf)
    shape, spacing = (21, 25, 27), (1.0, 1.0, 1.0)
    field = reference.CosineSum(shape, spacing, TERMS, offset=0.6)
    camera = CameraSpec(azimuth=0, elevation=0, size=(21, 23))  # along -x: columns walk y, rows z
    for mode in ("xray", "composite"):
        scene = Scene(volume=VolumeSpec(shape=shape, spacing=spacing, boundary="periodic"), transfer_function=TF,
                      render=RenderSpec(mode=mode, sampling_distance=1.0, precision="float64", shading=mode == "composite"))
        frame = pipeline.render_frame(prepare(scene, field.sample()), scene, camera).rgba
        same = reference.render(field, scene, camera, quadrature="slices").rgba
        assert same[..., 3].min() > 0.3
        np.testing.assert_allclose(frame, same, rtol=2e-7, atol=2e-7 * np.abs(same).max())
        if mode == "xray":
            np.testing.assert_allclose(frame, reference.render(field, scene, camera).rgba, rtol=2e-7, atol=2e-7 * 13)


def test_standard_samples_each_voxel_slice_once_whatever_the_sampling_distance():
    """Classic shear-warp ('standard') ignores the scene's sampling distance (0.3 here) and samples each voxel
    slice; the same-quadrature reference follows it. At the identity warp the bilinear interpolation is
    exact, and the unshaded composite frame is the reference to 2.3e-8 relative RMS (float32); the
    reference with fourier's samples 0.3 apart differs by 1.9e-3."""
    shape, spacing = (21, 25, 27), (1.0, 1.0, 1.0)
    field = reference.CosineSum(shape, spacing, TERMS, offset=0.6)
    camera = CameraSpec(azimuth=0, elevation=0, size=(21, 23))
    volume = VolumeSpec(shape=shape, spacing=spacing, boundary="periodic")
    scenes = {method: Scene(volume=volume, transfer_function=TF, render=RenderSpec(
        method=method, mode="composite", sampling_distance=0.3, precision="float64")) for method in ("standard", "fourier")}
    frame = pipeline.render_frame(prepare(scenes["standard"], field.sample()), scenes["standard"], camera).rgba
    same = reference.render(field, scenes["standard"], camera, quadrature="slices").rgba
    finer = reference.render(field, scenes["fourier"], camera, quadrature="slices").rgba
    assert relative_rms(frame, same) < 1e-7
    assert relative_rms(frame, finer) > 1e-3


def away_from_box_edges(camera, size, shape, spacing, pixels):
    """(H, W) True where a pixel lies more than `pixels` from every projected edge of the box: there the
    image of a field that does not vanish at the faces is smooth (its edges are steps or kinks, which no
    interpolating warp reproduces)."""
    _, right, up = view.camera_frame(camera)
    width, height = size
    half = np.array(shape) * np.array(spacing) / 2
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    scale = camera.zoom / view.voxel_unit(spacing)
    image = np.stack([(corners - camera.target) @ right * scale + (width - 1) / 2,
                      (height - 1) / 2 - (corners - camera.target) @ up * scale], axis=1)
    cols, rows = np.meshgrid(np.arange(width), np.arange(height))
    pixel = np.stack([cols, rows], axis=-1).astype(float)
    nearest = np.full((height, width), np.inf)
    for a in range(8):
        for b in range(a + 1, 8):
            if np.sum(corners[a] != corners[b]) != 1:
                continue  # not an edge
            edge = image[b] - image[a]
            u = np.clip((pixel - image[a]) @ edge / max(edge @ edge, 1e-300), 0, 1)
            nearest = np.minimum(nearest, np.linalg.norm(pixel - image[a] - u[..., None] * edge, axis=-1))
    return nearest > pixels


def test_pipeline_frame_with_a_warp_is_bounded_by_the_warp(warp_path):
    """At an oblique view the intermediate image is exact (above) and the frame differs from the
    same-quadrature reference by the warp alone. A shaded composite image is not band-limited (the
    transfer function's kinks, the specular power 32), so the quintic warp costs more than on an x-ray:
    measured away from the projected box edges, 1.10e-2 relative RMS at warp_oversampling 1 and 4.6e-3 at
    2 (unshaded 1.7e-3 and 4.9e-4). On the edges themselves (steps and kinks) no interpolating warp can do
    better."""
    size = (56, 56)
    camera = CameraSpec(azimuth=30, elevation=20, size=size, zoom=2.0)
    inside = reference.render(COSINES, cosine_scene("xray"), camera).rgba[..., 3] > 0
    smooth = away_from_box_edges(camera, size, SHAPE, SPACING, 4) & inside
    assert smooth.sum() > 1000
    errors = {}
    for shading in (False, True):
        for oversampling in (1.0, 2.0):
            scene = cosine_scene("composite", 0.5, shading=shading, warp_oversampling=oversampling)
            frame = pipeline.render_frame(prepare(scene, COSINES.sample()), scene, camera).rgba
            same = reference.render(COSINES, scene, camera, quadrature="slices").rgba
            errors[shading, oversampling] = relative_rms(frame[smooth], same[smooth])
    measured = {(False, 1.0): 1.7e-3, (False, 2.0): 4.9e-4, (True, 1.0): 1.10e-2, (True, 2.0): 4.6e-3}
    for key, value in measured.items():
        assert errors[key] < 1.3 * value, (key, errors[key])
    assert errors[True, 2.0] < 0.5 * errors[True, 1.0] and errors[False, 2.0] < 0.5 * errors[False, 1.0]


# --- Marschner-Lobb: not band-limited at 41^3, so the pipeline's error is measured, not zero ----------------

ML_TF = TransferFunction(points=(TFPoint(0.0, (0.1, 0.3, 1.0), 0.0), TFPoint(0.45, (0.2, 0.6, 1.0), 0.0),
                                 TFPoint(0.55, (1.0, 0.6, 0.2), 0.6), TFPoint(1.0, (1.0, 1.0, 0.8), 0.8)))
ML = reference.MarschnerLobb(mirrored=True)  # boundary 'mirror' extends the samples to this field


@pytest.fixture(scope="module")
def ml_volume():
    return ML.sample()


def test_ml_shaded_composite_error_against_the_analytic_field(ml_volume):
    """Mirror boundary, sampling distance 0.5, headlight, against the converged reference (itself within
    1.7e-3 of its value at half the step). Measured relative RMS: fourier 0.122 (0.130 against the
    same-quadrature reference; alpha alone 0.079), cubic 0.109, linear 0.142. rho_ml is not band-limited at
    41^3 and sinc's ringing on it costs more than the cubic B-spline's smoothing: on this data fourier is
    not the most accurate, unlike on the band-limited fields above."""
    camera = CameraSpec(azimuth=30, elevation=25, size=(36, 36), zoom=0.8)
    measured = {"fourier": 0.122, "cubic": 0.109, "linear": 0.142}
    for method, expected in measured.items():
        scene = Scene(volume=VolumeSpec(shape=(41, 41, 41), boundary="mirror"),
                      render=RenderSpec(method=method, mode="composite", sampling_distance=0.5, shading=True),
                      transfer_function=ML_TF)
        frame = pipeline.render_frame(prepare(scene, ml_volume), scene, camera).rgba
        if method == "fourier":
            converged = reference.render(ML, scene, camera, fine_distance=1 / 16).rgba
            same = reference.render(ML, scene, camera, quadrature="slices").rgba
            assert converged[..., 3].max() > 0.99
            assert relative_rms(frame, same) < 0.130 * 1.2
            assert relative_rms(frame[..., 3], converged[..., 3]) < 0.079 * 1.2
        error = relative_rms(frame, converged)
        assert 0.8 * expected < error < 1.2 * expected, (method, error)


def test_reference_iso_hits_lie_on_the_analytic_surface():
    """The converged iso reference's hits: |rho(hit) - iso| below 1e-12, N = -grad rho / |grad rho| there, and
    on a Gaussian the sphere's depth within 1e-12 of the closed form."""
    scene = Scene(volume=VolumeSpec(shape=(41, 41, 41), boundary="mirror"),
                  render=RenderSpec(mode="iso", iso_value=0.5, sampling_distance=0.25))
    camera = CameraSpec(azimuth=30, elevation=25, size=(40, 40))
    frame = reference.render(ML, scene, camera)
    hit = frame.rgba[..., 3] == 1
    assert hit.sum() > 500
    points = view.pixel_origins(camera, (40, 40), (1.0, 1.0, 1.0)) + np.where(hit, frame.aovs["Z"], 0)[..., None] \
        * view.camera_frame(camera)[0]
    assert np.abs(ML.value(points[hit]) - 0.5).max() < 1e-12
    gradient = ML.gradient(points[hit])
    normal = np.stack([frame.aovs[name] for name in ("N.X", "N.Y", "N.Z")], axis=-1)[hit]
    np.testing.assert_allclose(normal, -gradient / np.linalg.norm(gradient, axis=-1, keepdims=True), atol=1e-12)
    assert np.all(np.isinf(frame.aovs["Z"][~hit])) and np.all(frame.rgba[~hit] == 0)

    centre, sigma = np.array([1.3, -0.7, 0.4]), 4.0
    radius = sigma * np.sqrt(2 * np.log(2))
    sphere = Scene(volume=VolumeSpec(shape=(40, 36, 44)), render=scene.render)
    camera = CameraSpec(azimuth=30, elevation=20, zoom=3, size=(30, 30), target=tuple(centre))
    frame = reference.render(reference.GaussianBlobs(((tuple(centre), sigma, 1.0),)), sphere, camera)
    origins = view.pixel_origins(camera, (30, 30), (1.0, 1.0, 1.0))
    to_centre = centre - origins
    closest = to_centre @ view.camera_frame(camera)[0]
    d2 = np.sum(to_centre**2, axis=-1) - closest**2
    inside = d2 < radius**2
    np.testing.assert_array_equal(frame.rgba[..., 3] == 1, inside)
    depth = closest - np.sqrt(np.clip(radius**2 - d2, 0, None))
    assert np.abs(frame.aovs["Z"] - depth)[inside].max() < 1e-12


def test_ml_iso_depth_and_normals_against_the_pipeline(ml_volume):
    """From the top the pipeline's first hits against the analytic surface's (same-quadrature brackets; the
    converged reference gives the same numbers here): measured median depth error 0.167 voxel units, 7.2 %
    of the pixels more than a voxel unit off (a thin crest of a ring found by one and missed by the other),
    and where the depths agree a mean normal error of 10.6 degrees. tests/test_marschner_lobb.py measures the same normals at the pipeline's own hits (13.6
    degrees at zoom 4): both are the sampling error of rho_ml at 41^3, not the renderer's."""
    scene = Scene(volume=VolumeSpec(shape=(41, 41, 41), boundary="mirror"),
                  render=RenderSpec(mode="iso", iso_value=0.5, sampling_distance=0.25))
    camera = CameraSpec(azimuth=0, elevation=90, zoom=1.5, size=(60, 60))
    frame = pipeline.render_frame(prepare(scene, ml_volume), scene, camera)
    ref = reference.render(ML, scene, camera, quadrature="slices")
    both = (frame.rgba[..., 3] >= 1) & (ref.rgba[..., 3] >= 1)
    assert both.sum() > 3000
    depth = np.abs(frame.aovs["Z"] - ref.aovs["Z"])[both]
    rendered = np.stack([frame.aovs[name] for name in ("N.X", "N.Y", "N.Z")], axis=-1)[both]
    analytic = np.stack([ref.aovs[name] for name in ("N.X", "N.Y", "N.Z")], axis=-1)[both]
    angle = np.degrees(np.arccos(np.clip(np.sum(rendered * analytic, axis=-1), -1, 1)))
    same_surface = depth < 1.0
    assert np.median(depth) < 0.167 * 1.25
    assert 1 - same_surface.mean() < 0.072 * 1.25
    assert angle[same_surface].mean() < 10.6 * 1.25


def test_rays_quadrature_is_the_ray_casters_sampling():
    """fdrender.verify.raycast samples t = m sampling_distance; the 'rays' reference samples the same t on the exact
    field, so their MIPs differ by the ray caster's tricubic error alone. Measured relative RMS at sampling
    distance 0.5: 7.2e-5 against 'rays', 8.6e-4 against 'slices' and 9.2e-4 against 'converged' (a
    maximum of samples depends on where the samples are)."""
    from fdrender.verify import raycast

    shape, spacing = (32, 32, 28), (1.0, 0.9, 1.15)
    field = reference.GaussianBlobs((((0.0, 0.0, 0.0), 3.45, 1.0), ((2.0, 0.5, -2.0), 3.45, 0.6)))
    scene = Scene(volume=VolumeSpec(shape=shape, spacing=spacing),
                  render=RenderSpec(mode="mip", sampling_distance=0.5, precision="float64"))
    camera = CameraSpec(azimuth=30, elevation=20, size=(40, 40))
    cast = raycast.raycast(field.sample(shape, spacing), scene, camera).rgba[..., 0]
    errors = {q: relative_rms(cast, reference.render(field, scene, camera, quadrature=q).rgba[..., 0])
              for q in reference.QUADRATURES}
    assert errors["rays"] < 1.3 * 7.2e-5
    assert errors["slices"] > 5 * errors["rays"] and errors["converged"] > 5 * errors["rays"]
