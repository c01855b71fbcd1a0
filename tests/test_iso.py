"""Iso-surfaces of Gaussian blobs against their analytic spheres: coverage, depth and normals."""

import numpy as np
import pytest

from fdrender.io import phantoms
from fdrender.renderer import pipeline, view
from fdrender.run.prepare import prepare
from fdrender.scene import CameraSpec, RenderSpec, Scene, VolumeSpec

SHAPE = (40, 36, 44)
SIGMA, AMPLITUDE, ISO = 4.0, 1.0, 0.5
CENTRE = np.array([1.3, -0.7, 0.4])
RADIUS = SIGMA * np.sqrt(2 * np.log(AMPLITUDE / ISO))  # where a exp(-r^2 / 2 sigma^2) = iso

VIEWS = [dict(azimuth=30, elevation=20), dict(azimuth=0, elevation=90), dict(azimuth=45, elevation=0),
         dict(azimuth=200, elevation=-60, roll=15)]


@pytest.fixture(scope="module")
def prepared():
    volume = phantoms.gaussian_blobs(SHAPE, (1.0, 1.0, 1.0), [(tuple(CENTRE), SIGMA, AMPLITUDE)])
    scene = Scene(volume=VolumeSpec(shape=SHAPE), render=RenderSpec(
        mode="iso", iso_value=ISO, sampling_distance=0.25, warp_oversampling=2.0))
    return scene, prepare(scene, volume)


def angles_to(rendered, normal):
    """Degrees between the rendered (float32) and analytic normals, well conditioned near 0."""
    rendered = rendered.astype(np.float64)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(rendered, normal), axis=-1), np.sum(rendered * normal, axis=-1)))


def sphere(camera, size):
    """Analytic first hit of each pixel's ray with the iso sphere: (t, outward normal, d^2 / r^2)."""
    forward, _, _ = view.camera_frame(camera)
    origins = view.pixel_origins(camera, size, (1.0, 1.0, 1.0))
    to_centre = CENTRE - origins
    t_closest = to_centre @ forward
    d2 = np.sum(to_centre**2, axis=-1) - t_closest**2
    t = t_closest - np.sqrt(np.clip(RADIUS**2 - d2, 0, None))
    normal = (origins + t[..., None] * forward - CENTRE) / RADIUS
    return t, normal, d2 / RADIUS**2


@pytest.mark.parametrize("view_angles", VIEWS, ids=lambda v: "-".join(f"{k}{v[k]}" for k in v))
def test_depth_and_normals_of_a_gaussian_iso_surface(prepared, view_angles):
    """Every pixel whose ray meets the sphere hits (A = 1, silhouette included) and no other; depth within
    1e-4 voxel units and normals within 0.002 degrees on every hit (measured: 4.6e-5 and 5.9e-4 at most),
    each solved on its pixel's own ray. (The warped depth and normals of before: 0.01 and 0.1 degrees, away
    from the silhouette only.)"""
    scene, prep = prepared
    size = (100, 100)
    camera = CameraSpec(**{"zoom": 3.0, "size": size, "target": tuple(CENTRE), **view_angles})
    frame = pipeline.render_frame(prep, scene, camera)
    t, normal, reach = sphere(camera, size)
    # the pixels nearest the silhouette: reach 0.994 (hit) and 1.004 (missed)
    hit = frame.rgba[..., 3] == 1
    assert np.array_equal(hit, reach < 1) and np.all(frame.rgba[..., 3][~hit] == 0)
    assert np.all(np.isinf(frame.aovs["Z"][~hit]))
    rendered = np.stack([frame.aovs[name] for name in ("N.X", "N.Y", "N.Z")], axis=-1)
    assert np.abs(frame.aovs["Z"] - t)[hit].max() < 1e-4
    assert angles_to(rendered, normal)[hit].max() < 0.002
    np.testing.assert_allclose(np.linalg.norm(rendered[hit], axis=-1), 1, atol=1e-6)


def test_iso_without_oversampling_is_still_close(prepared):
    """warp_oversampling changes the bracket's grid, not the hits: still exact on every pixel."""
    scene, prep = prepared
    scene = Scene(volume=scene.volume, render=RenderSpec(mode="iso", iso_value=ISO, sampling_distance=0.25))
    camera = CameraSpec(azimuth=30, elevation=20, zoom=3.0, size=(100, 100), target=tuple(CENTRE))
    frame = pipeline.render_frame(prep, scene, camera)
    t, normal, reach = sphere(camera, (100, 100))
    hit = frame.rgba[..., 3] == 1
    assert np.array_equal(hit, reach < 1)
    rendered = np.stack([frame.aovs[name] for name in ("N.X", "N.Y", "N.Z")], axis=-1)
    assert np.abs(frame.aovs["Z"] - t)[hit].max() < 1e-4 and angles_to(rendered, normal)[hit].max() < 0.002


def test_a_view_that_misses_the_surface_has_no_hits(prepared):
    """Rays that pass above the iso sphere leave every pixel empty (RGBA 0) and depth +inf, rather than a spurious
    hit."""
    scene, prep = prepared
    camera = CameraSpec(azimuth=30, elevation=0, size=(20, 20), target=(0.0, 0.0, 19.0))  # rays above it
    frame = pipeline.render_frame(prep, scene, camera)
    assert np.all(frame.rgba == 0) and np.all(np.isinf(frame.aovs["Z"]))


# Anisotropic voxels: sigma = 4 world units is 2.5 of the coarsest spacing (z, 1.6), and 4 sigma from the
# centre is inside the box along every axis (half extents 19.5, 18.8, 20.0). The voxel unit h is 0.8.
ANISO_SHAPE, ANISO_SPACING = (40, 48, 26), (1.0, 0.8, 1.6)
ANISO_VIEWS = [dict(azimuth=30, elevation=20), dict(azimuth=100, elevation=-10),
               dict(azimuth=200, elevation=-60, roll=15)]  # k = x, y and z in index space


@pytest.fixture(scope="module")
def anisotropic():
    volume = phantoms.gaussian_blobs(ANISO_SHAPE, ANISO_SPACING, [(tuple(CENTRE), SIGMA, AMPLITUDE)])
    scene = Scene(volume=VolumeSpec(shape=ANISO_SHAPE, spacing=ANISO_SPACING), render=RenderSpec(
        mode="iso", iso_value=ISO, sampling_distance=0.25, warp_oversampling=2.0))
    return scene, prepare(scene, volume)


@pytest.mark.parametrize("view_angles", ANISO_VIEWS, ids=lambda v: "-".join(f"{k}{v[k]}" for k in v))
def test_depth_and_normals_with_anisotropic_spacing(anisotropic, view_angles):
    """The sphere is round in world space, so Z is in world units (hit = P + Z f) and N in world axes.
    Every pixel whose ray meets the sphere hits; depth within 1e-4 world units, normals within 0.002 degrees
    on every hit (warped, before: 0.0034 and 0.035 degrees on the inner 80 % of the disc).
    A depth in voxel units (Z / 0.8) would be off by up to 1.18 here (the hits lie 4.7 in front of the
    target's plane); a gradient per index step, not divided by the spacing, would turn the normals by
    up to 19.5 degrees."""
    scene, prep = anisotropic
    size = (100, 100)
    camera = CameraSpec(**{"zoom": 3.0, "size": size, "target": tuple(CENTRE), **view_angles})
    frame = pipeline.render_frame(prep, scene, camera)
    forward, _, _ = view.camera_frame(camera)
    origins = view.pixel_origins(camera, size, ANISO_SPACING)  # pixels are h / zoom = 0.267 world units
    to_centre = CENTRE - origins
    t_closest = to_centre @ forward
    d2 = np.sum(to_centre**2, axis=-1) - t_closest**2
    t = t_closest - np.sqrt(np.clip(RADIUS**2 - d2, 0, None))
    normal = (origins + t[..., None] * forward - CENTRE) / RADIUS
    reach = d2 / RADIUS**2
    hit = frame.rgba[..., 3] == 1
    assert np.array_equal(hit, reach < 1) and np.all(np.isinf(frame.aovs["Z"][~hit]))
    rendered = np.stack([frame.aovs[name] for name in ("N.X", "N.Y", "N.Z")], axis=-1)
    assert np.abs(frame.aovs["Z"] - t)[hit].max() < 1e-4
    assert angles_to(rendered, normal)[hit].max() < 0.002
    np.testing.assert_allclose(np.linalg.norm(rendered[hit], axis=-1), 1, atol=1e-6)
