"""Slab-wise rendering: peak memory follows the budget, the images do not."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fdrender.io import phantoms
from fdrender.renderer import pipeline
from fdrender.run.prepare import prepare
from fdrender.scene import CameraSpec, RenderSpec, Scene, TFPoint, TransferFunction, VolumeSpec

SHAPE = (24, 20, 28)
TF = TransferFunction(points=(TFPoint(0.0, (0.2, 0.4, 1.0), 0.0), TFPoint(0.5, (1.0, 0.6, 0.2), 0.3),
                              TFPoint(1.0, (1.0, 1.0, 1.0), 0.8)))


def passes_of(prepared, scene, camera) -> list[int]:
    """How many slices each pass over the spectrum resamples under this budget."""
    seen = [0]
    pipeline.render_frame(prepared, scene, camera, progress=lambda done, total: seen.append(done))
    return np.diff(seen).tolist()


# iso and shaded composite add the gradient streams: the k-derivative is a second k-resampling
RENDERS = {"composite": {}, "xray": {}, "mip": {}, "iso": {"iso_value": 0.5},
           "shaded": {"mode": "composite", "shading": True}}


def test_the_passes_start_with_one_chunk_and_double():
    """_slabs, by hand: 630 slices that all fit one pass go 32, 64, 128, 256 and the 150 left; a budget of 96 goes
    32, 64, then 96 a pass; passes never smaller than one slice, and each starts on a chunk."""
    assert pipeline._slabs(630, 630, 32) == [(0, 32), (32, 96), (96, 224), (224, 480), (480, 630)]
    assert pipeline._slabs(300, 96, 32) == [(0, 32), (32, 96), (96, 192), (192, 288), (288, 300)]
    assert pipeline._slabs(3, 1, 32) == [(0, 1), (1, 2), (2, 3)]


@pytest.mark.parametrize("render", list(RENDERS))
@pytest.mark.parametrize("angles", [(30, 20), (100, -40), (0, 90)])  # k = x, y and z
@pytest.mark.parametrize("grid_ffts", [False, True])
def test_images_are_identical_at_three_budgets(render, angles, grid_ffts, monkeypatch):
    """Budgets for 1, about 12 and all slices per pass give bit-identical frames and AOVs in every mode and for k
    along x, y and z: the memory limit changes how much is resampled at once, not the picture. So too where the
    slices are a grid of FFTs (fourier.grid_length; here from 16 samples), whose samples the smaller budgets do not
    keep between passes."""
    if grid_ffts:
        monkeypatch.setattr(pipeline.fourier, "GRID_FFT_MIN_LENGTH", 16)
    volume = phantoms.gaussian_blobs(SHAPE, (1, 1, 1), [((0, 0, 0), 3.0, 1.0), ((3, -2, 4), 2.5, 0.6)])
    options = {"mode": render, **RENDERS[render]}
    scene = Scene(volume=VolumeSpec(shape=SHAPE), render=RenderSpec(sampling_distance=0.5, **options),
                  transfer_function=TF)
    camera = CameraSpec(azimuth=angles[0], elevation=angles[1], zoom=2)
    frames, slabs = [], []
    reference = prepare(scene, volume)
    plan = pipeline.plan_view(reference, scene, camera)
    padded_k = reference.spectrum.padded_shape[2 - plan.fact.k]
    assert (pipeline.fourier._grid_period(padded_k, plan.dk) is not None) == grid_ffts
    for extra in (1, 12, 10**6):  # room for about 1, 12 and all of the slices beyond the fixed costs
        fixed, per_slice = pipeline.slab_costs(reference, scene, plan)
        prepared = prepare(scene, volume, memory_limit=fixed + extra * per_slice)
        slabs.append(passes_of(prepared, scene, camera))
        frames.append(pipeline.render_frame(prepared, scene, camera))
    # one slice a pass; about 12; as many as a pass may hold (the first pass one grid chunk, each next twice the last)
    chunk = pipeline.methods.get("fourier").resample_chunk(reference.spectrum.padded_shape[2 - plan.fact.k])
    assert set(slabs[0]) == {1} and 1 < max(slabs[1]) < len(plan.positions) and sum(slabs[1]) == len(plan.positions)
    assert slabs[2] == [chunk, len(plan.positions) - chunk]
    for frame in frames[1:]:
        np.testing.assert_array_equal(frame.rgba, frames[0].rgba)
        assert frame.aovs.keys() == frames[0].aovs.keys()
        for name in frame.aovs:  # iso: Z and N.X, N.Y, N.Z
            np.testing.assert_array_equal(frame.aovs[name], frames[0].aovs[name])
    assert frames[0].rgba[..., 3].max() > 0.5  # something is drawn: the comparison is not of empty images
    if render == "iso":
        assert set(frames[0].aovs) == {"Z", "N.X", "N.Y", "N.Z"}


def test_passes_shorter_than_a_chirp_z_chunk_grow_to_one_where_the_limit_holds_it(monkeypatch):
    """A chirp-z chunk is computed whole for every pass that asks for part of it, so where view.SLAB_BYTES holds
    fewer slices than a chunk, each pass is one chunk if the memory limit holds that, and the frame is the same
    bits; under a limit that does not, the passes stay as short as it has them. (The chirp-z transform serves
    axes from fourier.CZT_MIN_LENGTH on: lowered here, so that this small volume takes it.)"""
    monkeypatch.setattr(pipeline.fourier, "CZT_MIN_LENGTH", 16)
    volume = phantoms.gaussian_blobs(SHAPE, (1, 1, 1), [((0, 0, 0), 3.0, 1.0), ((3, -2, 4), 2.5, 0.6)])
    scene = Scene(volume=VolumeSpec(shape=SHAPE), render=RenderSpec(sampling_distance=0.25), transfer_function=TF)
    camera = CameraSpec(azimuth=30, elevation=20, zoom=2)
    reference = prepare(scene, volume)
    plan = pipeline.plan_view(reference, scene, camera)
    fixed, per_slice = pipeline.slab_costs(reference, scene, plan)
    chunk = pipeline.methods.get("fourier").resample_chunk(reference.spectrum.padded_shape[2 - plan.fact.k])
    total = len(plan.positions)
    assert 3 < chunk < total // 3  # several chunks, and the passes below (3 slices) are shorter than one
    whole = pipeline.render_frame(reference, scene, camera)
    monkeypatch.setattr(pipeline.view, "SLAB_BYTES", 3 * per_slice)
    grown = passes_of(reference, scene, camera)
    assert grown == [chunk] * (total // chunk) + ([total % chunk] if total % chunk else [])
    tight = prepare(scene, volume, memory_limit=fixed + 3 * per_slice)
    assert set(passes_of(tight, scene, camera)[:-1]) == {3}
    for prepared in (reference, tight):
        np.testing.assert_array_equal(pipeline.render_frame(prepared, scene, camera).rgba, whole.rgba)


def test_a_mapped_spectrum_keeps_its_lines_along_k_where_the_limit_leaves_room(tmp_path, monkeypatch):
    """The spectrum's lines along k, which each pass over the spectrum would transform again, are kept for a mapped
    spectrum (the cache's) as for one in memory, where the memory limit leaves room for them beyond the slab: one
    transform of the lines a frame, against one a pass under a tight limit, and the same bits."""
    from fdrender.io.cache import SpectrumCache  # noqa: PLC0415

    volume = phantoms.gaussian_blobs(SHAPE, (1, 1, 1), [((0, 0, 0), 3.0, 1.0), ((3, -2, 4), 2.5, 0.6)])
    scene = Scene(volume=VolumeSpec(shape=SHAPE), render=RenderSpec(sampling_distance=0.25), transfer_function=TF)
    camera = CameraSpec(azimuth=30, elevation=20, zoom=2)
    transforms = [0]
    blocks = pipeline.fourier._line_blocks

    def counted(*args):
        transforms[0] += 1
        return blocks(*args)

    monkeypatch.setattr(pipeline.fourier, "_line_blocks", counted)
    frames, counts = [], []
    for room in (10**6, 3):  # slices beyond the fixed costs: the lines fit, then they do not
        mapped = prepare(scene, volume, cache=SpectrumCache(tmp_path / str(room)))
        assert isinstance(mapped.spectrum.data, np.memmap)
        fixed, per_slice = pipeline.slab_costs(mapped, scene, pipeline.plan_view(mapped, scene, camera))
        mapped = prepare(scene, volume, cache=SpectrumCache(tmp_path / str(room)),
                         memory_limit=fixed + room * per_slice)
        transforms[0] = 0
        passes = len(passes_of(mapped, scene, camera))
        counts.append((transforms[0], passes))
        frames.append(pipeline.render_frame(mapped, scene, camera).rgba)
    (kept, passes_kept), (streamed, passes_streamed) = counts
    assert kept == 1 < passes_kept and streamed == passes_streamed > 1
    np.testing.assert_array_equal(frames[0], frames[1])


@pytest.mark.parametrize("rows_i, rows_j", [
    (np.arange(3, 9), np.arange(0, 11)),  # one run each: basic slices, a view
    (np.arange(9, 15) % 12, np.arange(2, 7)),  # i wraps around the period
    (np.arange(4, 8), np.arange(8, 14) % 11),  # j wraps
    (np.arange(10, 13) % 12, np.arange(9, 13) % 11),  # both wrap
    (np.array([5]), np.array([0])),
])
def test_window_taps_take_what_the_index_arrays_take(rows_i, rows_j):
    """A window's samples as slices where its rows are one run, index arrays where they wrap: the same values."""
    zoomed = np.arange(12 * 11, dtype=np.float32).reshape(12, 11)
    np.testing.assert_array_equal(zoomed[pipeline._taps(rows_i, rows_j)], zoomed[np.ix_(rows_i, rows_j)])
    assert np.shares_memory(zoomed[pipeline._taps(rows_i, rows_j)], zoomed) == (
        np.all(np.diff(rows_i) == 1) and np.all(np.diff(rows_j) == 1))


def test_frames_rendered_from_threads_at_once_are_the_frames_rendered_in_turn():
    """FFTW's plans and their buffers are the process's: frames asked for from several threads at once
    (a dask worker with two threads) render one at a time, and come out as rendered in turn."""
    import concurrent.futures

    from fdrender.io import volume as volume_module
    from fdrender.run.load import load_scene

    scene = load_scene(Path(__file__).parent.parent / "scenes" / "marschner_lobb.toml", ["camera.zoom=2"])
    prepared = prepare(scene, volume_module.load_volume(scene.volume))
    cameras = [replace(scene.camera, azimuth=azimuth) for azimuth in (0, 35, 70, 125)]
    in_turn = [pipeline.render_frame(prepared, scene, camera).rgba for camera in cameras]
    with concurrent.futures.ThreadPoolExecutor(max_workers=4) as pool:
        at_once = list(pool.map(lambda camera: pipeline.render_frame(prepared, scene, camera).rgba, cameras))
    for a, b in zip(at_once, in_turn, strict=True):
        np.testing.assert_array_equal(a, b)


def test_an_error_in_the_compositing_thread_reaches_the_caller_and_leaves_no_thread(monkeypatch):
    """An exception raised in the compositing thread at slice 20 propagates to render_frame's caller with its
    message, and no fdrender-composite thread is left running."""
    import threading

    from fdrender.renderer import modes

    scene = Scene(volume=VolumeSpec(shape=(24, 24, 24), boundary="periodic"),
                  render=RenderSpec(mode="composite", sampling_distance=0.5),
                  transfer_function=TransferFunction(points=(TFPoint(0.0, (1, 1, 1), 0.1), TFPoint(1.0, (1, 1, 1), 0.1))))
    prepared = prepare(scene, np.full((24, 24, 24), 0.5, np.float32))
    calls = {"n": 0}
    real_accumulate = modes.accumulate

    def failing(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 20:
            raise MemoryError("no room for slice 20")
        return real_accumulate(*args, **kwargs)

    monkeypatch.setattr(modes, "accumulate", failing)
    with pytest.raises(MemoryError, match="no room for slice 20"):
        pipeline.render_frame(prepared, scene, CameraSpec(azimuth=30, elevation=20, size=(16, 16)))
    assert not [t for t in threading.enumerate() if t.name.startswith("fdrender-composite")]


def test_early_termination_in_the_compositing_thread_changes_no_bit(monkeypatch):
    """An opaque volume finishes the image before its last batches (the batches still queued then find it finished
    and add nothing, and no more are made); compositing every slice instead (nothing ever finished) adds colour x 0
    and gives the same bits."""
    from fdrender.renderer import modes

    scene = Scene(volume=VolumeSpec(shape=(32, 32, 32), boundary="periodic"),
                  render=RenderSpec(mode="composite", sampling_distance=0.25),
                  transfer_function=TransferFunction(points=(TFPoint(0.0, (1, 0.5, 0.2), 0.999), TFPoint(1.0, (1, 0.5, 0.2), 0.999))))
    volume = np.random.default_rng(5).random((32, 32, 32)).astype(np.float32)
    prepared = prepare(scene, volume)
    camera = CameraSpec(azimuth=30, elevation=20, size=(8, 8))  # central rays, all through the thick middle
    found = []  # what each batch found: True, the image finished before it
    real_finished = modes.finished

    def counted(acc, region):
        found.append(real_finished(acc, region))
        return found[-1]

    monkeypatch.setattr(modes, "finished", counted)
    early = pipeline.render_frame(prepared, scene, camera).rgba
    monkeypatch.setattr(modes, "finished", lambda acc, region: False)
    every = pipeline.render_frame(prepared, scene, camera).rgba
    plan = pipeline.plan_view(prepared, scene, camera)
    finished_at = found.index(True)  # it did stop early: the batches from here on added nothing
    assert finished_at < len(plan.positions) / 8 and all(found[finished_at:])
    np.testing.assert_array_equal(early, every)


@pytest.mark.parametrize("angles", [(30, 20), (100, -40), (0, 90)])
def test_a_grid_of_ffts_samples_the_rays_at_most_as_far_apart_as_asked(angles, monkeypatch):
    """Where the slices are a grid of FFTs, the plan's spacing along k is n / M for the padded axis's n (M from
    fourier.grid_length), so its sampling distance is at most the scene's and within 4.5 % of it (the largest gap
    between 11-smooth lengths from 128 on); the composite frame agrees with the one that samples the same positions
    by the matrix product to float32's rounding."""
    monkeypatch.setattr(pipeline.fourier, "GRID_FFT_MIN_LENGTH", 16)
    volume = phantoms.gaussian_blobs(SHAPE, (1, 1, 1), [((0, 0, 0), 3.0, 1.0), ((3, -2, 4), 2.5, 0.6)])
    scene = Scene(volume=VolumeSpec(shape=SHAPE), render=RenderSpec(sampling_distance=0.5, mode="composite"),
                  transfer_function=TF)
    camera = CameraSpec(azimuth=angles[0], elevation=angles[1], zoom=2)
    prepared = prepare(scene, volume)
    plan = pipeline.plan_view(prepared, scene, camera)
    n = prepared.spectrum.padded_shape[2 - plan.fact.k]
    length = pipeline.fourier.grid_length(n, 0.5 / plan.fact.step_length)
    assert plan.dk == pytest.approx(n / length, rel=1e-12)
    assert 0.5 / 1.045 <= plan.sampling_distance <= 0.5
    by_ffts = pipeline.render_frame(prepared, scene, camera).rgba
    monkeypatch.setattr(pipeline.fourier, "_grid_period", lambda n, step: None)  # the product, at the same positions
    by_product = pipeline.render_frame(prepared, scene, camera).rgba
    assert not np.array_equal(by_ffts, by_product)
    np.testing.assert_allclose(by_ffts, by_product, rtol=0, atol=2e-6)


def test_no_grid_of_ffts_where_its_samples_could_not_be_kept(monkeypatch):
    """The FFT grid is planned only where one stream's M samples fit fourier.GRID_SAMPLES_BYTES, so that a frame
    makes its FFTs once, not once a pass: above that (a 384^3 volume's spectrum already) the slices keep the scene's
    exact spacing and the matrix product."""
    monkeypatch.setattr(pipeline.fourier, "GRID_FFT_MIN_LENGTH", 16)
    volume = phantoms.gaussian_blobs(SHAPE, (1, 1, 1), [((0, 0, 0), 3.0, 1.0)])
    scene = Scene(volume=VolumeSpec(shape=SHAPE), render=RenderSpec(sampling_distance=0.5), transfer_function=TF)
    camera = CameraSpec(azimuth=30, elevation=20)
    prepared = prepare(scene, volume)
    assert pipeline.plan_view(prepared, scene, camera).sampling_distance < 0.5
    monkeypatch.setattr(pipeline.fourier, "GRID_SAMPLES_BYTES", 1000)
    assert pipeline.plan_view(prepared, scene, camera).sampling_distance == pytest.approx(0.5, rel=1e-12)
