"""Deterministic mode: the same bits whatever the process, its threads and its FFT planner.

Separate processes give byte-identical EXR and PNG files whatever the thread and planner environment, and
the choices inside one process do not change the bits."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fdrender.backend import determinism, fft
from fdrender.io import volume
from fdrender.renderer import modes, pipeline
from fdrender.run.load import load_scene
from fdrender.run.prepare import prepare
from fdrender.scene import RenderSpec, Scene, VolumeSpec

REPO = Path(__file__).parent.parent
DEFAULT_SCENE = REPO / "scenes" / "marschner_lobb.toml"
# k = y of length 200: the k-resampling is a matrix product whose OpenBLAS result depends on the thread
# count (measured outside deterministic mode: 1 against 2 threads, RMS 7.9e-7, max 2.3e-5 of values up
# to 106; identical in deterministic mode)
THIN_SCENE = """\
[volume]
phantom = "marschner-lobb"
shape = [32, 200, 32]
boundary = "periodic"

[camera]
azimuth = 80
elevation = 5

[render]
mode = "xray"
"""
ENVIRONMENTS = (
    {"OPENBLAS_NUM_THREADS": "1", "FDRENDER_FFT_THREADS": "2"},
    {"OPENBLAS_NUM_THREADS": "2", "FDRENDER_FFT_THREADS": "1", "FDRENDER_FFTW_PLANNER": "FFTW_MEASURE"},
)


def render_in_process(args, env, cwd):
    full = {**os.environ, "PYTHONPATH": str(REPO), **env}
    full.pop("FDRENDER_FFTW_PLANNER", None) if "FDRENDER_FFTW_PLANNER" not in env else None
    done = subprocess.run([sys.executable, "-c", "from fdrender.cli import cli; cli()", *args], cwd=cwd, env=full,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr


@pytest.mark.heavy
def test_repeated_renders_are_byte_identical_files(tmp_path):
    """With --deterministic, separate processes under different BLAS and FFTW thread counts and planners write
    byte-identical files (a thin x-ray EXR, a shaded PNG, an iso EXR); outside deterministic mode the thread count
    alone was measured to change the thin x-ray's bits."""
    (tmp_path / "thin.toml").write_text(THIN_SCENE)
    outputs = []
    for run, env in enumerate(ENVIRONMENTS):
        folder = tmp_path / f"run{run}"
        render_in_process(["render", "thin.toml", "-q", "--deterministic", "-o", f"{folder}/thin.exr"], env, tmp_path)
        render_in_process(["render", str(DEFAULT_SCENE), "-q", "--deterministic", "--set", "camera.zoom=2",
                           "--set", "render.shading=true", "-o", f"{folder}/shaded.png"], env, tmp_path)
        render_in_process(["render", str(DEFAULT_SCENE), "-q", "--deterministic", "--set", "camera.zoom=2",
                           "--set", 'render.mode="iso"', "--set", "render.iso_value=0.5", "-o", f"{folder}/iso.exr"],
                          env, tmp_path)
        outputs.append({p.name: p.read_bytes() for p in folder.iterdir()})
    assert sorted(outputs[0]) == ["iso.exr", "shaded.png", "thin.exr"]
    for name in outputs[0]:
        assert outputs[0][name] == outputs[1][name], name


def test_estimate_plans_ignore_a_measuring_planners_wisdom():
    """Deterministic mode plans with FFTW_ESTIMATE and gives the same bits after measured wisdom for the size was
    left in the process, then puts the previous planner back."""
    spectra = np.random.default_rng(0).standard_normal((8, 180, 91)).astype(np.complex64)
    # copies: a c2r transform may overwrite an input it can use in place
    with determinism.deterministic():
        fresh = fft.irfft2(spectra.copy(), (180, 180)).copy()
    previous = fft.pin_planner("FFTW_MEASURE")
    try:
        fft.irfft2(spectra.copy(), (180, 180))  # leaves measured wisdom for this size in the process
    finally:
        fft.pin_planner(previous)
    with determinism.deterministic():
        again = fft.irfft2(spectra.copy(), (180, 180))
        assert fft.PLANNER_EFFORT == "FFTW_ESTIMATE"
    np.testing.assert_array_equal(again, fresh)
    assert fft.PLANNER_EFFORT == previous


@pytest.mark.filterwarnings("ignore:.*ignored with render.mode")
@pytest.mark.parametrize("overrides", [["render.shading=true"], ['render.mode="iso"', "render.iso_value=0.5"],
                                       ["camera.elevation=90", "camera.roll=30"]])
def test_numpy_and_compiled_compositing_give_the_same_bits(overrides, monkeypatch):
    """Shaded, iso and top-down frames of the default scene are bit-identical whether numpy or the compiled kernels
    composite them: which one runs depends on the process's history, so the bits must not."""
    # which one runs depends on the process's history (sample counts), so they must agree to the bit
    scene = load_scene(DEFAULT_SCENE, ["camera.zoom=2", *overrides])
    prepared = prepare(scene, volume.load_volume(scene.volume))
    frames = []
    for compiled in (False, True):
        monkeypatch.setattr(modes, "kernels_pay", lambda acc, samples, compiled=compiled: compiled)
        frames.append(pipeline.render_frame(prepared, scene, scene.frame_camera(0)))
    np.testing.assert_array_equal(frames[0].rgba, frames[1].rgba)
    for name in frames[0].aovs:
        np.testing.assert_array_equal(frames[0].aovs[name], frames[1].aovs[name])


@pytest.mark.filterwarnings("ignore:.*ignored with render.mode")
@pytest.mark.parametrize("overrides, on_final_rays", [([], False), (["render.shading=true"], False),
                                                      (["render.shading=true", 'render.gradients="slice"'], False),
                                                      (["render.shading=true"], True)])
def test_windows_composited_in_pieces_give_the_same_bits(overrides, on_final_rays, monkeypatch):
    """The compiled kernels composite a window in two pieces of rows that the frame's own thread may take while it
    waits (modes.in_parts; the difference gradients and the sampling on the final rays too): frames of the default
    scene, unshaded and shaded with either kind of gradient, and shaded on its final rays, are bit-identical in one
    piece or in two, whoever runs which."""
    from fdrender.renderer import final_rays

    scene = load_scene(DEFAULT_SCENE, ["camera.zoom=2", *overrides])
    prepared = prepare(scene, volume.load_volume(scene.volume))
    monkeypatch.setattr(modes, "kernels_pay", lambda acc, samples: True)
    monkeypatch.setattr(final_rays, "SHARP", -1.0 if on_final_rays else np.inf)  # every frame sharp, or none
    plan = pipeline.frame_plan(prepared, scene, scene.frame_camera(0))
    assert final_rays.chosen(prepared, scene, plan) == on_final_rays
    frames = []
    for rows in (10**9, 2):  # never split, and every window of two rows or more
        monkeypatch.setattr(modes, "SHARED_ROWS", rows)
        frames.append(pipeline.render_frame(prepared, scene, scene.frame_camera(0)))
    np.testing.assert_array_equal(frames[0].rgba, frames[1].rgba)
    assert frames[0].rgba[..., 3].max() > 0.1


def test_a_waiting_caller_takes_the_workers_pieces_and_errors_come_back():
    """_Compositor: while the caller waits for a batch, it runs the pieces the worker offers (here the worker's own
    piece waits until the offered one has run, in another thread: the caller's); an error in a piece is raised by
    the caller's next wait, and no piece stays offered."""
    import threading

    ran = {}

    def batch(fail):
        offered_done = threading.Event()

        def mine():
            assert offered_done.wait(10), "the waiting caller did not take the offered piece"
            ran["mine"] = threading.current_thread().name

        def offered():
            ran["offered"] = threading.current_thread().name
            offered_done.set()
            if fail:
                raise ValueError("a piece failed")

        modes.in_parts(mine, offered)
        return True

    caller = threading.current_thread().name
    with pipeline._Compositor(batch, queued=1) as compositor:
        compositor.submit(False)
        compositor.submit(True)  # one may wait: this waits for the first batch, taking its offered piece
        assert ran == {"mine": ran["mine"], "offered": caller} and ran["mine"] != caller
        with pytest.raises(ValueError, match="a piece failed"):
            compositor._wait()
        assert not compositor._offered
    modes.in_parts(lambda: ran.update(alone=1), lambda: ran.update(alone=2))  # outside a compositor: in order
    assert ran["alone"] == 2


def test_queued_batches_are_composited_in_order_while_the_caller_goes_on():
    """_Compositor(queued=3): three batches are submitted while the first is still compositing (the caller does not
    wait), the fourth waits for the oldest; they are composited in submission order, `oldest` names the first slice
    of the oldest not yet done, and leaving the block waits for them all."""
    import threading

    release, order = threading.Event(), []

    def batch(first):
        if first == 0:
            assert release.wait(10), "the first batch was never released"
        order.append(first)
        return True

    with pipeline._Compositor(batch, queued=3) as compositor:
        for first in (0, 8, 16):
            compositor.submit(first)
        assert order == [] and compositor.oldest() == 0  # three submitted, none done: the caller went on
        release.set()
        compositor.submit(24)  # the fourth waits for the first
        assert order[0] == 0
    assert order == [0, 8, 16, 24] and compositor.oldest() is None


def test_queued_batches_follow_the_memory_left():
    """queued_batches: one where nothing is left beyond the budget slab_costs counts, one more per batch of zoomed
    streams the memory left holds, QUEUED_BATCHES at most."""
    scene = Scene(volume=VolumeSpec(shape=(16, 16, 16)), render=RenderSpec(sampling_distance=0.5))
    prepared = prepare(scene, np.zeros((16, 16, 16), dtype=np.float32))
    plan = pipeline.frame_plan(prepared, scene, scene.camera)
    grid_i, grid_j = plan.grids
    batch = 8 * 4 * grid_i.m * grid_j.m  # SLICES_PER_CALL float32 value slices: one stream unshaded
    assert pipeline.queued_batches(scene, plan, 0) == 1
    assert pipeline.queued_batches(scene, plan, 2 * batch) == 3
    assert pipeline.queued_batches(scene, plan, 10**12) == pipeline.QUEUED_BATCHES


def test_blas_thread_limit_caps_and_never_raises_the_count():
    """blas_thread_limit(1) sets BLAS to one thread and restores the count after; inside deterministic mode a higher
    limit never raises the one thread."""
    from threadpoolctl import threadpool_info

    def blas_threads():
        return {lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"}

    before = blas_threads()
    with determinism.blas_thread_limit(1):
        assert blas_threads() == {1}
    assert blas_threads() == before
    with determinism.deterministic(), determinism.blas_thread_limit(64):  # deterministic mode's one stays one
        assert blas_threads() == {1}
