"""transfer_function.integration = "auto" (fdrender/renderer/integration.py): pre-integrated where the scene's own
sample rays say it is the more accurate, the point rule elsewhere, and frames that are the chosen setting's."""

from dataclasses import replace

import numpy as np
import pytest

from fdrender.io import phantoms
from fdrender.renderer import final_rays, integration, pipeline
from fdrender.renderer.modes import composite
from fdrender.run.prepare import prepare
from fdrender.scene import CameraSpec, RenderSpec, Scene, TFPoint, TransferFunction, VolumeSpec
from fdrender.verify import accuracy, reference

N = 48  # the sharp chart panel's blobs (sigma 4 to 7 voxels: band-limited)
SOFT = TransferFunction(points=(TFPoint(0.0, (1.0, 0.5, 0.2), 0.0), TFPoint(1.0, (0.2, 0.5, 1.0), 0.3)))
SHARP = replace(accuracy.sharp_transfer_function(), integration="auto")  # a peak of half-width 0.02 at 0.5


def scene_for(shape, tf, sampling_distance=0.5, **render):
    return Scene(volume=VolumeSpec(shape=shape), render=RenderSpec(sampling_distance=sampling_distance, **render),
                 transfer_function=tf)


@pytest.fixture(scope="module")
def blobs():
    field = reference.GaussianBlobs(tuple(accuracy.sharp_blobs(N)))
    volume = field.sample((N,) * 3, (1.0, 1.0, 1.0)).astype(np.float32)
    return prepare(scene_for((N,) * 3, SOFT), volume)


@pytest.fixture(scope="module")
def rough():
    """rho_ml on 24^3: its values change on the scale of a voxel (content up to Nyquist)."""
    shape = (24, 24, 24)
    return prepare(scene_for(shape, SOFT), phantoms.marschner_lobb(shape).astype(np.float32))


def test_a_sharp_peak_on_band_limited_blobs_is_pre_integrated(blobs):
    """On smooth data a narrow peak is what the point rule misses between samples: on the sample rays it errs
    15x more than pre-integration at sampling distance 0.5 (measured 0.22 against 0.015; on the frame of
    tests/test_final_rays.py 0.20 against 5.3e-3, whose reference is finer)."""
    point, segments = integration.sample_ray_errors(blobs, SHARP, 0.5)
    assert point > 0.1 and segments * 5 < point, (point, segments)
    assert integration.choose(blobs, SHARP, 0.5) == "preintegrated"
    assert composite.integration(blobs, scene_for((N,) * 3, SHARP)) == "preintegrated"


def test_the_point_rule_is_kept_where_the_data_is_rough(rough):
    """On data that changes on the scale of a voxel the scalar is not linear between samples, and pre-integration
    is the less accurate (measured 0.049 against the point rule's 0.021 on rho_ml at 24^3, sampling distance 0.5,
    under the CI example's peak)."""
    peak = TransferFunction(points=(TFPoint(0.4, (0.15, 0.35, 0.9), 0.0), TFPoint(0.5, (1.0, 0.9, 0.6), 0.9),
                                    TFPoint(0.6, (0.9, 0.3, 0.1), 0.0)))
    kappa = final_rays.sharpness(peak) * final_rays.data_gradient(rough) * 0.5
    assert kappa > integration.SHARP_ABOVE  # sharp enough to be measured
    point, segments = integration.sample_ray_errors(rough, peak, 0.5)
    assert point > integration.FLOOR and segments > point, (point, segments)
    assert integration.choose(rough, peak, 0.5) == "point"


def test_the_sample_rays_are_the_padded_lines_along_each_axis():
    """axis_rays: for each array axis, whole padded lines along it (their length the padded axis's), through an even
    grid of the original voxels, LINES x LINES of them where the volume is that wide, gathered from runs of 7 z
    planes (the picked z planes in every run but one)."""
    rng = np.random.default_rng(5)
    padded, offset, shape = (30, 36, 40), (2, 3, 4), (26, 30, 32)
    samples = rng.normal(size=padded)
    rays = integration.axis_rays(((start, samples[start:start + 7]) for start in range(0, padded[0], 7)), padded,
                                 offset, shape)
    for axis, lines in enumerate(rays):
        others = [a for a in range(3) if a != axis]
        assert lines.shape == (padded[axis], integration.LINES**2)
        picks = [np.unique(np.linspace(offset[a], offset[a] + shape[a] - 1, integration.LINES).round().astype(int))
                 for a in others]
        assert all(p[0] == offset[a] and p[-1] == offset[a] + shape[a] - 1 for p, a in zip(picks, others))
        for ray in (0, 7, integration.LINES**2 - 1):
            index = [0, 0, 0]
            index[others[0]], index[others[1]] = picks[0][ray // len(picks[1])], picks[1][ray % len(picks[1])]
            index[axis] = slice(None)
            np.testing.assert_array_equal(lines[:, ray], samples[tuple(index)])


def test_soft_transfer_functions_and_weighted_opacity_keep_the_point_rule_unmeasured(blobs, monkeypatch):
    """A transfer function whose classified opacity changes by at most SHARP_ABOVE per sample where the data is
    steepest is not measured; gradient-weighted opacity (no table of the scalar) and other modes take the point
    rule; classic shear-warp's slices are a voxel apart whatever render.sampling_distance says."""
    kappa = final_rays.sharpness(SOFT) * final_rays.data_gradient(blobs) * 0.5
    assert kappa < integration.SHARP_ABOVE / 2

    def unmeasured(*args):
        raise AssertionError("measured")

    monkeypatch.setattr(integration, "_sample_ray_errors", unmeasured)
    shape = (N,) * 3
    assert composite.integration(blobs, scene_for(shape, SOFT)) == "point"
    assert composite.integration(blobs, scene_for(shape, replace(SHARP, gradient_weight=(0.0, 0.1)))) == "point"
    assert composite.integration(blobs, scene_for(shape, SHARP, mode="mip")) == "point"
    assert composite.integration(blobs, scene_for(shape, SHARP, 0.001)) == "point"  # finely sampled
    monkeypatch.undo()
    standard = scene_for(shape, SHARP, 0.001, method="standard")
    assert composite.integration(blobs, standard) == integration.choose(blobs, SHARP, 1.0)
    for explicit in ("point", "preintegrated"):
        assert composite.integration(blobs, scene_for(shape, replace(SHARP, integration=explicit))) == explicit


def test_frames_of_auto_are_the_chosen_settings(blobs, rough):
    """"auto" is decided once per frame, before anything is composited: its frame is the explicit choice's, bit for
    bit, and the choice is kept with the prepared data (an orbit measures once)."""
    camera = CameraSpec(azimuth=30, elevation=20, zoom=1.0, size=(24, 24))
    for prepared, tf in ((blobs, SHARP), (blobs, replace(SOFT, integration="auto")), (rough, SHARP)):
        scene = scene_for(prepared.spectrum.shape[::-1], tf)
        chosen = composite.integration(prepared, scene)
        explicit = replace(scene, transfer_function=replace(tf, integration=chosen))
        np.testing.assert_array_equal(pipeline.render_frame(prepared, scene, camera).rgba,
                                      pipeline.render_frame(prepared, explicit, camera).rgba)
    assert integration.sample_ray_errors(blobs, SHARP, 0.5) is integration.sample_ray_errors(blobs, SHARP, 0.5)
