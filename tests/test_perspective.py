"""Perspective projection (docs/design.md §1): the scene keys, and frames against closed forms along each pixel's ray."""

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from fdrender.errors import SceneError
from fdrender.io import phantoms
from fdrender.renderer import perspective, pipeline, view
from fdrender.run.prepare import prepare
from fdrender.scene import CameraSpec, ClipPlane, RenderSpec, Scene, TFPoint, TransferFunction, VolumeSpec
from fdrender.scene.parse import parse_camera, parse_scene
from fdrender.verify import reference
from test_xray import BLOBS, SHAPE, SPACING, VIEWS, relative_rms

# tests/test_xray.py's volume and views: a non-cubic volume, anisotropic spacing, blobs band-limited to ~1e-9
# inside the box, and oblique views, a principal-axis tie, both poles, a roll and two zooms.
RADIUS = 0.5 * math.sqrt(sum((n * s) ** 2 for n, s in zip(SHAPE, SPACING)))  # the box's half diagonal
STRONG = 1.5 * RADIUS  # the eye 1.5 radii from the target: every ray diverges from its neighbours markedly
# the azimuth where the principal axis switches from x to y at elevation 0: |cos φ| / sx = |sin φ| / sy
SWITCH = math.degrees(math.atan2(SPACING[1], SPACING[0]))


def perspective_camera(distance=STRONG, **view_keys):
    return CameraSpec(**{"zoom": 1.0, **view_keys}, projection="perspective", distance=distance)


@pytest.fixture(scope="module")
def prepared():
    volume = phantoms.gaussian_blobs(SHAPE, SPACING, BLOBS)
    scene = Scene(volume=VolumeSpec(shape=SHAPE, spacing=SPACING),
                  render=RenderSpec(mode="xray", sampling_distance=0.25))
    return scene, prepare(scene, volume)


def xray_error(prep, scene, camera):
    frame = pipeline.render_frame(prep, scene, camera)
    height, width = frame.rgba.shape[:2]
    ref = reference.gaussian_xray(camera, (width, height), SHAPE, SPACING, BLOBS)
    return frame, ref, relative_rms(frame.rgba[..., 0], ref)


@pytest.mark.parametrize("view_keys", VIEWS, ids=lambda v: "-".join(f"{k}{v[k]}" for k in v))
def test_perspective_xray_of_gaussians_matches_closed_form(prepared, view_keys):
    """With the eye 1.5 radii from the target (a strong perspective: the frame differs from the orthographic one
    by ~6 %), the x-ray of Gaussian blobs matches the closed-form line integral along each pixel's own ray from
    the eye within 1e-5 relative RMS, in views that stress the factorization (a tie, both poles, roll, zoom)."""
    scene, prep = prepared
    camera = perspective_camera(**view_keys)
    frame, ref, error = xray_error(prep, scene, camera)
    assert ref.max() > 5
    assert error <= 1e-5
    orthographic = reference.gaussian_xray(dataclasses.replace(camera, projection="orthographic"),
                                           frame.rgba.shape[1::-1], SHAPE, SPACING, BLOBS)
    assert relative_rms(orthographic, ref) > 0.02  # the perspective is strong: a wrong projection would fail
    np.testing.assert_array_equal(frame.rgba[..., 0], frame.rgba[..., 2])


def test_a_far_eye_converges_to_the_orthographic_frame(prepared):
    """At the target's depth perspective and orthographic pixels coincide, so an eye 10^5 radii away renders the
    orthographic frame within 2e-6 relative RMS (both exact to ~3e-7): the two conventions share their pixels."""
    scene, prep = prepared
    camera = perspective_camera(distance=1e5 * RADIUS, azimuth=30, elevation=20)
    far = pipeline.render_frame(prep, scene, camera)
    orthographic = pipeline.render_frame(prep, scene, dataclasses.replace(camera, projection="orthographic"))
    assert relative_rms(far.rgba[..., 0], orthographic.rgba[..., 0]) <= 2e-6


def test_no_popping_at_the_principal_axis_switch(prepared):
    """0.1 degrees either side of the azimuth where the principal axis switches (x to y), the two frames each
    match their closed form within 1e-5 and differ from each other by what the closed forms differ by, within
    1e-5 of the frame: the switch changes the factorization, not the picture."""
    scene, prep = prepared
    (f0, r0, e0), (f1, r1, e1) = (xray_error(prep, scene, perspective_camera(azimuth=a, elevation=0))
                                  for a in (SWITCH - 0.1, SWITCH + 0.1))
    axes = [perspective.plan_view(prep, scene, perspective_camera(azimuth=a, elevation=0)).k
            for a in (SWITCH - 0.1, SWITCH + 0.1)]
    assert axes == [0, 1]
    assert max(e0, e1) <= 1e-5
    change = (f1.rgba[..., 0] - f0.rgba[..., 0]) - (r1 - r0)
    assert float(np.sqrt(np.mean(change**2)) / np.sqrt(np.mean(r0**2))) <= 1e-5


@pytest.mark.parametrize("view_keys", [dict(azimuth=0, elevation=0), dict(azimuth=90, elevation=0),
                                       dict(azimuth=0, elevation=90)], ids=["x", "y", "z"])
def test_eye_close_to_a_face_stays_finite_and_exact(prepared, view_keys):
    """Along each axis with the eye one voxel unit outside the face (rays up to ~80 degrees apart), the frame is
    finite and matches the closed form within 1e-5 relative RMS."""
    scene, prep = prepared
    forward = view.camera_frame(CameraSpec(**view_keys))[0]
    face = float(np.abs(forward) @ (np.array(SHAPE) * np.array(SPACING) / 2))
    frame, ref, error = xray_error(prep, scene, perspective_camera(distance=face + min(SPACING), **view_keys))
    assert np.isfinite(frame.rgba).all()
    assert error <= 1e-5


def test_off_centre_target_explicit_size_and_crop(prepared):
    """An off-centre target and an explicit size match the closed form within 1e-5; cut by a crop box through the
    blobs, within 1e-4 (as orthographic cut frames: the warp rings at the cut), and a clip plane that keeps the
    same half renders the same frame within 1e-5 of its peak."""
    scene, prep = prepared
    camera = perspective_camera(azimuth=60, elevation=15, zoom=2.0, size=(60, 50), target=(5.0, -4.0, 3.0))
    frame, ref, error = xray_error(prep, scene, camera)
    assert frame.rgba.shape == (50, 60, 4)
    assert error <= 1e-5
    crop = ((-30.0, -30.0, -30.0), (30.0, 30.0, 0.0))  # keeps z <= 0
    cropped = dataclasses.replace(scene, volume=dataclasses.replace(scene.volume, crop=crop))
    frame = pipeline.render_frame(prep, cropped, camera)
    eye, directions = perspective.pixel_rays(camera, (60, 50), SPACING)
    half = np.array(SHAPE) * np.array(SPACING) / 2
    box = view.Region(low=tuple(np.maximum(-half, crop[0])), high=tuple(np.minimum(half, crop[1])))
    t0, t1 = perspective.ray_spans(eye, directions, box)
    hit = t0 < t1
    ref = np.where(hit, reference.GaussianBlobs(tuple(BLOBS)).line_integral(
        np.broadcast_to(eye, directions.shape), directions, np.where(hit, t0, 0), np.where(hit, t1, 0)), 0) / 0.8
    assert relative_rms(frame.rgba[..., 0], ref) <= 1e-4
    plane = ClipPlane(point=(0.0, 0.0, 0.0), normal=(0.0, 0.0, -1.0))
    clipped = dataclasses.replace(scene, render=dataclasses.replace(scene.render, clip=(plane,)))
    by_plane = pipeline.render_frame(prep, clipped, camera)
    assert np.abs(by_plane.rgba - frame.rgba).max() <= 1e-5 * np.abs(ref).max()


def test_mip_of_one_blob_is_its_peak_along_each_ray():
    """The maximum of one Gaussian along a ray through the box is a exp(-d^2 / 2 sigma^2), d the ray's distance
    from the centre: the perspective mip matches it within 1e-3 (samples 0.1 voxel units apart miss the peak by
    at most (0.05 / sigma)^2 / 2 relative)."""
    shape, blob = (40, 40, 40), ((2.0, -3.0, 1.0), 3.0, 1.0)
    scene = Scene(volume=VolumeSpec(shape=shape), render=RenderSpec(mode="mip", sampling_distance=0.1))
    prep = prepare(scene, phantoms.gaussian_blobs(shape, (1.0, 1.0, 1.0), [blob]))
    camera = perspective_camera(distance=1.5 * 20 * math.sqrt(3), azimuth=20, elevation=25, size=(80, 80), zoom=1.5)
    frame = pipeline.render_frame(prep, scene, camera)
    eye, directions = perspective.pixel_rays(camera, (80, 80), (1.0, 1.0, 1.0))
    to_centre = np.asarray(blob[0]) - eye
    d2 = to_centre @ to_centre - (directions @ to_centre) ** 2
    peak = np.exp(-d2 / (2 * blob[1] ** 2))
    assert np.abs(frame.rgba[..., 0] - peak).max() <= 1e-3
    orthographic = pipeline.render_frame(prep, scene, dataclasses.replace(camera, projection="orthographic"))
    assert np.abs(orthographic.rgba[..., 0] - peak).max() > 0.02  # a wrong projection would fail


CONSTANT = """
[volume]
shape = [40, 32, 36]
phantom = "marschner-lobb"
boundary = "periodic"
[render]
mode = "composite"
sampling_distance = 0.5
[[transfer_function.points]]
value = 0.0
color = [1, 1, 1]
opacity = 0.02
[[transfer_function.points]]
value = 2.0
color = [1, 1, 1]
opacity = 0.02
"""


def test_composite_opacity_integrates_each_rays_own_path():
    """A constant volume (periodic: its interpolant is exactly constant) of opacity 0.02 per voxel unit has, on
    each ray, alpha = 1 - 0.98^L with L the ray's exact path in the box: each sample weighs its own ray's path.
    With the eye half a voxel from the x face (rays ~75 degrees apart) every pixel matches within 1e-5; in an
    oblique view half the pixels within 2e-5 (the warp rings only at the box's silhouette and edges)."""
    scene = parse_scene(tomllib.loads(CONSTANT))
    shape = scene.volume.shape
    prep = prepare(scene, np.ones(shape[::-1], dtype=np.float32))
    half = np.array(shape) / 2
    for camera, quantile, bound in ((perspective_camera(distance=20.5, azimuth=0, elevation=0), 100, 1e-5),
                                    (perspective_camera(azimuth=30, elevation=20, distance=1.5 * np.linalg.norm(half)),
                                     50, 2e-5)):
        frame = pipeline.render_frame(prep, scene, camera)
        eye, directions = perspective.pixel_rays(camera, frame.rgba.shape[1::-1], (1.0, 1.0, 1.0))
        t0, t1 = perspective.ray_spans(eye, directions, view.Region(low=tuple(-half), high=tuple(half)))
        path = np.clip(t1 - t0, 0, None)
        error = np.abs(frame.rgba[..., 3] - (1 - 0.98**path))
        assert np.percentile(error[path > 0], quantile) <= bound


def test_scene_keys_and_their_messages():
    """camera.projection and camera.distance parse; perspective needs a distance > 0; an orthographic camera
    warns that it ignores one; each message names the key, what was given and the rule."""
    camera = parse_camera({"projection": "perspective", "distance": 80.0})
    assert (camera.projection, camera.distance) == ("perspective", 80.0)
    assert parse_camera({}).projection == "orthographic" and parse_camera({}).distance is None
    cases = [({"projection": "perspective"}, 'x.toml: camera.distance: missing, required when camera.projection = '
                                             '"perspective" (expected a number > 0, the world distance from the eye '
                                             'to camera.target)'),
             ({"projection": "perspective", "distance": 0}, "x.toml: camera.distance: out of range (got 0; "
                                                             "expected a number > 0)"),
             ({"projection": "fisheye", "distance": 3}, 'x.toml: camera.projection: unknown value (got "fisheye"; '
                                                         'expected one of "orthographic", "perspective")')]
    for table, message in cases:
        with pytest.raises(SceneError) as err:
            parse_camera(table, "x.toml")
        assert str(err.value) == message
    with pytest.warns(UserWarning, match="camera.distance: ignored with camera.projection"):
        parse_camera({"distance": 3.0}, "x.toml")
    table = {"volume": {"phantom": "marschner-lobb", "shape": [8, 8, 8]}, "render": {"mode": "xray", "method": "standard"},
             "camera": {"projection": "perspective", "distance": 30}}
    with pytest.raises(SceneError) as err:
        parse_scene(table, Path("x.toml"))
    assert str(err.value) == ('x.toml: camera.projection: "perspective" needs a method that resamples its slices (got '
                              '"perspective"; expected render.method = "fourier" or a spatial filter, or '
                              'camera.projection = "orthographic")')


def test_eye_inside_the_box_and_unsupported_combinations_are_refused(prepared):
    """An eye inside the volume's box is refused naming camera.distance with the distance that would do; classic
    shear-warp ("standard", one sample per voxel slice), which perspective does not render, is refused naming
    camera.projection, never rendered orthographic."""
    scene, prep = prepared
    scene = dataclasses.replace(scene, source="x.toml")
    with pytest.raises(SceneError, match=r"^x.toml: camera.distance: puts the eye inside the volume's box \(got 20; "
                                         r"expected more than 24 world units"):
        pipeline.render_frame(prep, scene, perspective_camera(distance=20, azimuth=0, elevation=0))
    for render, what in ((RenderSpec(mode="iso", iso_value=0.5, method="standard"), 'render.method = "standard"'),
                         (RenderSpec(mode="xray", method="standard"), 'render.method = "standard"')):
        with pytest.raises(SceneError, match=f"^x.toml: camera.projection: .*got {what}"):
            pipeline.render_frame(prep, dataclasses.replace(scene, render=render), perspective_camera())


@pytest.mark.parametrize("spacing, angles", [((1.0, 1.0, 1.0), (30, 20)), ((0.9, 1.0, 1.3), (300, 10))],
                         ids=["cubic-30x20", "anisotropic-300x10"])
def test_perspective_iso_hits_and_normals_are_exact(spacing, angles):
    """Under a strong perspective (eye 1.5 radii away) each pixel's hit E + Z d, solved on its own ray, lies on
    the analytic surface of tests/test_iso_exact.py's blobs within 1e-5 voxel on average, its normal within
    0.001 degrees (measured: 6-7e-7 voxel, mostly Z's float32 rounding at 70 world units from the eye, and
    2e-5 degrees, as orthographic views), and a dense march of every fourth pixel's ray finds a crossing exactly
    where the frame has a hit."""
    import test_iso_exact as exact  # noqa: PLC0415 - its blobs and field

    shape = exact.shape_for(spacing)
    scene = Scene(volume=VolumeSpec(shape=shape, spacing=spacing), render=RenderSpec(mode="iso", iso_value=exact.ISO))
    camera = perspective_camera(distance=0.75 * float(np.linalg.norm(exact.EXTENT)), azimuth=angles[0],
                                elevation=angles[1], zoom=2.5, size=exact.SIZE)
    frame = pipeline.render_frame(prepare(scene, phantoms.gaussian_blobs(shape, spacing, exact.BLOBS)), scene, camera)
    hit = frame.rgba[..., 3] > 0
    eye, directions = perspective.pixel_rays(camera, exact.SIZE, spacing)
    value, gradient = exact.field(eye + np.where(hit, frame.aovs["Z"], 0)[..., None] * directions)
    normal = np.stack([frame.aovs[n] for n in ("N.X", "N.Y", "N.Z")], axis=-1)
    assert hit.sum() > 800
    assert exact.angle_between(normal, -gradient)[hit].mean() <= 0.001
    assert ((np.abs(value - exact.ISO) / np.linalg.norm(gradient, axis=-1))[hit] / min(spacing)).mean() <= 1e-5
    assert set(np.unique(frame.rgba[..., 3])) <= {0.0, 1.0} and np.all(np.isinf(frame.aovs["Z"][~hit]))
    half = np.array(shape) * np.array(spacing) / 2
    t0, t1 = perspective.ray_spans(eye, directions, view.Region(low=tuple(-half), high=tuple(half)))
    for q, c in zip(*np.nonzero(t0[::4, ::4] < t1[::4, ::4]), strict=True):
        q, c = 4 * q, 4 * c
        march = exact.field(eye + np.linspace(t0[q, c], t1[q, c], 4000)[:, None] * directions[q, c])[0]
        assert bool((march > exact.ISO).any()) == bool(hit[q, c])


def test_spatial_methods_and_the_ray_caster_have_perspective_too(prepared):
    """The tricubic ray caster (verify/raycast.py) and the spatial methods render perspective frames whose error
    against the closed form is their orthographic one within 10 % (measured: raycast and cubic 1.92e-4 against
    1.93e-4, linear 1.71e-2 against 1.73e-2): the projection adds no error of its own, so the accuracy chart and the
    stability suite compare methods under perspective as they do orthographic."""
    from fdrender.verify import raycast  # noqa: PLC0415

    scene, _ = prepared
    volume = phantoms.gaussian_blobs(SHAPE, SPACING, BLOBS)
    camera = perspective_camera(azimuth=30, elevation=20)
    flat = dataclasses.replace(camera, projection="orthographic")
    size = view.default_size(SHAPE, SPACING, 1.0)
    ref, ref_flat = (reference.gaussian_xray(c, size, SHAPE, SPACING, BLOBS) for c in (camera, flat))
    errors = {"raycast": [relative_rms(raycast.raycast(volume, scene, c).rgba[..., 0], r)
                          for c, r in ((camera, ref), (flat, ref_flat))]}
    for method in ("cubic", "linear"):
        other = dataclasses.replace(scene, render=dataclasses.replace(scene.render, method=method))
        prep = prepare(other, volume)
        errors[method] = [relative_rms(pipeline.render_frame(prep, other, c).rgba[..., 0], r)
                          for c, r in ((camera, ref), (flat, ref_flat))]
    for name, (in_perspective, orthographic) in errors.items():
        assert in_perspective <= 1.1 * orthographic, (name, errors)
    assert errors["raycast"][0] < 3e-4 and errors["cubic"][0] < 3e-4


def test_shaded_composite_of_a_far_eye_is_the_orthographic_frame(prepared):
    """Shading takes the gradient's three streams (d/di, d/dj on each slice's own grid, d/dk from the resampling
    along k): with the eye 10^5 radii away the shaded composite is the orthographic frame within 1e-3 of full
    scale (measured 4e-4; three intermediate samples a pixel, as the two projections' intermediate grids differ
    and a sharp transfer function's composite is the warp's largest error: 4e-2 at one), so each stream lands on
    its own world axis; a strong perspective's frame differs from it (> 1e-2)."""
    scene, _ = prepared
    tf = TransferFunction(points=(TFPoint(0.0, (0.2, 0.4, 1.0), 0.0), TFPoint(0.3, (1.0, 0.6, 0.2), 0.05),
                                  TFPoint(1.0, (1.0, 1.0, 0.8), 0.3)))
    shaded = dataclasses.replace(scene, render=RenderSpec(mode="composite", shading=True, sampling_distance=0.5,
                                                          warp_oversampling=3.0), transfer_function=tf)
    prep = prepare(shaded, phantoms.gaussian_blobs(SHAPE, SPACING, BLOBS))
    camera = perspective_camera(distance=1e5 * RADIUS, azimuth=100, elevation=35, roll=30, size=(64, 64))
    far = pipeline.render_frame(prep, shaded, camera).rgba
    flat = pipeline.render_frame(prep, shaded, dataclasses.replace(camera, projection="orthographic")).rgba
    near = pipeline.render_frame(prep, shaded, dataclasses.replace(camera, distance=STRONG)).rgba
    assert np.abs(far - flat).max() <= 1e-3 * flat.max()
    assert np.abs(near - flat).max() > 1e-2
