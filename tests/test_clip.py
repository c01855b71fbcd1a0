"""Crop boxes and clip planes (docs/design.md §1): each ray's kept segment against closed forms, and a plane
against the crop box that keeps the same half, in every mode."""

import math
from dataclasses import replace

import numpy as np
import pytest

from fdrender.errors import SceneError
from fdrender.io import cache, phantoms
from fdrender.renderer import pipeline, view
from fdrender.run.prepare import prepare
from fdrender.scene import (
    CameraSpec,
    ClipPlane,
    RenderSpec,
    Scene,
    TFPoint,
    TransferFunction,
    VolumeSpec,
    parse_scene,
)
from fdrender.verify import reference

SHAPE = (48, 56, 36)
SPACING = (1.0, 0.8, 1.6)
BLOBS = [((0.0, 0.0, 0.0), 3.4, 1.0), ((5.0, -4.0, 3.0), 3.2, 0.7), ((-4.0, 5.0, -4.0), 3.3, -0.5)]
# both planes and the crop box cut through the blobs, where the data is far from zero
PLANES = (ClipPlane((0.5, 0.0, 0.0), (1.0, 0.3, 0.2)), ClipPlane((0.0, 0.0, -1.0), (0.2, -0.1, -1.0)))
CROP = ((-20.0, -3.0, -30.0), (20.0, 30.0, 2.5))
VIEWS = [CameraSpec(azimuth=30, elevation=20), CameraSpec(azimuth=100, elevation=35, roll=30, zoom=2.0),
         CameraSpec(azimuth=0, elevation=90, zoom=2.0)]


@pytest.fixture(scope="module")
def blobs():
    return phantoms.gaussian_blobs(SHAPE, SPACING, BLOBS)


def kept_interval(origins, forward, crop, planes):
    """The world t interval of each ray P + t f that the box, the crop box and the half-spaces keep."""
    t0, t1 = reference.box_interval(origins, forward, SHAPE, SPACING)
    if crop is not None:
        for axis in range(3):
            ta = (crop[0][axis] - origins[..., axis]) / forward[axis]
            tb = (crop[1][axis] - origins[..., axis]) / forward[axis]
            t0, t1 = np.maximum(t0, np.minimum(ta, tb)), np.minimum(t1, np.maximum(ta, tb))
    for plane in planes:
        normal = np.asarray(plane.normal)
        rate, at_origin = forward @ normal, (origins - np.asarray(plane.point)) @ normal
        if rate > 0:
            t0 = np.maximum(t0, -at_origin / rate)
        else:
            t1 = np.minimum(t1, -at_origin / rate)
    return t0, t1


def intermediate_rays(scene, prepared, camera):
    """(the intermediate image, its rays' world origins) of the slice pass, before the warp."""
    plan = pipeline.plan_view(prepared, scene, camera)
    image = pipeline.intermediate_image(prepared, scene, plan)
    origins = (pipeline.intermediate_origins(plan) - (np.asarray(SHAPE) - 1) / 2) * np.asarray(SPACING)
    return image, origins


def closed_form_xray(origins, forward, crop, planes):
    t0, t1 = kept_interval(origins, forward, crop, planes)
    hit = t0 < t1
    line = reference.GaussianBlobs(tuple(BLOBS)).line_integral(origins, forward, np.where(hit, t0, 0), np.where(hit, t1, 0))
    return np.where(hit, line, 0) / min(SPACING), hit


def test_xray_of_each_clipped_ray_is_a_gaussian_times_a_difference_of_erfs(blobs):
    """Cut by a crop box and two planes through the blobs, every ray of the slice pass integrates its kept
    segment only: a Gaussian times a difference of error functions at the segment's ends. The sample a cut
    falls in stands for the share of its interval that is kept, so each cut costs at most max|df/dt| s^2 / 8
    (the value at the sample, not at the middle of its share): the error is second order in the sampling
    distance s (measured: 3.8e-4 relative RMS at s = 0.5, 1.5e-5 at 0.1; uncut, 2e-7)."""
    # the steepest slope of the blobs along any line, per voxel unit of t
    slope = sum(abs(a) / sigma * math.exp(-0.5) for _, sigma, a in BLOBS) * min(SPACING)
    errors = {}
    for distance in (0.5, 0.1):
        scene = Scene(volume=VolumeSpec(shape=SHAPE, spacing=SPACING, crop=CROP),
                      render=RenderSpec(mode="xray", sampling_distance=distance, clip=PLANES))
        prepared = prepare(scene, blobs)
        camera = VIEWS[0]
        image, origins = intermediate_rays(scene, prepared, camera)
        ref, hit = closed_form_xray(origins, view.camera_frame(camera)[0], CROP, PLANES)
        assert hit.any() and not hit.all()
        error = image[0] - ref
        # four cuts at most on a ray (two planes, the crop's faces), and the sinc's own 1e-5
        assert np.abs(error).max() <= 4 * slope * distance**2 / 8 + 1e-5
        errors[distance] = float(np.sqrt(np.mean(error**2)) / np.sqrt(np.mean(ref**2)))
    assert errors[0.1] <= 2e-5
    assert errors[0.5] / errors[0.1] > 10  # second order: 25


@pytest.mark.parametrize("camera", VIEWS, ids=("oblique", "rolled-zoomed", "pole"))
def test_xray_frame_cut_by_a_plane_matches_the_closed_form(blobs, camera):
    """The whole frame (the warp too) of blobs cut in half by a plane matches the closed form within 1e-4
    relative RMS at s = 0.25, and A is 1 exactly where a ray keeps some path. Seen from the pole the plane is
    steep: the cut blob's image falls off within a voxel, so the frame needs zoom 2 (at zoom 1: 1.9e-3, the warp's
    error on an image sharper than its intermediate samples). (A crop box cutting through data makes a kink in the image along its silhouette, which the warp smooths
    over a few pixels, as it would at the volume's own box: docs/geometry.md.)"""
    planes = PLANES[:1]
    scene = Scene(volume=VolumeSpec(shape=SHAPE, spacing=SPACING),
                  render=RenderSpec(mode="xray", sampling_distance=0.25, clip=planes))
    frame = pipeline.render_frame(prepare(scene, blobs), scene, camera)
    height, width = frame.rgba.shape[:2]
    origins = view.pixel_origins(camera, (width, height), SPACING)
    ref, hit = closed_form_xray(origins, view.camera_frame(camera)[0], None, planes)
    error = float(np.sqrt(np.mean((frame.rgba[..., 0] - ref) ** 2)) / np.sqrt(np.mean(ref**2)))
    assert error <= 1e-4
    assert np.array_equal(frame.rgba[..., 3] == 1, hit)


TF = TransferFunction((TFPoint(-0.5, (0.2, 0.4, 1.0), 0.4), TFPoint(0.0, (1.0, 1.0, 1.0), 0.0),
                       TFPoint(0.3, (1.0, 0.8, 0.3), 0.2), TFPoint(1.0, (1.0, 1.0, 1.0), 0.6)))


@pytest.mark.parametrize("mode", ["composite", "preintegrated", "mip", "xray", "iso"])
def test_a_plane_and_the_crop_box_that_keep_the_same_half_agree(blobs, mode):
    """Two ways to keep x >= 1.3 (world): a clip plane (cut per ray from a table of each ray's span) and a crop
    box (the slices' cells and windows cut to it). They are different code, and render the same frame in every
    mode (and pre-integrated compositing): within 1e-5 of the frame's range (composite, which composites this
    sharp transfer function on the final rays: 3e-5; the crop's windows end at the crop, where the interpolation
    onto each ray goes one-sided, measured 2.1e-5 and 1.7e-5 pre-integrated), and the same coverage."""
    frames = []
    tf = replace(TF, integration="preintegrated") if mode == "preintegrated" else TF
    mode = "composite" if mode == "preintegrated" else mode
    for crop, planes in ((((1.3, -99.0, -99.0), (99.0, 99.0, 99.0)), ()), (None, (ClipPlane((1.3, 0.0, 0.0), (1.0, 0.0, 0.0)),))):
        scene = Scene(volume=VolumeSpec(shape=SHAPE, spacing=SPACING, crop=crop), transfer_function=tf,
                      render=RenderSpec(mode=mode, clip=planes, iso_value=0.4 if mode == "iso" else None))
        frames.append(pipeline.render_frame(prepare(scene, blobs), scene, CameraSpec(azimuth=50, elevation=25, zoom=1.5)))
    by_crop, by_plane = frames
    scale = float(np.abs(by_crop.rgba).max())
    assert np.abs(by_crop.rgba - by_plane.rgba).max() <= (3e-5 if mode == "composite" else 1e-5) * scale
    if mode == "iso":
        assert np.array_equal(np.isinf(by_crop.aovs["Z"]), np.isinf(by_plane.aovs["Z"]))


@pytest.mark.parametrize("mode", ["composite", "xray"])
def test_a_plane_that_keeps_the_whole_box_changes_no_bit(blobs, mode):
    """A half-space holding the whole box cuts nothing: the frame is the unclipped one, bit for bit. (Not mip:
    with a cut, its samples of weight 0 at the box's edge, off their rays, no longer count.)"""
    frames = []
    for planes in ((), (ClipPlane((0.0, 0.0, -500.0), (0.3, 0.2, 1.0)),)):
        scene = Scene(volume=VolumeSpec(shape=SHAPE, spacing=SPACING), transfer_function=TF,
                      render=RenderSpec(mode=mode, clip=planes))
        frames.append(pipeline.render_frame(prepare(scene, blobs), scene, CameraSpec(azimuth=70, elevation=-20)))
    np.testing.assert_array_equal(frames[0].rgba, frames[1].rgba)


def test_iso_draws_the_first_crossing_inside_the_kept_half_without_capping():
    """A sphere (iso of a Gaussian) cut in half by a plane through its centre: where a ray's front hit is cut
    away it enters the kept half inside the sphere and draws the inside of the far half (no cap), else the
    front hit. Depth within 1e-4 voxel units and normals within 0.01 degrees of the analytic sphere's on
    every hit, and no hit where the analytic ray has none."""
    shape, sigma, iso = (40, 36, 44), 4.0, 0.5
    centre = np.array([1.3, -0.7, 0.4])
    radius = sigma * math.sqrt(2 * math.log(1 / iso))
    volume = phantoms.gaussian_blobs(shape, (1.0, 1.0, 1.0), [(tuple(centre), sigma, 1.0)])
    plane = ClipPlane(tuple(centre), (-0.4, 0.5, -0.6))
    scene = Scene(volume=VolumeSpec(shape=shape), render=RenderSpec(mode="iso", iso_value=iso, clip=(plane,)))
    camera = CameraSpec(azimuth=30, elevation=20, zoom=3.0, size=(90, 90), target=tuple(centre))
    frame = pipeline.render_frame(prepare(scene, volume), scene, camera)
    forward, _, _ = view.camera_frame(camera)
    origins = view.pixel_origins(camera, (90, 90), (1.0, 1.0, 1.0))
    to_centre = centre - origins
    closest = to_centre @ forward
    half = np.sqrt(np.clip(radius**2 - (np.sum(to_centre**2, axis=-1) - closest**2), 0, None))
    near, far = closest - half, closest + half
    normal = np.asarray(plane.normal) / np.linalg.norm(plane.normal)
    rate = forward @ normal
    enter = -((origins - centre) @ normal) / rate  # the plane, where each ray enters or leaves the kept half
    keep_after = rate > 0
    kept = (lambda t: t >= enter) if keep_after else (lambda t: t <= enter)
    meets = half > 0
    expected = np.where(meets & kept(near), near, np.where(meets & kept(far), far, np.inf))
    # the rays that graze the sphere's rim or the cut's edge are where a pixel may go either way
    clear = (np.abs(half) > 0.05) & (np.abs(near - enter) > 0.05) & (np.abs(far - enter) > 0.05)
    hit = np.isfinite(frame.aovs["Z"])
    assert np.array_equal(hit[clear], np.isfinite(expected)[clear])
    inside = np.isfinite(expected) & (np.isfinite(expected) & ~kept(near)) & clear
    assert inside.sum() > 100  # the inner surface is drawn
    both = hit & np.isfinite(expected) & clear
    assert np.abs(frame.aovs["Z"][both] - expected[both]).max() <= 1e-4
    points = origins + np.where(np.isfinite(expected), expected, 0)[..., None] * forward
    analytic = (points - centre) / radius
    rendered = np.stack([frame.aovs[f"N.{a}"] for a in "XYZ"], axis=-1).astype(np.float64)
    angle = np.degrees(np.arctan2(np.linalg.norm(np.cross(rendered, analytic), axis=-1), np.sum(rendered * analytic, axis=-1)))
    assert angle[both].max() <= 0.01


BASE = {"volume": {"phantom": "marschner-lobb", "shape": [8, 8, 8]}, "transfer_function": {"points": [{"value": 0.5}]}}


@pytest.mark.parametrize(("section", "table", "message"), [
    ("render", {"clip": [{"point": [0, 0, 0], "normal": [0, 0, 0]}]},
     "<scene>: render.clip[0].normal: zero length (got [0, 0, 0]; expected [x, y, z], not all zero)"),
    ("render", {"clip": [{"point": [0, 0, 0]}]}, "<scene>: render.clip[0].normal: missing"),
    ("volume", {"crop": {"min": [0, -1, -1], "max": [1, 1, -1]}},
     ("<scene>: volume.crop: min >= max along z (got {min = [0, -1, -1], max = [1, 1, -1]}; expected "
      "{min = [x, y, z], max = [x, y, z]} in world units, min < max on every axis)")),
    ("volume", {"crop": {"min": [0, 0, 0]}}, "<scene>: volume.crop: not a table of min and max"),
    ("render", {"clip": [{"normal": [0, 0, 1]}], "method": "standard", "mode": "iso", "iso_value": 0.5},
     '<scene>: render.clip: not with render.method = "standard" in render.mode = "iso"'),
])
def test_bad_crop_and_clip_keys_are_named(section, table, message):
    """A zero normal, a missing normal, an empty crop box, a crop without max, and clip planes classic
    shear-warp's iso cannot cut: each reported with its key path and the rule."""
    data = {**BASE, section: {**BASE.get(section, {}), **table}}
    with pytest.raises(SceneError) as raised:
        parse_scene(data)
    assert any(line.startswith(message) for line in str(raised.value).splitlines()), str(raised.value)


def test_a_crop_box_outside_the_volume_is_refused_naming_the_file(blobs, tmp_path):
    """A crop box that misses the volume's box (known once the volume is) is a SceneError naming the scene
    file, volume.crop, the axis and the volume's extent there."""
    scene = Scene(source=tmp_path / "s.toml", render=RenderSpec(mode="xray"),
                  volume=VolumeSpec(shape=SHAPE, spacing=SPACING, crop=((-5.0, -5.0, 40.0), (5.0, 5.0, 50.0))))
    with pytest.raises(SceneError) as raised:
        pipeline.render_frame(prepare(scene, blobs), scene, CameraSpec())
    assert str(raised.value) == (f"{tmp_path / 's.toml'}: volume.crop: outside the volume along z (got min = 40, "
                                 "max = 50; expected a box that overlaps the volume's, -28.8 .. 28.8 along z in world units)")


def test_crop_and_clip_leave_the_spectrum_cache_key_alone():
    """A crop box and clip planes are per frame: they never change the spectrum, so not its cache key."""
    plain = Scene(volume=VolumeSpec(phantom="marschner-lobb", shape=(8, 8, 8)))
    cut = Scene(volume=VolumeSpec(phantom="marschner-lobb", shape=(8, 8, 8), crop=((-1.0,) * 3, (1.0,) * 3)),
                render=RenderSpec(clip=(ClipPlane(),)))
    assert cache.key_of(cache.key_material(plain)) == cache.key_of(cache.key_material(cut))
