"""Camera paths: the camera of each frame of an orbit (about any axis, with an elevation sweep) or of keyframes.

Plain math, no numpy (a scene is data). A camera's orientation is its frame (e, r', u') of docs/design.md §1:
e from the target towards the eye, r' and u' the image's right and up. A path moves that frame smoothly and
the frame is written back as (azimuth, elevation, roll), the roll taking up what azimuth and elevation alone
cannot say: so a path over a pole (elevation ±90) turns the picture continuously instead of flipping it.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace
from typing import Any

# fdrender.scene.model's CameraSpec and OrbitSpec: model calls this module, which imports nothing of model
CameraSpec = OrbitSpec = Any

_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
Vector = tuple[float, float, float]


def _dot(a: Vector, b: Vector) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: Vector, b: Vector) -> Vector:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _add(*terms: tuple[float, Vector]) -> Vector:
    return tuple(sum(c * v[i] for c, v in terms) for i in range(3))


def _unit(a: Vector) -> Vector:
    length = math.sqrt(_dot(a, a))
    return tuple(v / length for v in a)


def _rotate(v: Vector, axis: Vector, angle: float) -> Vector:
    """v turned by `angle` (radians, right-handed) about the unit `axis` (Rodrigues)."""
    c, s = math.cos(angle), math.sin(angle)
    return _add((c, v), (s, _cross(axis, v)), ((1 - c) * _dot(axis, v), axis))


def orientation(azimuth: float, elevation: float, roll: float) -> tuple[Vector, Vector, Vector]:
    """(e, r', u') of docs/design.md §1 for angles in degrees (any elevation: past ±90 the frame goes on
    over the pole, smoothly)."""
    phi, theta, rho = (math.radians(a) for a in (azimuth, elevation, roll))
    eye = (math.cos(theta) * math.cos(phi), math.cos(theta) * math.sin(phi), math.sin(theta))
    right = (-math.sin(phi), math.cos(phi), 0.0)
    up = _cross(eye, right)
    return eye, _add((math.cos(rho), right), (math.sin(rho), up)), _add((-math.sin(rho), right), (math.cos(rho), up))


def angles(eye: Vector, right: Vector) -> tuple[float, float, float]:
    """(azimuth, elevation in [-90, 90], roll) in degrees whose frame is (eye, right, eye x right).

    At a pole the azimuth is free: it is the one whose unrolled right is `right` (roll 0)."""
    eye = _unit(eye)
    elevation = math.degrees(math.asin(max(-1.0, min(1.0, eye[2]))))
    if math.hypot(eye[0], eye[1]) < 1e-12:
        return math.degrees(math.atan2(-right[0], right[1])), elevation, 0.0
    azimuth = math.degrees(math.atan2(eye[1], eye[0]))
    _, plain_right, plain_up = orientation(azimuth, elevation, 0.0)
    roll = math.degrees(math.atan2(_dot(right, plain_up), _dot(right, plain_right)))
    return azimuth, elevation, roll


def axis_vector(axis: str | Vector) -> Vector:
    return _AXES[axis] if isinstance(axis, str) else _unit(axis)


def orbit_orientation(camera: CameraSpec, orbit: OrbitSpec, frame: int) -> tuple[Vector, Vector, Vector]:
    """(e, r', u') of orbit frame `frame`: the camera's own frame turned degrees·f/frames about the axis and
    tilted elevation·f/frames towards it.

    In the orbit's own angles (about the axis a, from w0, the camera's eye projected on the plane normal to a,
    towards v0 = a x w0) the eye at turn α and tilt β is cos β (cos α w0 + sin α v0) + sin β a. The image axes
    hold their angle γ to that frame's tangents (t = de/dα normalised, n = e x t), as the roll holds its
    angle to the azimuth's tangent about z: about z with no tilt this is the orbit of docs/design.md §1.
    """
    a = axis_vector(orbit.axis)
    eye0, right0, up0 = orientation(camera.azimuth, camera.elevation, camera.roll)
    along = _dot(eye0, a)
    across = _add((1.0, eye0), (-along, a))
    # the eye on the axis: w0 is the one that makes the image's up n at the start (so gamma = 0)
    w0 = _unit(across) if math.sqrt(_dot(across, across)) > 1e-12 else _add((-1.0, up0))
    v0 = _cross(a, w0)
    beta0 = math.asin(max(-1.0, min(1.0, along)))

    def natural(alpha: float, beta: float) -> tuple[Vector, Vector, Vector]:
        ground = _add((math.cos(alpha), w0), (math.sin(alpha), v0))
        eye = _add((math.cos(beta), ground), (math.sin(beta), a))
        tangent = _add((-math.sin(alpha), w0), (math.cos(alpha), v0))
        return eye, tangent, _cross(eye, tangent)

    _, t0, n0 = natural(0.0, beta0)
    gamma = math.atan2(_dot(right0, n0), _dot(right0, t0))
    share = frame / orbit.frames
    eye, t, n = natural(math.radians(orbit.degrees * share), beta0 + math.radians(orbit.elevation * share))
    right = _add((math.cos(gamma), t), (math.sin(gamma), n))
    return eye, right, _cross(eye, right)


def frame_camera(camera: CameraSpec, orbit: OrbitSpec, frame: int) -> CameraSpec:
    """The camera of frame `frame` of the scene's path: keyframes where there are some, else the orbit."""
    if camera.keyframes:
        return keyframe_camera(camera, frame)
    if orbit.axis == "z" and orbit.elevation == 0:  # the orbit of docs/design.md §1, as it always was
        return replace(camera, azimuth=camera.azimuth + orbit.degrees / orbit.frames * frame)
    eye, right, _ = orbit_orientation(camera, orbit, frame)
    azimuth, elevation, roll = angles(eye, right)
    return replace(camera, azimuth=azimuth, elevation=elevation, roll=roll)


def keyframe_cameras(camera: CameraSpec) -> list[tuple[int, CameraSpec]]:
    """Each keyframe's whole camera: its keys, the others held from the keyframe before (the first: [camera])."""
    cameras, held = [], replace(camera, keyframes=())
    for key in camera.keyframes:
        given = {f.name: getattr(key, f.name) for f in fields(key) if f.name != "frame" and getattr(key, f.name) is not None}
        held = replace(held, **given)
        cameras.append((key.frame, held))
    return cameras


def keyframe_camera(camera: CameraSpec, frame: int) -> CameraSpec:
    """The camera at `frame` between two keyframes (held before the first and after the last).

    Rule: with u = (f - f0) / (f1 - f0), the eye direction moves on the great circle from e0 to e1 at a
    constant angle per frame (slerp); the image axes are carried along it by the same rotation and turn
    about the eye by u times what is left between them and the next keyframe's (the roll's share); zoom and
    target move linearly; size is held from f0 until f1.
    """
    cameras = keyframe_cameras(camera)
    if frame <= cameras[0][0]:
        return cameras[0][1]
    if frame >= cameras[-1][0]:
        return cameras[-1][1]
    index = next(i for i, (f, _) in enumerate(cameras) if f > frame) - 1
    (f0, c0), (f1, c1) = cameras[index], cameras[index + 1]
    u = (frame - f0) / (f1 - f0)
    eye0, right0, _ = orientation(c0.azimuth, c0.elevation, c0.roll)
    eye1, right1, _ = orientation(c1.azimuth, c1.elevation, c1.roll)
    angle = math.acos(max(-1.0, min(1.0, _dot(eye0, eye1))))
    normal = _cross(eye0, eye1)
    if math.sqrt(_dot(normal, normal)) < 1e-12:  # the same or opposite eyes: turn about the image's up
        normal = _cross(right0, eye0) if angle > 1.0 else eye0
    normal = _unit(normal)
    carried1 = _rotate(right0, normal, angle)  # right0 carried all the way: the roll left is its angle to right1
    left = math.atan2(_dot(_cross(carried1, right1), eye1), _dot(carried1, right1))
    eye = _rotate(eye0, normal, u * angle)
    right = _rotate(_rotate(right0, normal, u * angle), eye, u * left)
    azimuth, elevation, roll = angles(eye, right)
    zoom = c0.zoom + u * (c1.zoom - c0.zoom)
    target = tuple(a + u * (b - a) for a, b in zip(c0.target, c1.target, strict=True))
    return replace(c0, azimuth=azimuth, elevation=elevation, roll=roll, zoom=zoom, target=target)
