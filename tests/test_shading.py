"""Shaded composite renders of a Gaussian blob, gradient-weighted opacity, and the iso mode's files ."""

import numpy as np
import pytest
from cli_support import run

from fdrender.io import image, phantoms
from fdrender.renderer import pipeline
from fdrender.run.prepare import prepare
from fdrender.scene import CameraSpec, LightingSpec, LightSpec, RenderSpec, Scene, TFPoint, TransferFunction, VolumeSpec

SHAPE = (32, 32, 32)
CENTRE = (0.6, -0.4, 0.3)
SIGMA = 4.0
COLOR = (0.9, 0.6, 0.3)
# a shell around the value 0.5 (radius 4.7), opaque enough to hide what lies behind it
SHELL = TransferFunction(points=(TFPoint(0.3, COLOR, 0.0), TFPoint(0.5, COLOR, 0.8), TFPoint(0.7, COLOR, 0.0)))
SIZE = (48, 48)
ZOOM = 2.0


@pytest.fixture(scope="module")
def blob():
    volume = phantoms.gaussian_blobs(SHAPE, (1.0, 1.0, 1.0), [(CENTRE, SIGMA, 1.0)])
    scene = Scene(volume=VolumeSpec(shape=SHAPE))
    return prepare(scene, volume)


DEFAULT_LIGHTING = LightingSpec()  # frozen, so one instance can be every call's default


def shaded(prepared, lighting=DEFAULT_LIGHTING, tf=SHELL, shading=True, warp="bspline5", **camera):
    scene = Scene(volume=VolumeSpec(shape=SHAPE), transfer_function=tf, lighting=lighting,
                  render=RenderSpec(sampling_distance=0.25, shading=shading, warp=warp))
    camera = CameraSpec(**{"zoom": ZOOM, "size": SIZE, "target": CENTRE, **camera})
    return pipeline.render_frame(prepared, scene, camera).rgba


def straight(rgba):
    """Colour divided by alpha (the frame is premultiplied), 0 where alpha is 0."""
    alpha = rgba[..., 3:4]
    return np.where(alpha > 0, rgba[..., :3] / np.where(alpha > 0, alpha, 1), 0)


def test_headlight_lights_the_middle_more_than_the_rim(blob):
    """Under the headlight (ambient 0.2, diffuse 0.7) the shell facing the eye is lit at colour × 0.9, the closed
    form for a normal towards the light, and clearly brighter than near its rim, where the surface turns away."""
    rgba = shaded(blob, LightingSpec(ambient=0.2, diffuse=0.7, specular=0.0))
    colour = straight(rgba)[..., 0]
    middle = colour[SIZE[1] // 2, SIZE[0] // 2]
    # the shell's radius is 4.7 voxel units = 9.4 pixels; 8 pixels out the surface is turned away
    rim = colour[SIZE[1] // 2, SIZE[0] // 2 + 8]
    assert rgba[SIZE[1] // 2, SIZE[0] // 2 + 8, 3] > 0.5
    assert middle > rim + 0.15, (middle, rim)
    assert middle == pytest.approx(COLOR[0] * 0.9, rel=0.05)  # ambient + diffuse, facing the eye


def test_ambient_only_is_colour_times_ambient(blob):
    """Exactly, with a warp that cannot overshoot: the quintic spline rings past alpha = 1 next to the
    opaque disc's edge, alpha is clipped to 1 there and colour / alpha comes out 1e-3 high."""
    rgba = shaded(blob, LightingSpec(ambient=0.35, diffuse=0.0, specular=0.0), warp="linear",
                  azimuth=70, elevation=-30)
    alpha = rgba[..., 3]
    assert alpha.max() > 0.99
    expected = np.asarray(COLOR) * 0.35 * alpha[..., None]  # premultiplied
    np.testing.assert_allclose(rgba[..., :3], expected, atol=2e-6)


def test_a_light_from_plus_x_lights_the_plus_x_side(blob):
    """A single light from +x, seen from -y (image right is +x), lights the right side of the blob clearly more than
    the left: light directions are in world axes."""
    # seen from -y, image right is +x
    lighting = LightingSpec(ambient=0.1, diffuse=0.9, specular=0.0, lights=(LightSpec(direction=(1.0, 0.0, 0.0)),))
    colour = straight(shaded(blob, lighting, azimuth=-90, elevation=0))[..., 0]
    row, middle = SIZE[1] // 2, SIZE[0] // 2
    plus_x, minus_x = colour[row, middle + 6], colour[row, middle - 6]
    assert plus_x > minus_x + 0.3, (plus_x, minus_x)


def test_headlight_specular_highlight_is_at_the_centre(blob):
    """With specular only, the headlight's highlight on a sphere lies within half a pixel of the image centre, where
    the normal faces the eye, from an oblique view."""
    rgba = shaded(blob, LightingSpec(ambient=0.0, diffuse=0.0, specular=1.0, shininess=32.0),
                  azimuth=130, elevation=35)
    brightest = np.unravel_index(np.argmax(rgba[..., 0]), rgba.shape[:2])
    assert abs(brightest[0] - (SIZE[1] - 1) / 2) <= 0.5 and abs(brightest[1] - (SIZE[0] - 1) / 2) <= 0.5


def test_gradient_weight_clears_the_flat_inside():
    """A plateau (value 1 inside radius 10, a smooth step 1.5 wide): its inside is flat, so weighting the
    opacity by the gradient magnitude leaves only the shell and the middle ray loses most of its alpha."""
    x, y, z = phantoms.voxel_world_coordinates(SHAPE, (1.0, 1.0, 1.0))
    radius = np.sqrt(x**2 + y**2 + z**2)
    plateau = 0.5 * (1 + np.tanh((10 - radius) / 1.5))
    scene = Scene(volume=VolumeSpec(shape=SHAPE))
    prepared = prepare(scene, plateau)
    flat = TransferFunction(points=(TFPoint(0.0, COLOR, 0.0), TFPoint(0.2, COLOR, 0.05), TFPoint(1.0, COLOR, 0.05)))
    weighted = TransferFunction(points=flat.points, gradient_weight=(0.02, 0.1))
    middle = (SIZE[1] // 2, SIZE[0] // 2)

    def alpha(tf):
        scene = Scene(volume=VolumeSpec(shape=SHAPE), transfer_function=tf, render=RenderSpec(sampling_distance=0.25))
        frame = pipeline.render_frame(prepared, scene, CameraSpec(azimuth=20, elevation=10, size=SIZE))
        return frame.rgba[middle + (3,)]

    without, with_weight = alpha(flat), alpha(weighted)
    assert without > 0.6  # about 20 voxel units of opacity 0.05 (1 - 0.95^20 = 0.64)
    assert with_weight < 0.5 * without, (with_weight, without)


ISO_SCENE = """\
[volume]
path = "blob.npy"

[camera]
azimuth = 30
elevation = 20
zoom = 2
size = [40, 40]

[render]
mode = "iso"
iso_value = 0.5
sampling_distance = 0.25

[output]
path = "out/iso.exr"
"""


@pytest.fixture
def iso_scene(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    np.save(tmp_path / "blob.npy", phantoms.gaussian_blobs((24, 24, 24), (1.0, 1.0, 1.0), [((0, 0, 0), 3.0, 1.0)]))
    (tmp_path / "scene.toml").write_text(ISO_SCENE)
    return tmp_path


def test_iso_exr_carries_depth_and_unit_normals(iso_scene):
    """The iso EXR written through the CLI has Z and unit N.X/N.Y/N.Z channels: depth +inf and colour 0 where the
    sphere is missed, finite where it is hit."""
    result = run("scene.toml")
    assert result.exit_code == 0, result.output + result.stderr
    pixels, channels, _ = image.read_image(iso_scene / "out" / "iso.exr")
    assert channels[:4] == ["R", "G", "B", "A"] and {"Z", "N.X", "N.Y", "N.Z"} <= set(channels)
    get = {name: pixels[..., channels.index(name)] for name in channels}
    miss, hit = get["A"] == 0, get["A"] > 0
    assert miss.sum() > 100 and hit.sum() > 100  # the sphere of radius 3.5 is 14 of 40 pixels wide
    assert np.all(np.isposinf(get["Z"][miss])) and np.all(np.isfinite(get["Z"][hit]))
    assert np.all(get["R"][miss] == 0)
    normal = np.stack([get["N.X"], get["N.Y"], get["N.Z"]], axis=-1)
    np.testing.assert_allclose(np.linalg.norm(normal[hit], axis=-1), 1, atol=1e-5)


def test_iso_png_is_straight_rgba(iso_scene):
    """The iso PNG is straight RGBA: colour 0 where alpha is 0, and the opaque lit white surface bright (above 0.5)."""
    result = run("scene.toml", "-o", "out/iso.png")
    assert result.exit_code == 0, result.output + result.stderr
    pixels, channels, _ = image.read_image(iso_scene / "out" / "iso.png")
    assert channels == ["R", "G", "B", "A"]
    alpha = pixels[..., 3]
    assert np.all(pixels[alpha == 0][:, :3] == 0)
    opaque = alpha == 1
    assert opaque.sum() > 100 and pixels[opaque][:, 0].max() > 0.5  # lit white surface


def test_iso_frames_have_no_alpha_where_no_surface_is_hit(tmp_path):
    """DESIGN §1: an iso pixel with no hit has A = 0 in the frame (its EXR): a background applies to its PNG only,
    and is not warned of as ignored."""
    import warnings

    from fdrender.errors import FdrenderWarning
    from fdrender.run.load import parse_scene

    data = {"volume": {"phantom": "marschner-lobb", "shape": [16, 16, 16]},
            "render": {"mode": "iso", "iso_value": 0.5, "background": [0.0, 0.0, 1.0, 1.0]},
            "camera": {"size": [40, 40]}}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        scene = parse_scene(data)
    assert not any("render.background" in str(w.message) and w.category is FdrenderWarning for w in caught)
    frame = pipeline.render_frame(prepare(scene), scene, scene.frame_camera(0))
    missed = np.isinf(frame.aovs["Z"])
    assert missed.any() and np.all(frame.rgba[missed] == 0)
