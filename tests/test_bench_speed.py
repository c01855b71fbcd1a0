"""The speed benchmark's pieces (bench/speed.py) on tiny scenes: sizes, stage timers, lower bound, report.

No timing is asserted: only that the numbers are there and hang together."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

import speed  # noqa: E402

from fdrender.backend import fft
from fdrender.renderer import modes, pipeline  # noqa: E402
from fdrender.renderer import warp as warp_module  # noqa: E402


@pytest.mark.parametrize("name, n, size, zoom, sampling, mode, shading", [
    ("S1", 128, 256, 2, 0.25, "composite", False),
    ("S2", 256, 512, 2, 0.5, "composite", True),
    ("S3", 128, 1024, 8, 0.1, "iso", True),
])
def test_scenes_have_the_issue_sizes(name, n, size, zoom, sampling, mode, shading):
    """S1-S3 are the scenes the speed targets are quoted for: volume size, image size, zoom, sampling distance, mode,
    shading and method as listed by hand, so the benchmark measures what its report claims."""
    spec = speed.SCENES[name]
    scene = spec.scene()
    assert (spec.n, scene.camera.size, scene.camera.zoom) == (n, (size, size), zoom)
    assert (scene.render.sampling_distance, scene.render.mode, scene.render.shading) == (sampling, mode, shading)
    assert scene.render.method == "fourier"
    if mode == "iso":
        assert scene.render.iso_value == 0.5
    else:
        assert len(scene.transfer_function.points) >= 2


def test_the_ct_scene_is_the_scene_file_at_the_bench_settings(tmp_path):
    """The real-data scene renders scenes/ct_head_bone.toml at 512², sampling 0.5, shaded with its ct-bone points,
    and hands VTK the same points and the volume with what the crop box and clip planes cut away set to air, so
    both frames show the same skull (and not the head holder)."""
    spec = speed.SCENES["CT"]
    if not (spec.path.parent.parent / "data" / "Cranium.inv3").exists():  # the scene's volume.path
        pytest.skip("data/Cranium.inv3 missing: run `make data`")
    scene = spec.scene()
    assert (scene.camera.size, scene.render.sampling_distance, scene.render.shading) == ((512, 512), 0.5, True)
    assert scene.render.method == "fourier" and scene.render.mode == "composite"
    assert spec.vtk_points() == [(p.value, p.color, p.opacity) for p in scene.transfer_function.points]
    assert spec.vtk_points()[0][0] == 150.0 and spec.spacing == scene.volume.spacing
    volume, masked = spec.volume(tmp_path), spec.vtk_volume(tmp_path)
    cut = masked != volume
    assert np.all(masked[cut] == -1000) and 0.05 < cut.mean() < 0.6
    assert masked[54, 128, 128] == volume[54, 128, 128]  # the middle of the head is kept


def test_volumes_are_cubes_of_the_asked_size(tmp_path):
    """The scene builders return cubes of the asked size (S1 at 128³; S2's float32 blobs at a smaller n, peak above
    0.3), so the tests' small n builds the same kind of volume as the benchmark."""
    assert speed.SCENES["S1"].volume(tmp_path).shape == (128, 128, 128)
    blobs = speed.SCENES["S2"].volume(tmp_path, n=24)  # 256³ by default; the builder is the same
    assert blobs.shape == (24, 24, 24) and blobs.dtype == np.float32 and blobs.max() > 0.3


class _Clock:
    """A perf_counter that moves only when told: the timers' arithmetic, without timing anything."""

    def __init__(self):
        self.now = 0.0

    def perf_counter(self):
        return self.now


def test_nested_stages_are_exclusive(monkeypatch):
    """With a clock that moves only when told, a stage nested in another is taken out of the outer one's time (3 s
    each, not 6 s and 3 s), so the stages add up to the frame without overlap."""
    clock = _Clock()
    monkeypatch.setattr(speed, "time", clock)
    timer = speed.StageTimer()

    def inner():
        clock.now += 3.0

    wrapped_inner = timer.wrap("2D inverse FFTs", inner)

    def outer():
        clock.now += 1.0
        wrapped_inner()
        clock.now += 2.0

    timer.wrap("phase/zoom", outer)()
    assert dict(timer.seconds) == {"phase/zoom": 3.0, "2D inverse FFTs": 3.0}


def test_instrumented_restores_the_library():
    """instrumented() installs timed wrappers while open and afterwards puts back every function it patched (compared
    by identity), so a benchmark leaves the library as it found it."""
    before = [getattr(m, n) for m, n, _ in speed._PATCHES] + [fft.irfft2]
    originals = (warp_module.warp_surface, warp_module.warp, modes.accumulate, pipeline._Compositor._wait)
    with speed.instrumented(speed.StageTimer()):
        assert fft.irfft2 is not before[-1] and warp_module.warp is not originals[1]
        assert pipeline._Compositor._wait is not originals[3]
    assert [getattr(m, n) for m, n, _ in speed._PATCHES] + [fft.irfft2] == before
    assert (warp_module.warp_surface, warp_module.warp, modes.accumulate, pipeline._Compositor._wait) == originals


@pytest.mark.parametrize("name, n, size", [("S1", 20, 40), ("S3", 12, 48)])
def test_split_and_lower_bound_hang_together(tmp_path, name, n, size):
    """On tiny S1 and S3 orbits every timed stage is reached (above 0), the stages plus 'rest' add up to the frame's
    seconds, the overlapped compositing stays within the frame, and the FFT lower bound lies between 0 and the frame
    time."""
    result = speed.measure_fdrender(speed.SCENES[name], 2, tmp_path, n=n, size=size)
    assert len(result["frames"]) == len(result["stages"]) == len(result["lower_bounds"]) == 2
    for seconds, stages, bound, calls in zip(result["frames"], result["stages"], result["lower_bounds"],
                                             result["fft_calls"], strict=True):
        measured = [stages[s] for s in speed.STAGES]
        # every wrapped stage was reached (a missed patch reads 0), and together they stay within the frame
        assert all(t > 0 for t in measured), stages
        assert sum(measured) <= seconds and stages["rest"] == pytest.approx(seconds - sum(measured))
        assert sum(measured) + stages["rest"] == pytest.approx(seconds)
        # compositing runs beside them in the worker thread: reached, and within the frame
        assert all(0 < stages[s] < seconds for s in speed.OVERLAPPED), stages
        assert calls > 0 and 0 < bound < seconds
    assert result["first"] > 0 and result["peak_rss"] > 2**20


def test_lower_bound_counts_each_call_at_its_shape():
    """lower_bound sums count times per-call seconds per FFT shape (3 * 0.5 + 2 * 2.0 = 5.5, by hand), and
    fft_call_seconds measures a positive time for a shape."""
    small, large = ((8, 4, 3), "<c8", (4, 4)), ((8, 8, 5), "<c8", (8, 8))
    assert speed.lower_bound({small: 3, large: 2}, {small: 0.5, large: 2.0}) == 5.5
    per_call = speed.fft_call_seconds([small], repeats=2)
    assert per_call[small] > 0


def test_report_says_when_vtk_is_not_available():
    """From fixed numbers the report says VTK was not available and why, and prints the table rows (median and range,
    first frame, peak memory, lower bound and ratio, target) exactly as worked by hand."""
    fd = {"scene": "S1", "prepare": 0.1, "first": 2.0, "frames": [1.0, 1.2, 1.1], "lower_bounds": [0.5] * 3,
          "fft_calls": [80] * 3, "peak_rss": 2**29, "threads": 2, "padded_shape": [135] * 3, "slices": 630,
          "intermediate": [358, 328], "fft_shapes": ["270x270 (batch 8)"],
          "stages": [dict.fromkeys((*speed.STAGES, "rest", *speed.OVERLAPPED), t / 6) for t in (1.0, 1.2, 1.1)]}
    text = speed.report({"S1": (fd, {"scene": "S1", "unavailable": "ImportError: No module named 'vtk'"})},
                        {"S1": 3})
    assert "not available: ImportError: No module named 'vtk'" in text
    assert "| 1.100 s (1.000 s–1.200 s) | 2.000 s | 512 MiB | 0.500 s (80 calls) | 2.20 |" in text
    assert "| S1 | ≤ 0.25 s per frame | 1.100 s | not met |" in text
    assert "| S1 | 135×135×135 | 0.10 s | 630 | 358×328 | 270x270 (batch 8) |" in text


class _FakeChild:
    """A serving child that answers from a script: frame seconds by azimuth, and logs the order it was asked in."""

    log: list = []

    def __init__(self, engine, name, work, png_dir):
        self.engine, self.name = engine, name
        self.seconds = {"fdrender": {30.0: 2.0, 150.0: 3.0, 270.0: 8.0}, "vtk": {30.0: 1.0, 150.0: 1.0, 270.0: 2.0}}[engine]

    def answer(self):
        return {"ready": True}

    def ask(self, line):
        command, *rest = line.split()
        if command == "done":
            return {"scene": self.name, "engine": self.engine}
        _FakeChild.log.append((self.engine, float(rest[0])))
        return {"seconds": self.seconds[float(rest[0])]}

    def close(self):
        pass


def test_paired_frames_alternate_and_give_each_azimuths_ratio(monkeypatch, tmp_path):
    """measure_paired asks both children for each azimuth in turn, fdrender first on even azimuths and VTK first on
    odd ones, and gives VTK's seconds in orbit order with each azimuth's ratio (2/1, 3/1, 8/2 by hand); the report's
    fdrender / VTK is their median, 3.00, not the medians' ratio 3/1."""
    monkeypatch.setattr(speed, "_Served", _FakeChild)
    _FakeChild.log = []
    fd, vt = speed.measure_paired("S1", 3, tmp_path, None)
    assert _FakeChild.log == [("fdrender", 30.0), ("vtk", 30.0), ("vtk", 150.0), ("fdrender", 150.0),
                              ("fdrender", 270.0), ("vtk", 270.0)]
    assert fd == {"scene": "S1", "engine": "fdrender"}
    assert vt["seconds"] == [1.0, 1.0, 2.0] and vt["paired_ratios"] == [2.0, 3.0, 4.0]
    frames = {"frames": [2.0, 3.0, 8.0], "lower_bounds": [0.5] * 3,
              "stages": [dict.fromkeys((*speed.STAGES, "rest", *speed.OVERLAPPED), 0.1)] * 3}
    summary = speed.summarize(frames, vt)
    assert summary["vtk"] == 1.0 and summary["vtk_ratio"] == 3.0


def test_a_serving_child_answers_frames_then_its_measurements(tmp_path):
    """A real fdrender child (bench/speed.py --serve) on a tiny S1: ready, one frame's seconds, then its
    measurements for exactly the frames asked."""
    served = speed._Served("fdrender", "S1", tmp_path, None)
    try:
        assert served.answer() == {"ready": True}
        assert served.ask("frame 75.0")["seconds"] > 0
        result = served.ask("done")
    finally:
        served.close()
    assert result["scene"] == "S1" and len(result["frames"]) == 1 and result["first"] > 0


def test_a_vtk_child_that_fails_mid_orbit_leaves_fdrenders_orbit_going(monkeypatch, tmp_path):
    """Where VTK's child stops answering frames (it died), fdrender's frames go on for every azimuth and VTK's
    column says why it is missing."""

    class Dying(_FakeChild):
        def ask(self, line):
            if self.engine == "vtk" and line.startswith("frame") and float(line.split()[1]) > 100:
                return {"scene": self.name, "unavailable": "exit status -9: killed"}
            return super().ask(line)

    monkeypatch.setattr(speed, "_Served", Dying)
    _FakeChild.log = []
    fd, vt = speed.measure_paired("S1", 3, tmp_path, None)
    assert [azimuth for engine, azimuth in _FakeChild.log if engine == "fdrender"] == [30.0, 150.0, 270.0]
    assert fd["engine"] == "fdrender" and vt == {"scene": "S1", "unavailable": "exit status -9: killed"}
