"""fdrender.run.orbit.render_to_files called from Python, without click: the CLI's frames bit for bit,
--skip-existing's choice, the reporter's calls in their documented order, and the CLI's errors.

`fdrender render` is a thin layer over this function; rendering the same scene both ways and comparing the
files checks that nothing of the run was left behind in the command (two methods, one answer).
"""

from __future__ import annotations

import signal
import tempfile
from pathlib import Path

import numpy as np
import pytest
from cli_support import run

from fdrender.errors import OutputError
from fdrender.io import image, provenance
from fdrender.run import orbit
from fdrender.run import prepare as prepare_module
from fdrender.run.load import load_scene

SCENE = """\
[volume]
phantom = "marschner-lobb"
shape = [12, 12, 12]

[camera]
size = [16, 16]
elevation = 25

[[transfer_function.points]]
value = 0.0
opacity = 0.0
color = [0.2, 0.4, 1.0]
[[transfer_function.points]]
value = 1.0
opacity = 0.5
color = [1.0, 0.7, 0.3]

[output]
path = "out/f_{frame:02d}.exr"

[orbit]
frames = 3
"""


@pytest.fixture
def here(tmp_path, monkeypatch):
    """tmp_path as the current folder, holding scene.toml (an orbit of three frames into out/)."""
    monkeypatch.chdir(tmp_path)
    Path("scene.toml").write_text(SCENE)
    return tmp_path


def scene_to(folder: str, *overrides: str):
    """scene.toml with its frames written into `folder` (as -o would), and any --set overrides."""
    return load_scene(Path("scene.toml"), (*overrides, f'output.path="{folder}/f_{{frame:02d}}.exr"'))


class Recorder(orbit.Reporter):
    """Every call the run makes, in order (times left out)."""

    def __init__(self):
        self.calls = []

    def rerender(self, frame, reason):
        self.calls.append(("rerender", frame, reason))

    def skipping(self, frames):
        self.calls.append(("skipping", frames))

    def prepared(self, seconds):
        self.calls.append(("prepared",))

    def connected(self, workers, address):
        self.calls.append(("connected", workers))

    def rendering(self, frames, workers):
        self.calls.append(("rendering", frames, workers))
        return super().rendering(frames, workers)

    def frame(self, frame):
        self.calls.append(("frame", frame))
        return super().frame(frame)

    def frame_done(self, frame, written, error):
        self.calls.append(("frame_done", frame, None if written is None else written.path, error))


@pytest.mark.parametrize(("frames", "expected"), [(None, [0, 1, 2]), (slice(1, None), [1, 2]), ([2, 0], [2, 0])])
def test_a_python_call_writes_the_files_the_cli_writes_bit_for_bit(here, frames, expected):
    """Deterministic mode both ways, so the bits may be compared; the metadata is all the same too (the scene
    hash does not cover output.path)."""
    assert run("scene.toml", "--deterministic", "--no-cache", "-o", "cli/f_{frame:02d}.exr").exit_code == 0
    summary = orbit.render_to_files(scene_to("py"), frames, deterministic=True)
    assert [w.frame for w in summary.written] == expected
    assert [w.path for w in summary.written] == [Path(f"py/f_{f:02d}.exr") for f in expected]
    assert (summary.requested, summary.skipped, summary.failed, summary.workers) == (len(expected), [], {}, "1 process")
    assert summary.seconds >= sum(w.seconds for w in summary.written) > 0
    assert sorted(p.name for p in Path("py").iterdir()) == sorted(f"f_{f:02d}.exr" for f in expected)  # no temporaries
    for f in expected:
        ours, theirs = image.read_image(Path(f"py/f_{f:02d}.exr")), image.read_image(Path(f"cli/f_{f:02d}.exr"))
        assert np.array_equal(ours[0], theirs[0]), f"frame {f}: the Python call's pixels are not the CLI's"
        assert ours[0][..., 3].max() > 0.1  # a picture, not an empty frame
        assert ours[2] == theirs[2]
        assert image.read_metadata(Path(f"py/f_{f:02d}.exr"))["deterministic"] == "true"


def test_skip_existing_leaves_this_scenes_frames_and_renders_the_others_again(here, monkeypatch):
    """Frame 0 is this scene's, frame 1 another scene's (another elevation), frame 2 missing: only frame 0 is
    left alone; the reporter hears why frame 1 is rendered again (not frame 2: a missing file needs no reason),
    then each call in the order Reporter documents."""
    orbit.render_to_files(scene_to("out"), [0])
    orbit.render_to_files(scene_to("out", "camera.elevation=40"), [1])
    kept = Path("out/f_00.exr").stat().st_mtime_ns
    scene = scene_to("out")
    recorder = Recorder()
    summary = orbit.render_to_files(scene, skip_existing=True, reporter=recorder)

    assert summary.skipped == [0] and [w.frame for w in summary.written] == [1, 2] and summary.requested == 3
    assert Path("out/f_00.exr").stat().st_mtime_ns == kept
    for f in range(3):
        assert image.read_metadata(Path(f"out/f_{f:02d}.exr"))["scene_hash"] == \
            provenance.scene_hash(scene, scene.frame_camera(f))
    (kind, frame, reason), *rest = recorder.calls
    assert (kind, frame) == ("rerender", 1)
    assert reason.startswith("frame 1: out/f_01.exr records another scene (hash ") and reason.endswith("rendering it again")
    assert rest == [("skipping", [0]), ("prepared",), ("rendering", [1, 2], "1 process"),
                    ("frame", 1), ("frame_done", 1, Path("out/f_01.exr"), None),
                    ("frame", 2), ("frame_done", 2, Path("out/f_02.exr"), None)]

    # now every frame is this scene's: nothing is prepared, rendered or told but the skip
    monkeypatch.setattr(prepare_module, "prepare", lambda *a, **k: pytest.fail("prepared with nothing to render"))
    again = Recorder()
    summary = orbit.render_to_files(scene, skip_existing=True, reporter=again)
    assert summary.skipped == [0, 1, 2] and summary.written == [] and summary.requested == 3
    assert again.calls == [("skipping", [0, 1, 2])]


def test_a_frame_that_cannot_be_written_raises_the_error_the_cli_reports(here):
    """The CLI prints the library's OutputError as its one error line (exit 1); called from Python the same
    error is raised at the same frame: the frame before it is written, none after it, nothing half-written."""
    Path("out/f_01.exr").mkdir(parents=True)
    message = "out/f_01.exr: cannot write: it is a folder (expected a file name)"
    result = run("scene.toml", "--no-cache")
    assert result.exit_code == 1 and result.stderr == f"fdrender: error: {message}\n"
    Path("out/f_00.exr").unlink()

    with pytest.raises(OutputError) as err:
        orbit.render_to_files(load_scene(Path("scene.toml")))
    assert str(err.value) == message
    assert sorted(p.name for p in Path("out").iterdir()) == ["f_00.exr", "f_01.exr"] and Path("out/f_01.exr").is_dir()


def test_an_output_folder_that_cannot_be_made_raises_the_error_the_cli_reports(here):
    """A file where the output folder should be: render_to_files raises the OutputError whose text the CLI prints,
    and leaves the file as it was."""
    Path("out").write_text("a file, not a folder")
    message = "out/f_00.exr: cannot create the output folder out (File exists)"
    result = run("scene.toml", "--no-cache")
    assert result.exit_code == 1 and result.stderr == f"fdrender: error: {message}\n"

    with pytest.raises(OutputError) as err:
        orbit.render_to_files(load_scene(Path("scene.toml")))
    assert str(err.value) == message
    assert Path("out").read_text() == "a file, not a folder"


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"frames": slice(3, None)}, "frames selects none of the 3 frames"),
    ({"frames": [0, 3]}, "frame 3 is not a frame of the scene's 3"),
    ({"workers": 2, "scheduler": "tcp://127.0.0.1:1"}, "workers and scheduler exclude each other"),
])
def test_arguments_that_select_nothing_or_contradict_are_refused_before_anything_runs(here, kwargs, message):
    """An empty or out-of-range frame selection, or both workers and a scheduler, are refused with ValueError
    before any frame is rendered or folder made."""
    with pytest.raises(ValueError, match=message):
        orbit.render_to_files(load_scene(Path("scene.toml")), **kwargs)
    assert not Path("out").exists()


@pytest.fixture
def alarm():
    """Fail (not hang) a test whose cluster stops answering."""
    def expired(signum, frame):
        raise TimeoutError("the cluster test ran over its 120 s alarm")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(120)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


@pytest.mark.cluster
def test_a_local_cluster_without_a_cache_shares_a_temporary_one_and_writes_the_loops_bits(here, monkeypatch, alarm):
    """workers=2 and no cache: the workers map the spectrum from a cache made for the run, removed after it."""
    pytest.importorskip("distributed")
    scratch = here / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    recorder = Recorder()
    summary = orbit.render_to_files(scene_to("cluster"), workers=2, deterministic=True, reporter=recorder)
    assert summary.workers == "2 workers" and not summary.failed and summary.stopped is None
    assert sorted(w.frame for w in summary.written) == [0, 1, 2]
    assert recorder.calls[:2] == [("connected", "2 workers"), ("rendering", [0, 1, 2], "2 workers")]
    assert sorted(c[1] for c in recorder.calls[2:] if c[0] == "frame_done") == [0, 1, 2]
    assert not list(scratch.glob("fdrender-*"))  # the run's cache is gone

    orbit.render_to_files(scene_to("loop"), deterministic=True)
    for f in range(3):
        a, b = image.read_image(Path(f"cluster/f_{f:02d}.exr")), image.read_image(Path(f"loop/f_{f:02d}.exr"))
        assert np.array_equal(a[0], b[0]), f"frame {f} differs between the cluster and the loop"
