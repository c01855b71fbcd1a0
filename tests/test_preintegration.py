"""Pre-integrated classification: segment colour and opacity against closed forms, the composite mode's
segments against converged ray integrals, and renders that do not depend on how the work is split."""

import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import tomllib

from fdrender.backend import determinism, fft
from fdrender.errors import SceneError
from fdrender.io import phantoms
from fdrender.renderer import modes, optics, pipeline, view
from fdrender.run.prepare import prepare
from fdrender.scene import (
    CameraSpec,
    LightingSpec,
    LightSpec,
    RenderSpec,
    Scene,
    TFPoint,
    TransferFunction,
    VolumeSpec,
    parse_scene,
)
from fdrender.verify import reference

REPO = Path(__file__).parent.parent
RED, BLUE, WHITE = (1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (1.0, 1.0, 1.0)
SHAPE = (24, 20, 28)


def peak(half_width=0.05, centre=0.5, opacity=0.5, colors=((1.0, 0.2, 0.1), WHITE, (0.1, 0.3, 1.0)),
         integration="preintegrated"):
    """A triangular opacity peak whose colour changes across it."""
    below, top, above = colors
    return TransferFunction(points=(
        TFPoint(0.0, below, 0.0), TFPoint(centre - half_width, below, 0.0), TFPoint(centre, top, opacity),
        TFPoint(centre + half_width, above, 0.0), TFPoint(1.0, above, 0.0)), integration=integration)


def ramp_depth(peak_opacity):
    """The integral of -ln(1 - A t) over t in [0, 1]: 1 + (1 - A) ln(1 - A) / A."""
    a = peak_opacity
    return 1 + (1 - a) * math.log(1 - a) / a


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_a_constant_segment_is_the_point_rule_to_the_bit(dtype):
    """Where the front and back samples are equal the segment is the point sample: classify's colour and
    corrected_opacity's alpha, bit for bit (opaque points, no path and the plateaus beyond the points too)."""
    tf = replace(peak(), points=peak().points[:-1] + (TFPoint(1.0, WHITE, 1.0),))
    values = np.array([-0.5, 0.0, 0.47, 0.5, 0.52, 0.55, 0.9, 1.0, 1.7], dtype=dtype)
    path = np.array([0.5, 0.5, 0.25, 0.5, 0.3, 0.5, 0.5, 0.0, 0.5], dtype=dtype)
    color, alpha = optics.classify_segments(values.copy(), values, path, tf, 0.5)
    point_color, point_opacity = optics.classify(values, tf)
    np.testing.assert_array_equal(color, point_color)
    np.testing.assert_array_equal(alpha, optics.corrected_opacity(point_opacity, path))
    assert color.dtype == alpha.dtype == dtype
    mixed_front = values.copy()
    mixed_front[::2] += dtype(0.01)  # equal and unequal segments in one call: the equal ones stay exact
    color, alpha = optics.classify_segments(mixed_front, values, path, tf, 0.5)
    np.testing.assert_array_equal(alpha[1::2], optics.corrected_opacity(point_opacity, path)[1::2])


@pytest.mark.parametrize("peak_opacity", [0.3, 0.9, 0.999])
@pytest.mark.parametrize("length", [0.125, 1.0, 2.5])
def test_a_ramp_through_a_triangular_peak_has_the_closed_form_opacity(peak_opacity, length):
    """Along a linear ramp over the whole peak (or one of its halves) every opacity level 0..A is met as
    often, so the mean extinction is 1 + (1 - A) ln(1 - A) / A, in either direction; a ramp that also crosses
    the transparent rest meets the peak for its share of the ramp (the scalar beyond the points included)."""
    tf = peak(half_width=0.05, centre=0.3, opacity=peak_opacity)
    depth = ramp_depth(peak_opacity)
    front = np.array([0.25, 0.35, 0.25, 0.3, 0.1, 0.0, -1.0])
    back = np.array([0.35, 0.25, 0.3, 0.25, 0.5, 1.0, 1.5])
    share = np.array([1.0, 1.0, 1.0, 1.0, 0.1 / 0.4, 0.1, 0.1 / 2.5])  # of the ramp inside the peak
    _, alpha = optics.classify_segments(front, back, length, tf, length)
    np.testing.assert_allclose(alpha, -np.expm1(-length * depth * share), rtol=1e-12)


def test_a_single_coloured_peak_emits_its_colour():
    """With one colour everywhere, every segment's colour is that colour, whatever it absorbs."""
    tf = peak(colors=((0.2, 0.6, 0.9),) * 3, opacity=0.99)
    rng = np.random.default_rng(1)
    front, back = rng.uniform(-0.2, 1.2, 500), rng.uniform(-0.2, 1.2, 500)
    color, _ = optics.classify_segments(front, back, 1.0, tf, 1.0)
    np.testing.assert_allclose(color, np.broadcast_to(np.array([0.2, 0.6, 0.9])[:, None], color.shape), atol=1e-12)


@pytest.mark.parametrize("peak_opacity", [0.3, 0.95])
@pytest.mark.parametrize("length", [0.5, 2.0])
def test_the_front_half_of_a_segment_shows_more_than_its_back(peak_opacity, length):
    """A red rising half then a blue falling half (the colour steps at the peak): each half absorbs
    1 - T = 1 - exp(-length / 2 * depth), and the back half's light passes the front half, so red : blue is
    1 : T from front to back and T : 1 the other way. The table is not symmetric, as physics is not; its
    opacity is. (Measured within 1.1e-4, asserted 2e-4: the running integrals' trapezoid rule smears the
    colour step over one of its 2^14 cells.)"""
    tf = TransferFunction(points=(TFPoint(0.0, RED, 0.0), TFPoint(0.5, RED, peak_opacity),
                                  TFPoint(0.5 + 1e-9, BLUE, peak_opacity), TFPoint(1.0, BLUE, 0.0)),
                          integration="preintegrated")
    t = math.exp(-length / 2 * ramp_depth(peak_opacity))
    color, alpha = optics.classify_segments(np.array([0.0, 1.0]), np.array([1.0, 0.0]), length, tf, length)
    np.testing.assert_allclose(alpha, [1 - t * t] * 2, rtol=1e-8)
    np.testing.assert_allclose(color[:, 0], [1 / (1 + t), 0, t / (1 + t)], atol=2e-4)
    np.testing.assert_allclose(color[:, 1], [t / (1 + t), 0, 1 / (1 + t)], atol=2e-4)


def test_segment_colour_against_a_brute_force_integral():
    """The colour of segments through the red-white-blue peak, against the emission-absorption integral
    composited over 2e5 sub-steps: measured within 3.3e-3 (at (0.505, 0.49): the table's sub-segments and
    bilinear correction across the peak's top), asserted 5e-3."""
    tf = peak(half_width=0.02, opacity=0.9)
    xs, table, _ = optics.tf_tables(tf)
    for front, back, length in [(0.3, 0.7, 0.5), (0.7, 0.3, 0.5), (0.49, 0.51, 1.0), (0.45, 0.6, 0.25),
                                (0.5, 0.5001, 0.5), (0.505, 0.49, 2.0)]:
        n = 200000
        x = front + (np.arange(n) + 0.5) / n * (back - front)
        a = -np.expm1(np.log1p(-np.interp(x, xs, table[3])) * length / n)
        through = np.concatenate([[1.0], np.cumprod(1 - a)[:-1]])
        emitted = np.stack([np.interp(x, xs, table[c]) for c in range(3)]) @ (a * through)
        color, alpha = optics.classify_segments(np.array([front]), np.array([back]), length, tf, length)
        assert alpha[0] == pytest.approx(1 - np.prod(1 - a), rel=1e-6)
        np.testing.assert_allclose(color[:, 0], emitted / (1 - np.prod(1 - a)), atol=5e-3)


def march_through_the_mode(field, scene, camera, integration):
    """The composite mode's accumulator fed the exact field along each pixel's own ray: sample m at
    t_near + (m + 1/2) s, standing for the part of [t_near + m s, t_near + (m + 1) s] inside the box (the
    pipeline's weights), so the only difference from the converged integral is the classification."""
    scene = replace(scene, transfer_function=replace(scene.transfer_function, integration=integration))
    spacing, distance = (1.0, 1.0, 1.0), scene.render.sampling_distance
    forward = view.camera_frame(camera)[0]
    origins = view.pixel_origins(camera, camera.size, spacing).reshape(-1, 3)
    t_near, t_far = reference.box_interval(origins, forward, scene.volume.shape, spacing)
    t_far = np.maximum(t_far, t_near)
    steps = math.ceil(float((t_far - t_near).max()) / distance)
    acc = modes.new_accumulator("composite", (len(origins), 1), np.dtype(np.float64), distance,
                                scene.transfer_function, compiled=False)
    for m in range(steps):
        t = t_near + (m + 0.5) * distance
        share = np.clip(np.minimum(t_near + (m + 1) * distance, t_far) - (t_near + m * distance), 0, None) / distance
        values = field.value(origins + t[:, None] * forward)[:, None]
        modes.accumulate(acc, values, slice(None), slice(None), share[:, None])
    channels = modes.finish(acc)[:, :, 0]
    return np.moveaxis(channels, 0, -1).reshape(camera.size[1], camera.size[0], 4)


def relative_rms(frame, ref):
    return float(np.sqrt(np.mean((frame - ref) ** 2)) / np.sqrt(np.mean(ref**2)))


def test_segments_converge_to_the_ray_integral_faster_than_points():
    """Band-limited blobs under a triangular opacity peak of half-width 0.05, per-pixel rays, against the
    converged reference (its own error 2.9e-5 here: 1/64 against 1/128): measured, point-sampled 2.7e-2 at
    s = 0.5 and 8.0e-3 at 0.25; pre-integrated 2.8e-3 and 7.1e-4 (second order). Asserted with 1.5x margins,
    and pre-integrated at s = 0.5 beats point-sampled at s = 0.25 (2x fewer samples)."""
    blobs = (((-6.0, 3.0, -2.0), 7.0, 0.9), ((8.0, -5.0, 4.0), 5.0, 0.7), ((0.0, 9.0, 7.0), 4.0, 0.6))
    field = reference.GaussianBlobs(blobs)
    scene = Scene(volume=VolumeSpec(shape=(48, 48, 48)), render=RenderSpec(sampling_distance=1.0),
                  transfer_function=peak(half_width=0.05, integration="point"))
    camera = CameraSpec(azimuth=30, elevation=20, zoom=0.5, size=(20, 20))
    converged = reference.render(field, scene, camera, fine_distance=1 / 64).rgba
    errors = {}
    for distance in (0.5, 0.25):
        at = replace(scene, render=replace(scene.render, sampling_distance=distance))
        for integration in ("point", "preintegrated"):
            errors[integration, distance] = relative_rms(march_through_the_mode(field, at, camera, integration),
                                                         converged)
    measured = {("point", 0.5): 2.7e-2, ("point", 0.25): 8.0e-3, ("preintegrated", 0.5): 2.8e-3,
                ("preintegrated", 0.25): 7.1e-4}
    for key, error in errors.items():
        assert measured[key] / 1.5 < error < measured[key] * 1.5, (key, error)
    assert errors["preintegrated", 0.5] < errors["point", 0.25]


def test_a_shaded_segment_is_lit_with_the_normal_at_its_middle():
    """Shaded, a segment's colour is lit with the mean of its two ends' gradients; a ray's first segment
    (constant) with its own sample's."""
    tf = peak()
    lights = optics.frame_lights(LightingSpec(), np.array([0.0, 0.0, -1.0]))
    acc = modes.new_accumulator("composite", (1, 2), np.dtype(np.float64), 0.5, tf, compiled=False, lights=lights)
    first, second = np.array([[0.48, 0.5]]), np.array([[0.5, 0.52]])
    g1 = np.array([[[1.0, 0.2]], [[0.0, 0.3]], [[0.5, -1.0]]])
    g2 = np.array([[[0.0, 0.4]], [[1.0, 0.1]], [[0.5, 0.2]]])
    modes.accumulate(acc, first, slice(None), slice(None), 1.0, g1)
    color1, alpha1 = optics.classify_segments(first, first, 0.5, tf, 0.5)
    expected = optics.shade(color1, g1, lights) * alpha1
    np.testing.assert_allclose(acc.color, expected, rtol=1e-12)
    modes.accumulate(acc, second, slice(None), slice(None), 1.0, g2)
    color2, alpha2 = optics.classify_segments(first, second, 0.5, tf, 0.5)
    expected = expected + optics.shade(color2, (g1 + g2) / 2, lights) * alpha2 * (1 - alpha1)
    np.testing.assert_allclose(acc.color, expected, rtol=1e-12)
    np.testing.assert_allclose(acc.transmittance, (1 - alpha1) * (1 - alpha2), rtol=1e-12)
    assert not np.allclose(optics.shade(color2, g2, lights), optics.shade(color2, (g1 + g2) / 2, lights))


def blob_scene(shading=False, integration="preintegrated"):
    volume = phantoms.gaussian_blobs(SHAPE, (1, 1, 1), [((0, 0, 0), 3.0, 1.0), ((3, -2, 4), 2.5, 0.6)])
    tf = TransferFunction(points=(TFPoint(0.0, (0.2, 0.4, 1.0), 0.0), TFPoint(0.5, (1.0, 0.6, 0.2), 0.3),
                                  TFPoint(1.0, (1.0, 1.0, 1.0), 0.8)), integration=integration)
    scene = Scene(volume=VolumeSpec(shape=SHAPE), render=RenderSpec(sampling_distance=0.5, shading=shading),
                  transfer_function=tf)
    return scene, volume


@pytest.mark.parametrize("shading", [False, True])
@pytest.mark.parametrize("angles", [(30, 20), (100, -40), (0, 90)])  # k = x, y and z
def test_pre_integrated_frames_are_identical_at_three_budgets(shading, angles):
    """A segment needs its ray's previous sample, which the accumulator keeps across batches and slabs: the
    frame is the same bits however many slices a pass over the spectrum resamples."""
    scene, volume = blob_scene(shading)
    camera = CameraSpec(azimuth=angles[0], elevation=angles[1], zoom=2)
    base = prepare(scene, volume)
    plan = pipeline.plan_view(base, scene, camera)
    fixed, per_slice = pipeline.slab_costs(base, scene, plan)
    frames, slabs = [], []
    for extra in (1, 12, 10**6):
        prepared = prepare(scene, volume, memory_limit=fixed + extra * per_slice)
        seen = [0]
        frames.append(pipeline.render_frame(prepared, scene, camera,
                                            progress=lambda done, total, seen=seen: seen.append(done)))
        slabs.append(np.diff(seen).tolist())  # the slices of each pass over the spectrum
    total = len(plan.positions)
    chunk = pipeline.methods.get("fourier").resample_chunk(base.spectrum.padded_shape[2 - plan.fact.k])
    # one slice a pass; about 12; as many as a pass may hold (one grid chunk first, each next twice the last)
    assert set(slabs[0]) == {1} and 1 < max(slabs[1]) < total
    assert slabs[2] == [b - a for a, b in pipeline._slabs(total, total, chunk)] and max(slabs[2]) > 12
    for frame in frames[1:]:
        np.testing.assert_array_equal(frame.rgba, frames[0].rgba)
    assert frames[0].rgba[..., 3].max() > 0.5
    point = pipeline.render_frame(base, replace(scene, transfer_function=replace(
        scene.transfer_function, integration="point")), camera)
    # a different image (the segments are not the points), but not a different picture: this soft transfer
    # function is well sampled at 0.5 either way
    assert not np.array_equal(point.rgba, frames[0].rgba)
    assert relative_rms(frames[0].rgba, point.rgba) < 0.05


def test_pre_integrated_frames_do_not_depend_on_the_thread_count(monkeypatch):
    """The FFT thread count decides when the compositing thread gets its core, never what it composites
    (deterministic mode pins BLAS's sums)."""
    scene, volume = blob_scene(shading=True)
    camera = CameraSpec(azimuth=30, elevation=20, zoom=2)
    prepared = prepare(scene, volume)
    frames = []
    with determinism.deterministic():
        for threads in (1, 2, 3):
            monkeypatch.setattr(fft, "THREADS", threads)
            frames.append(pipeline.render_frame(prepared, scene, camera).rgba)
    for frame in frames[1:]:
        np.testing.assert_array_equal(frame, frames[0])


def test_a_constant_volume_renders_as_the_point_rule():
    """A constant field's segments are constant: the frame is the point rule's (to the resampling's rounding,
    which makes neighbouring samples differ in their last bits)."""
    alpha, color = 0.05, (1.0, 0.5, 0.25)
    tf = TransferFunction(points=(TFPoint(0.0, color, 0.0), TFPoint(1.0, color, 2 * alpha)))
    shape = (40, 44, 36)
    scene = Scene(volume=VolumeSpec(shape=shape, boundary="periodic"), render=RenderSpec(sampling_distance=0.3),
                  transfer_function=tf)
    volume = np.full(shape[::-1], 0.5, dtype=np.float32)
    camera = CameraSpec(azimuth=30, elevation=20, size=(40, 40))
    prepared = prepare(scene, volume)
    point = pipeline.render_frame(prepared, scene, camera).rgba
    segments = pipeline.render_frame(prepared, replace(scene, transfer_function=replace(
        tf, integration="preintegrated")), camera).rgba
    np.testing.assert_allclose(segments, point, rtol=2e-6, atol=1e-7)
    assert point[20, 20, 3] > 0.5


def test_the_scene_key():
    """transfer_function.integration: "auto" by default, "point" or "preintegrated" on request, nothing else; a
    gradient-weighted opacity is no function of the scalar, so no table can pre-integrate it ("auto" takes the
    point rule there)."""
    base = ('[volume]\nphantom = "marschner-lobb"\nshape = [8, 8, 8]\n[transfer_function]\n'
            'points = [{value = 0, opacity = 0}, {value = 1, opacity = 0.5}]\n')
    def parse(text):
        return parse_scene(tomllib.loads(text))

    assert parse(base).transfer_function.integration == "auto"
    assert parse(base + 'integration = "point"\n').transfer_function.integration == "point"
    assert parse(base + 'gradient_weight = [0, 1]\n').transfer_function.integration == "auto"
    assert parse(base + 'integration = "preintegrated"\n').transfer_function.integration == "preintegrated"

    with pytest.raises(SceneError, match=r'transfer_function.integration: unknown value \(got "segments"; '
                                         r'expected one of "auto", "point", "preintegrated"\)'):
        parse(base + 'integration = "segments"\n')
    with pytest.raises(SceneError, match=r"transfer_function.integration: preintegrated cannot weigh opacity by the "
                                         r"gradient \(got \"preintegrated\"; expected integration = \"point\" with "
                                         r"gradient_weight, or no gradient_weight\)"):
        parse(base + 'integration = "preintegrated"\ngradient_weight = [0, 1]\n')
    weighted = TransferFunction(points=peak().points, gradient_weight=(0.0, 1.0), integration="preintegrated")
    with pytest.raises(SceneError, match="preintegrated cannot weigh opacity by the gradient"):
        modes.new_accumulator("composite", (2, 2), np.dtype(np.float32), 0.5, weighted)


@pytest.mark.heavy
def test_pre_integrated_files_are_byte_identical_across_processes_and_thread_counts(tmp_path):
    """As tests/test_determinism.py checks the point rule: two processes with different BLAS and FFTW
    thread counts (and planners) write the same bytes."""
    outputs = []
    for run, env in enumerate(({"OPENBLAS_NUM_THREADS": "1", "FDRENDER_FFT_THREADS": "2"},
                               {"OPENBLAS_NUM_THREADS": "2", "FDRENDER_FFT_THREADS": "1",
                                "FDRENDER_FFTW_PLANNER": "FFTW_MEASURE"})):
        full = {**os.environ, "PYTHONPATH": str(REPO), **env}
        if "FDRENDER_FFTW_PLANNER" not in env:
            full.pop("FDRENDER_FFTW_PLANNER", None)
        out = tmp_path / f"run{run}" / "shaded.exr"
        done = subprocess.run([sys.executable, "-c", "from fdrender.cli import cli; cli()", "render",
                               str(REPO / "scenes" / "marschner_lobb.toml"), "-q", "--deterministic",
                               "--set", 'transfer_function.integration="preintegrated"',
                               "--set", "render.shading=true", "-o", str(out)],
                              check=False, cwd=tmp_path, env=full, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        outputs.append(out.read_bytes())
    assert outputs[0] == outputs[1]


TWO_LIGHTS = LightingSpec(ambient=0.15, diffuse=0.6, specular=0.4, shininess=20.0,
                          lights=(LightSpec(direction=(1.0, 0.5, 0.2)), LightSpec(direction=(-1.0, 0.3, -0.4),
                                                                                   color=(1.0, 0.8, 0.6))))


def segment_windows(dtype, gradient_dtype, count=10, seed=3):
    """Slice windows of samples around a sharp peak: invisible runs on both sides (ends below and above the
    peak's support, which the kernel skips), segments across the peak, equal ends, exact points; gradients (some
    zero: flat); paths uniform, or per pixel with zeros (a crop's cut, where the next sample starts a new ray)."""
    rng = np.random.default_rng(seed)
    shape = (26, 29)
    base = rng.uniform(0.3, 0.7, shape)
    windows = []
    for s in range(count):
        values = base + rng.normal(0, 0.1, shape)
        values[:, :5] = rng.choice([-0.1, 0.2, 0.45, 0.5, 0.55, 1.1], (shape[0], 5))
        values[::6] = base[::6]  # equal ends from the second window on
        gradient = rng.normal(0, 0.5, (3,) + shape)
        gradient[:, rng.uniform(size=shape) < 0.05] = 0
        weights = 1.0 if s % 3 else np.where(rng.uniform(size=shape) < 0.2, 0.0, rng.uniform(0.2, 1, shape))
        windows.append((values.astype(dtype), gradient.astype(gradient_dtype or dtype), weights))
    return windows


def segments_accumulated(compiled, windows, dtype, lights, cut):
    tf = peak(half_width=0.05, opacity=0.9)
    acc = modes.new_accumulator("composite", (30, 34), np.dtype(dtype), 0.5, tf, compiled, lights=lights, cut=cut)
    for values, gradient, weights in windows:
        modes.accumulate(acc, values, slice(3, 29), slice(4, 33), weights, gradient)
    return acc


@pytest.mark.parametrize("dtype, gradient_dtype", [(np.float32, None), (np.float64, None), (np.float32, np.float64)])
@pytest.mark.parametrize("shading", [False, True])
@pytest.mark.parametrize("cut", [False, True])
def test_the_compiled_segments_are_numpys_to_a_tolerance(dtype, gradient_dtype, shading, cut):
    """kernels.composite_segments (classification, shading with the middle normal, blend, the rays' previous
    samples) against numpy's formulas over ten windows. The kernel's log, expm1 and log1p are numba's, not numpy's
    SIMD ones, its linear interpolation of 1 - alpha_tf rounds differently from np.interp's, and its normals are
    scalar products where numpy's go through BLAS: measured 7e-16 apart in float64, the same bits in float32; the
    bound is a few units of the last bit. The rays' previous samples and gradients are copies: the same bits."""
    lights = optics.frame_lights(TWO_LIGHTS, np.array([0.2, 0.3, -0.93]) / np.linalg.norm([0.2, 0.3, -0.93]))
    windows = segment_windows(dtype, gradient_dtype)
    reference = segments_accumulated(False, windows, dtype, lights if shading else None, cut)
    compiled = segments_accumulated(True, windows, dtype, lights if shading else None, cut)
    inside = reference.transmittance[3:29, 4:33]
    assert 0.05 < np.median(inside) < 0.95 and inside.min() < 0.05  # translucent, some rays nearly opaque
    assert np.isnan(reference.value[3:29, 4:33]).any() == cut
    tolerance = 4 * np.finfo(dtype).eps
    np.testing.assert_allclose(compiled.color, reference.color, rtol=tolerance, atol=tolerance)
    np.testing.assert_allclose(compiled.transmittance, reference.transmittance, rtol=tolerance, atol=tolerance)
    np.testing.assert_array_equal(compiled.value, reference.value)
    if shading:
        np.testing.assert_array_equal(compiled.gradient, reference.gradient)


@pytest.mark.parametrize("shading", [False, True])
def test_compiled_and_numpy_frames_agree(shading):
    """The frame through the kernel against the frame through numpy's formulas: measured the same bits here
    (float32), asserted within 1e-6, as the kernel does not promise numpy's rounding."""
    scene, volume = blob_scene(shading)
    camera = CameraSpec(azimuth=30, elevation=20, zoom=2)
    prepared = prepare(scene, volume)
    frames = []
    for compiled in (False, True):
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(modes, "new_accumulator", _with_compiled(modes.new_accumulator, compiled))
            frames.append(pipeline.render_frame(prepared, scene, camera).rgba)
    np.testing.assert_allclose(frames[1], frames[0], rtol=0, atol=1e-6)
    assert frames[0][..., 3].max() > 0.5


def _with_compiled(new_accumulator, compiled):
    def new(*args, **kwargs):
        kwargs["compiled"] = compiled
        return new_accumulator(*args, **kwargs)

    return new


# The CI example's first frame's hash as its golden recorded it before transfer_function.integration existed
# (examples/ci, point-sampled then).
CI_HASH_BEFORE_THE_KEY = "f1af45bacd684a89039e4272fb5d563c41ad68e22b19928f058cea01e665e6ff"


def test_the_scene_hash_of_point_integration_is_the_hash_before_the_key():
    """Output files record the scene's hash (resume, goldens): an explicit "point" hashes as the scene did before
    transfer_function.integration existed; "auto", the default, and "preintegrated" hash differently, as their
    frames may differ; outside composite the key changes nothing and is not hashed."""
    from fdrender.io import image, provenance
    from fdrender.run.load import load_scene

    example = REPO / "examples" / "ci"
    scene = load_scene(example / "scene.toml")
    assert scene.transfer_function.integration == "auto"
    recorded = image.read_image(example / "golden" / "scene.exr")[2]["fdrender:scene_hash"]
    assert provenance.scene_hash(scene, scene.frame_camera(0)) == recorded != CI_HASH_BEFORE_THE_KEY
    hashes = {}
    for integration in ("point", "preintegrated"):
        changed = replace(scene, transfer_function=replace(scene.transfer_function, integration=integration))
        hashes[integration] = provenance.scene_hash(changed, changed.frame_camera(0))
    assert hashes["point"] == CI_HASH_BEFORE_THE_KEY
    assert len({recorded, *hashes.values()}) == 3
    for integration in ("auto", "point"):
        mip = replace(scene, render=replace(scene.render, mode="mip"),
                      transfer_function=replace(scene.transfer_function, integration=integration))
        hashes[integration] = provenance.scene_hash(mip, mip.frame_camera(0))
    assert hashes["auto"] == hashes["point"]
