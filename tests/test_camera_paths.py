"""Camera paths: orbits about any axis with an elevation sweep, and keyframes (fdrender.scene.paths), checked
on the camera frames the renderer uses (view.camera_frame, docs/design.md §1) against their geometry."""

import math
from itertools import pairwise

import numpy as np
import pytest

from fdrender.errors import SceneError
from fdrender.renderer import view
from fdrender.scene import CameraSpec, Keyframe, OrbitSpec, Scene, parse_scene

BASE = {"volume": {"phantom": "marschner-lobb", "shape": [8, 8, 8]}, "transfer_function": {"points": [{"value": 0.5}]},
        "output": {"path": "out/f_{frame}.png"}}


def frames_of(scene: Scene, count: int):
    """(forward, right, up) of each of the first `count` frames, as the renderer takes them."""
    return [view.camera_frame(scene.frame_camera(f)) for f in range(count)]


def angle(a, b) -> float:
    return math.degrees(math.atan2(np.linalg.norm(np.cross(a, b)), np.dot(a, b)))


def test_an_orbit_about_z_is_the_azimuth_sweep_it_always_was():
    """About z with no tilt frame f is at azimuth + degrees f / frames, elevation and roll held (the same
    numbers), and the general path (an axis given as a vector) draws the same frames within 1e-12."""
    scene = parse_scene({**BASE, "camera": {"azimuth": 10, "elevation": 25, "roll": 7}, "orbit": {"frames": 12, "degrees": 90}})
    for f in range(12):
        camera = scene.frame_camera(f)
        assert (camera.azimuth, camera.elevation, camera.roll) == (10 + 7.5 * f, 25, 7)
    vector = parse_scene({**BASE, "camera": {"azimuth": 10, "elevation": 25, "roll": 7},
                          "orbit": {"frames": 12, "degrees": 90, "axis": [0, 0, 2]}})
    for plain, general in zip(frames_of(scene, 12), frames_of(vector, 12), strict=True):
        np.testing.assert_allclose(np.array(general), np.array(plain), atol=1e-12)


def test_an_orbit_about_x_goes_over_both_poles_without_flipping():
    """Turning about x from the side (azimuth 90) takes the eye through both poles: the eye moves by the
    same angle every frame on the great circle normal to x, and the image axes move just as smoothly (the
    up vector turns by that angle per frame, never by 180 degrees); the image's right stays along x."""
    frames = 72
    scene = parse_scene({**BASE, "camera": {"azimuth": 90, "elevation": 0}, "orbit": {"frames": frames, "axis": "x"}})
    path = frames_of(scene, frames + 1)
    elevations = [scene.frame_camera(f).elevation for f in range(frames)]
    assert max(elevations) == pytest.approx(90) and min(elevations) == pytest.approx(-90)
    for (f0, r0, u0), (f1, r1, u1) in pairwise(path):
        assert angle(f0, f1) == pytest.approx(5, abs=1e-9)
        assert angle(u0, u1) == pytest.approx(5, abs=1e-9)
        assert angle(r0, r1) <= 1e-6
        assert abs(f1[0]) <= 1e-12
    np.testing.assert_allclose(path[-1], path[0], atol=1e-12)  # a whole turn comes back


@pytest.mark.parametrize("start", [60.0, 85.0])
def test_an_elevation_sweep_through_the_pole_turns_the_picture_smoothly(start):
    """camera.elevation 60 (or 85) swept by 60 degrees passes the pole (90) and comes down on the far side:
    consecutive frames' up vectors stay within the sweep's step plus the azimuth's turn, the eye's elevation
    above the xy plane is the tilt (down again past the pole), and the frame at the pole itself is finite."""
    frames = 30
    scene = parse_scene({**BASE, "camera": {"azimuth": 20, "elevation": start, "roll": 0},
                         "orbit": {"frames": frames, "degrees": 0, "elevation": 60}})
    path = frames_of(scene, frames)
    for f, (forward, _, _) in enumerate(path):
        tilt = start + 60 * f / frames
        assert math.degrees(math.asin(-forward[2])) == pytest.approx(90 - abs(90 - tilt), abs=1e-9)
    for (f0, _, u0), (f1, _, u1) in pairwise(path):
        assert angle(f0, f1) == pytest.approx(2, abs=1e-9)
        assert angle(u0, u1) == pytest.approx(2, abs=1e-9)
    assert all(np.all(np.isfinite(v)) for frame in path for v in frame)


def test_keyframes_slerp_the_eye_and_interpolate_scalars_linearly():
    """Between two keyframes the eye moves on the great circle at a constant angle per frame, the roll left
    between the carried image axes and the next keyframe's is shared out linearly (here: from roll 0 at
    azimuth 0 to roll 40 at azimuth 90, elevation 0: 4 degrees a frame), zoom and target move linearly, and
    the camera holds before the first keyframe and after the last; the path has frames up to its last."""
    scene = parse_scene({**BASE, "camera": {"azimuth": 0, "elevation": 0, "keyframes": [
        {"frame": 5, "zoom": 1, "target": [0, 0, 0]},
        {"frame": 15, "azimuth": 90, "roll": 40, "zoom": 3, "target": [2, -4, 6]}]}})
    assert scene.orbit.frames == 16
    cameras = [scene.frame_camera(f) for f in range(20)]
    assert cameras[0] == cameras[5] and cameras[15] == cameras[19]
    for f in range(5, 16):
        u = (f - 5) / 10
        camera = cameras[f]
        assert camera.azimuth == pytest.approx(90 * u, abs=1e-9) and camera.elevation == pytest.approx(0, abs=1e-9)
        assert camera.roll == pytest.approx(40 * u, abs=1e-9)
        assert camera.zoom == pytest.approx(1 + 2 * u) and camera.target == pytest.approx((2 * u, -4 * u, 6 * u))
        assert camera.keyframes == ()


@pytest.mark.parametrize(("roll", "turn"), [(180, 0.0), (0, 180.0)])
def test_keyframes_over_the_pole_do_not_flip_the_picture(roll, turn):
    """From elevation 60 at azimuth 0 to elevation 60 at azimuth 180 the great circle passes over the pole
    and the eye steps 2 degrees a frame. Carried over the pole, the picture arrives upside down against an
    upright camera at azimuth 180: with roll 180 there the keyframes agree and the up vector turns with the
    eye, 2 degrees a frame; with roll 0 the 180 degrees left are turned 6 degrees a frame about the eye. Either
    way no frame turns the picture by more than that (no jump where the azimuth jumps at the pole), and held
    keys (zoom) stay held."""
    scene = parse_scene({**BASE, "camera": {"zoom": 2, "keyframes": [
        {"frame": 0, "azimuth": 0, "elevation": 60}, {"frame": 30, "azimuth": 180, "elevation": 60, "roll": roll}]}})
    path = frames_of(scene, 31)
    assert max(scene.frame_camera(f).elevation for f in range(31)) == pytest.approx(90)
    turns = [angle(u0, u1) for (_, _, u0), (_, _, u1) in pairwise(path)]
    for (f0, _, _), (f1, _, _) in pairwise(path):
        assert angle(f0, f1) == pytest.approx(2, abs=1e-9)
    if turn == 0:
        assert max(turns) == pytest.approx(2, abs=1e-9) and min(turns) == pytest.approx(2, abs=1e-9)
    else:  # 6 degrees about the eye, composed with the eye's 2: between 6 and hypot(2, 6) every frame
        assert 6 - 1e-9 <= min(turns) and max(turns) <= math.hypot(2, 6) + 1e-9
    assert {scene.frame_camera(f).zoom for f in range(31)} == {2.0}


def test_the_model_holds_keys_a_keyframe_leaves_out():
    """A keyframe's missing keys are the previous keyframe's (the first's: [camera]'s)."""
    from fdrender.scene import paths

    camera = CameraSpec(azimuth=5, zoom=2, keyframes=(Keyframe(frame=0, elevation=10), Keyframe(frame=4, zoom=3)))
    (_, first), (_, second) = paths.keyframe_cameras(camera)
    assert (first.azimuth, first.elevation, first.zoom) == (5, 10, 2)
    assert (second.azimuth, second.elevation, second.zoom) == (5, 10, 3)
    assert paths.frame_camera(camera, OrbitSpec(), 2).zoom == pytest.approx(2.5)


@pytest.mark.parametrize(("extra", "message"), [
    ({"orbit": {"axis": "w"}}, '<scene>: orbit.axis: unknown value (got "w"; expected one of "x", "y", "z")'),
    ({"orbit": {"axis": [0, 0, 0]}}, '<scene>: orbit.axis: zero length (got [0, 0, 0]; expected "x", "y", "z", or [x, y, z], not all zero)'),
    ({"camera": {"keyframes": [{"frame": 4}, {"frame": 4}]}},
     "<scene>: camera.keyframes[1].frame: keyframes must be sorted by frame (got 4; expected a frame > 4, the frame of keyframes[0])"),
    ({"camera": {"keyframes": [{"zoom": 2}]}}, "<scene>: camera.keyframes[0].frame: missing"),
    ({"camera": {"keyframes": [{"frame": 0, "elevation": 100}]}}, "<scene>: camera.keyframes[0].elevation: out of range"),
    ({"camera": {"keyframes": [{"frame": 0}]}, "orbit": {"degrees": 90}},
     "<scene>: orbit.degrees: an orbit's sweep and camera.keyframes both move the camera"),
])
def test_bad_path_keys_are_named(extra, message):
    """Bad axes, unsorted or frameless keyframes, a keyframe key out of range and keyframes with an orbit's
    sweep: each named with its key path."""
    with pytest.raises(SceneError) as raised:
        parse_scene({**BASE, **extra})
    assert any(line.startswith(message) for line in str(raised.value).splitlines()), str(raised.value)
