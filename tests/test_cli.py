"""The command line: plain and sub-command forms, exit codes, messages, and the render loop."""

from __future__ import annotations

import types
from pathlib import Path

import numpy as np
import pytest
from cli_support import PHANTOM_VOLUME, run, scene_text

import fdrender
from fdrender.errors import ResourceError, VolumeError
from fdrender.io import image, volume
from fdrender.renderer import pipeline
from fdrender.renderer.pipeline import Frame
from fdrender.run import prepare as prepare_module

SCENE = scene_text(PHANTOM_VOLUME)

ORBIT = SCENE.replace('path = "out/frame.exr"', 'path = "out/f_{frame:02d}.exr"') + "[orbit]\nframes = 4\n"


@pytest.fixture
def scene_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "scene.toml").write_text(SCENE)
    return "scene.toml"


@pytest.fixture
def stages(monkeypatch):
    """Fake volume/pipeline/image stages that record what the CLI asked of them."""
    calls = types.SimpleNamespace(cameras=[], writes=[], fail=None, cache=None, memory_limit=None)

    def load_volume(spec):
        if calls.fail == "volume":
            raise VolumeError("v.raw: file is 10 bytes, shape and dtype need 1728")
        return np.zeros(spec.shape[::-1], np.float32)

    def prepare(scene, volume=None, *, cache=None, memory_limit=None):
        volume = load_volume(scene.volume) if volume is None else volume
        calls.cache, calls.memory_limit = cache, memory_limit
        return ("prepared", volume.shape)

    def render_frame(prepared, scene, camera, progress=None):
        assert prepared == ("prepared", (12, 12, 12))
        if calls.fail == "resource":
            raise ResourceError("needs 90 GiB, the budget is 8 GiB")
        calls.cameras.append(camera)
        return Frame(rgba=np.zeros((4, 5, 4), np.float32), mode="composite")

    def write_frame(path, frame, *, bit_depth=8, value_range=None, metadata=None, temporary_tag=None, **display):
        Path(path).write_bytes(b"fake")
        calls.writes.append((Path(path), bit_depth, value_range, metadata))

    # plain setattr: a stage function renamed or gone must fail here, not be faked into existence
    monkeypatch.setattr(volume, "load_volume", load_volume)
    monkeypatch.setattr(prepare_module, "prepare", prepare)
    monkeypatch.setattr(pipeline, "render_frame", render_frame)
    monkeypatch.setattr(image, "write_frame", write_frame)
    return calls


# --- the render flow (stages faked) -------------------------------------------------------------


@pytest.mark.parametrize("form", [[], ["render"]])
def test_plain_and_render_forms_render_one_frame(scene_file, stages, form):
    """`fdrender scene.toml` and `fdrender render scene.toml` both write one frame (creating its folder) with the
    scene's bit depth and provenance metadata, and report it on stderr only; the stages are faked, so this checks the
    CLI's wiring, not pixels."""
    result = run(*form, scene_file)
    assert result.exit_code == 0, result.stderr
    assert Path("out/frame.exr").read_bytes() == b"fake"  # the parent folder was created
    (path, bit_depth, value_range, metadata), = stages.writes
    assert (path, bit_depth, value_range) == (Path("out/frame.exr"), 8, None)
    # the keys of provenance.frame_metadata (write_frame prefixes them "fdrender:"), here the ones the scene sets
    assert {k: metadata[k] for k in ("version", "scene", "frame", "azimuth", "elevation", "roll", "deterministic")} == {
        "version": fdrender.__version__, "scene": "scene.toml", "frame": "0",
        "azimuth": "30", "elevation": "20", "roll": "0", "deterministic": "false",
    }
    assert "wrote out/frame.exr" in result.stderr
    assert result.stdout == ""


def test_options_may_come_before_the_scene(scene_file, stages):
    """Options given before the scene file still apply: -o picks the path and -q leaves stderr empty."""
    result = run("-q", "-o", "x/y.png", scene_file)
    assert result.exit_code == 0, result.stderr
    assert [w[0] for w in stages.writes] == [Path("x/y.png")]
    assert result.stderr == ""  # quiet: nothing but errors


def test_set_and_output_override_the_scene(scene_file, stages):
    """--set camera.azimuth and output.bit_depth, and -o, reach the renderer and writer instead of the scene file's
    values."""
    result = run(scene_file, "--set", "camera.azimuth=45", "--set", "output.bit_depth=16", "-o", "a.png")
    assert result.exit_code == 0, result.stderr
    assert stages.cameras[0].azimuth == 45.0
    assert stages.writes[0][:2] == (Path("a.png"), 16)


def test_orbit_renders_every_frame_with_its_camera(tmp_path, monkeypatch, stages):
    """A 4-frame orbit from azimuth 30 renders azimuths 30, 120, 210 and 300, writes one numbered file per frame with
    its frame number in the metadata, and -v prints per-frame timing lines."""
    monkeypatch.chdir(tmp_path)
    Path("orbit.toml").write_text(ORBIT)
    result = run("orbit.toml", "-v")
    assert result.exit_code == 0, result.stderr
    assert [c.azimuth for c in stages.cameras] == [30.0, 120.0, 210.0, 300.0]
    assert sorted(p.name for p in Path("out").iterdir()) == ["f_00.exr", "f_01.exr", "f_02.exr", "f_03.exr"]
    assert [w[3]["frame"] for w in stages.writes] == ["0", "1", "2", "3"]
    assert "frame 2:" in result.stderr and "-> out/f_02.exr" in result.stderr  # verbose timing
    assert "wrote 4 frames" in result.stderr


@pytest.mark.parametrize(("frames", "expected"), [("1:3", [1, 2]), ("::2", [0, 2]), ("-1:", [3]), ("2:", [2, 3])])
def test_frames_selects_a_slice_of_the_orbit(tmp_path, monkeypatch, stages, frames, expected):
    """--frames follows Python slice semantics on the orbit's frame list (start, stop, step, negative start), checked
    against the slices written out."""
    monkeypatch.chdir(tmp_path)
    Path("orbit.toml").write_text(ORBIT)
    result = run("orbit.toml", "--frames", frames)
    assert result.exit_code == 0, result.stderr
    assert [int(w[3]["frame"]) for w in stages.writes] == expected


@pytest.mark.parametrize("frames", ["3", "a:b", "1:2:3:4", "0:4:0", "1.5:2"])
def test_bad_frames_is_a_usage_error(scene_file, stages, frames):
    """--frames that is not START:STOP[:STEP] of integers with a non-zero step is a usage error (exit 2) and nothing
    is written."""
    result = run(scene_file, "--frames", frames)
    assert result.exit_code == 2
    assert "Invalid value for '--frames'" in result.stderr
    assert stages.writes == []


def test_frames_that_select_nothing_is_a_usage_error(scene_file, stages):
    """A well-formed --frames selecting none of the scene's frames is a usage error that says how many frames there
    are."""
    result = run(scene_file, "--frames", "5:9")
    assert result.exit_code == 2
    assert "selects none of the 1 frames" in result.stderr


@pytest.mark.parametrize(("fail", "message"), [
    ("volume", "fdrender: error: v.raw: file is 10 bytes"),
    ("resource", "fdrender: error: needs 90 GiB"),
])
def test_stage_errors_exit_1_without_traceback(scene_file, stages, fail, message):
    """A VolumeError or ResourceError raised in a stage becomes exit 1 with its message on an 'fdrender: error:' line
    and no traceback."""
    stages.fail = fail
    result = run(scene_file)
    assert result.exit_code == 1
    assert result.stderr.startswith(message)
    assert "Traceback" not in result.stderr


def test_uncreatable_output_folder_is_an_output_error(scene_file, stages):
    """An output folder that cannot be created (a file stands in its way) is exit 1 naming the path and the folder."""
    Path("blocker").write_text("a file, not a folder")
    result = run(scene_file, "-o", "blocker/a.exr")
    assert result.exit_code == 1
    assert "fdrender: error: blocker/a.exr: cannot create the output folder blocker" in result.stderr


def test_quiet_and_verbose_exclude_each_other(scene_file, stages):
    """-q with -v is a usage error (exit 2) that says they exclude each other."""
    result = run(scene_file, "-q", "-v")
    assert result.exit_code == 2 and "exclude each other" in result.stderr


# --- scene problems: exit 1, one "fdrender: error:" line each ----------------------------------


def _render_bad(tmp_path, monkeypatch, text: str, *args: str):
    monkeypatch.chdir(tmp_path)
    Path("scene.toml").write_text(text)
    return run("scene.toml", *args)


@pytest.mark.parametrize(("old", "new", "message"), [
    ("size = [16, 16]", "size = [16, 16]\nazimth = 3",
     'scene.toml: camera.azimth: unknown key, did you mean "azimuth"?'),
    ("size = [16, 16]", 'size = "16x16"', 'scene.toml: camera.size: not a list (got "16x16"; expected a list [W, H])'),
    ("size = [16, 16]", "size = [16, 0]", "scene.toml: camera.size: out of range (got [16, 0]"),
    ("size = [16, 16]", "zoom = 65", "scene.toml: camera.zoom: out of range (got 65; expected a number in (0, 64])"),
    ("size = [16, 16]", "size = [16, 16]\n[render]\nsampling_distance = 0",
     "scene.toml: render.sampling_distance: out of range (got 0; expected a number in (0, 8])"),
    ("opacity = 0.5", "opacity = 5", "scene.toml: transfer_function.points[1].opacity: out of range (got 5;"),
    ("value = 1.0", "value = -1.0", "scene.toml: transfer_function.points[1].value: points must be sorted by value"),
    ("size = [16, 16]", 'size = [16, 16]\n[render]\nmode = "surface"', 'scene.toml: render.mode: unknown value'),
    ("size = [16, 16]", 'size = [16, 16]\n[render]\nmethod = "spatial"', "scene.toml: render.method: unknown value"),
    ("shape = [12, 12, 12]", 'shape = [12, 12, 12]\nboundary = "wrap"', "scene.toml: volume.boundary: unknown value"),
    ('path = "out/frame.exr"', 'path = "out/frame.tif"', "scene.toml: output.path: unsupported file extension"),
    ('path = "out/frame.exr"', 'path = "out/frame.exr"\n[orbit]\nframes = 3',
     "scene.toml: output.path: no {frame} placeholder with orbit.frames = 3"),
    ("size = [16, 16]", "size = [16, 16", "scene.toml: invalid TOML: "),
])
def test_scene_problem_exits_1_with_the_message(tmp_path, monkeypatch, old, new, message):
    """Each kind of scene mistake (unknown key, wrong type, out of range, unsorted points, unknown value, bad
    extension, missing {frame}, bad TOML) is exit 1 with the one-line '<file>: <key>: <what is wrong>' message and no
    traceback."""
    assert old in SCENE
    result = _render_bad(tmp_path, monkeypatch, SCENE.replace(old, new))
    assert result.exit_code == 1
    assert f"fdrender: error: {message}" in result.stderr
    assert "Traceback" not in result.stderr


def test_toml_syntax_error_names_the_line(tmp_path, monkeypatch):
    """A TOML syntax error is exit 1 naming the file and the line (6) of the mistake."""
    result = _render_bad(tmp_path, monkeypatch, SCENE.replace("zoom", "").replace("size = [16, 16]", "size = = 1"))
    assert result.exit_code == 1
    assert "fdrender: error: scene.toml: invalid TOML:" in result.stderr and "line 6" in result.stderr


def test_all_problems_are_reported_at_once(tmp_path, monkeypatch):
    """Two bad camera values give two error lines in one run, each with the value and the rule, and no other line."""
    text = SCENE.replace("size = [16, 16]", "size = [16, 16]\nzoom = 0\nelevation = 100")
    result = _render_bad(tmp_path, monkeypatch, text)
    assert result.exit_code == 1
    lines = result.stderr.splitlines()
    assert "fdrender: error: scene.toml: camera.elevation: out of range (got 100; expected a number in [-90, 90])" in lines
    assert "fdrender: error: scene.toml: camera.zoom: out of range (got 0; expected a number in (0, 64])" in lines
    assert len(lines) == 2


def test_missing_scene_file_exits_1(tmp_path, monkeypatch):
    """A scene file that does not exist is exit 1 with exactly one message line, for rendering and for validate
    alike."""
    monkeypatch.chdir(tmp_path)
    for args in (["nope.toml"], ["validate", "nope.toml"]):
        result = run(*args)
        assert result.exit_code == 1
        assert result.stderr == "fdrender: error: nope.toml: cannot read scene file (No such file or directory)\n"


def test_bad_set_syntax_is_a_usage_error(scene_file):
    """A --set without '=' is a usage error (exit 2) that shows the KEY=VALUE form."""
    result = run(scene_file, "--set", "camera.azimuth")
    assert result.exit_code == 2
    assert "Invalid value for '--set': 'camera.azimuth' is not KEY=VALUE" in result.stderr


def test_bad_set_value_names_the_command_line(scene_file):
    """Bad --set values are reported as coming from the 'command line', with the rule and a spelling suggestion, just
    as a scene file's would be."""
    result = run(scene_file, "--set", "camera.zoom=big", "--set", "camera.zom=2")
    assert result.exit_code == 1
    assert 'fdrender: error: command line: camera.zoom: not a number (got "big"; expected a number in (0, 64])' in result.stderr
    assert 'fdrender: error: command line: camera.zom: unknown key, did you mean "zoom"?' in result.stderr


def test_bad_output_option_is_checked_like_output_path(scene_file):
    """-o is checked by the same rule as output.path: an unsupported extension is exit 1 labelled as coming from the
    command line."""
    result = run(scene_file, "-o", "a.jpeg")
    assert result.exit_code == 1
    assert 'command line: output.path: unsupported file extension (got "a.jpeg";' in result.stderr


# --- validate, help, version --------------------------------------------------------------------


def test_validate_loads_the_volume_and_says_ok(scene_file, stages):
    """validate prints 'ok: <scene>' on stdout when the scene and its volume load, and exits 1 with the volume's
    message when the volume does not."""
    result = run("validate", scene_file)
    assert result.exit_code == 0, result.stderr
    assert result.stdout == "ok: scene.toml\n"
    stages.fail = "volume"
    result = run("validate", scene_file)
    assert result.exit_code == 1 and "fdrender: error: v.raw: file is 10 bytes" in result.stderr


def test_validate_reports_scene_problems(tmp_path, monkeypatch):
    """validate reports every scene problem (a missing volume and a bad zoom) with the scene file's name, and exits
    1."""
    monkeypatch.chdir(tmp_path)
    Path("s.toml").write_text("[camera]\nzoom = 0\n")
    result = run("validate", "s.toml", "--set", "render.mode=mip")
    assert result.exit_code == 1
    assert "fdrender: error: s.toml: volume: no volume given" in result.stderr
    assert "fdrender: error: s.toml: camera.zoom: out of range" in result.stderr


@pytest.mark.parametrize(("argv", "status", "stdout", "stderr"), [
    (["fdrender", "--version"], 0, "fdrender, version", ""),
    (["fdrender", "no-such-scene.toml"], 1, "", "fdrender: error: no-such-scene.toml: cannot read scene file"),
    (["fdrender", "render", "--bogus"], 2, "", "No such option '--bogus'"),
])
def test_the_entry_point_ends_with_the_exit_status_after_the_exit_handlers(argv, status, stdout, stderr):
    """fdrender.cli.main leaves by os._exit, without the interpreter's module teardown (which took 0.2-0.35 s after
    numba's kernels had run; an object's __del__ that the teardown would call does not run): in a fresh interpreter
    its exit status is the command's, what it printed is flushed, and the exit handlers registered before it still
    run (their line comes last)."""
    import subprocess
    import sys

    code = ("import atexit, sys\n"
            "class Torn:\n    def __del__(self): print('torn down', flush=True)\n"
            "kept = Torn(); atexit.register(lambda: print('handlers ran', flush=True))\n"
            f"sys.argv = {argv!r}; from fdrender.cli import main; main(); print('not reached')")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == status, done.stderr
    assert stdout in done.stdout and done.stdout.rstrip().endswith("handlers ran")
    assert "not reached" not in done.stdout and "torn down" not in done.stdout
    assert stderr in done.stderr


def test_help_and_version():
    """--help lists the commands, render --help shows the --frames syntax, and --version prints the package's
    version."""
    result = run("--help")
    assert result.exit_code == 0 and "render" in result.stdout and "validate" in result.stdout
    result = run("render", "--help")
    assert result.exit_code == 0 and "--frames START:STOP[:STEP]" in result.stdout
    result = run("--version")
    assert result.exit_code == 0 and fdrender.__version__ in result.stdout


def test_unknown_option_is_a_usage_error(scene_file):
    """An unknown option is a usage error (exit 2) naming the option and showing render's usage."""
    result = run(scene_file, "--zoom", "2")
    assert result.exit_code == 2 and "--zoom" in result.stderr and "Usage: fdrender render" in result.stderr


def test_validate_with_the_real_volume_reader(scene_file):
    """validate with the real volume reader accepts a phantom whose shape comes from --set."""
    result = run("validate", scene_file, "--set", "volume.shape=[6,5,4]")
    assert result.exit_code == 0, result.stderr
    assert result.stdout == "ok: scene.toml\n"


def test_importing_the_cli_loads_no_numerics():
    """Importing fdrender.cli in a fresh interpreter loads none of numpy, pyfftw or OpenImageIO, so --help and scene
    errors stay fast."""
    # --help and scene errors must not pay for numpy, pyfftw or OpenImageIO
    import subprocess
    import sys

    code = "import sys, fdrender.cli; print(sorted({'numpy', 'pyfftw', 'OpenImageIO'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize(("module", "among"), [
    ("fdrender.cli", {"fdrender.cli.render", "fdrender.cli.golden", "fdrender.cli.bench"}),
    # what `fdrender render` loads after the scene, before its first frame
    ("fdrender.run.orbit", {"fdrender.run.frames", "fdrender.scene"}),
])
def test_importtime_lists_no_numerics_and_no_dask(module, among):
    """`python -X importtime -c "import MODULE"` names every module the import loads (`among` are some of
    them): none of numpy, pyfftw, scipy, OpenImageIO, numba or dask's, so --help and scene errors stay fast."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-X", "importtime", "-c", f"import {module}"], capture_output=True,
                          text=True, check=True)
    loaded = {line.rsplit("|", 1)[1].strip() for line in done.stderr.splitlines() if line.startswith("import time:")}
    assert among <= loaded
    heavy = {"numpy", "pyfftw", "scipy", "OpenImageIO", "numba", "dask", "distributed"}
    assert sorted(name for name in loaded if name.split(".")[0] in heavy) == []


# --- end to end, real stages --------------------------------------------------------------------


def test_render_a_tiny_phantom_end_to_end(tmp_path, monkeypatch):
    """The real stages write a 16x16 RGBA EXR with the scene's metadata, leave no temporary files, and draw
    something: alpha is above 0 and at most 1."""
    monkeypatch.chdir(tmp_path)
    Path("scene.toml").write_text(SCENE)
    result = run("scene.toml", "-o", "img/tiny.exr")
    assert result.exit_code == 0, result.stderr
    assert [p.name for p in Path("img").iterdir()] == ["tiny.exr"]  # no temporary files left behind
    assert Path("img/tiny.exr").stat().st_size > 0
    from fdrender.io.image import read_image

    pixels, channels, metadata = read_image(Path("img/tiny.exr"))
    assert pixels.shape == (16, 16, 4) and channels[:4] == ["R", "G", "B", "A"]
    assert metadata["fdrender:scene"] == "scene.toml" and metadata["fdrender:azimuth"] == "30"
    assert 0 < pixels[..., 3].max() <= 1  # something was drawn, and alpha is a coverage


def test_progress_bar_only_on_a_terminal_with_several_frames(monkeypatch):
    """The frame progress bar is shown only when stderr is a terminal, showing is asked for and there is more than
    one frame; otherwise a null context."""
    import contextlib
    import io
    import sys

    from fdrender.cli import progress as cli_module

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    monkeypatch.setattr(sys, "stderr", Terminal())
    assert not isinstance(cli_module._progress(range(3), show=True), contextlib.nullcontext)
    assert isinstance(cli_module._progress(range(1), show=True), contextlib.nullcontext)
    assert isinstance(cli_module._progress(range(3), show=False), contextlib.nullcontext)
    monkeypatch.setattr(sys, "stderr", io.StringIO())  # not a terminal (a log file, a pipe)
    assert isinstance(cli_module._progress(range(3), show=True), contextlib.nullcontext)


def test_cache_and_memory_options_reach_prepare(scene_file, stages, tmp_path):
    """--cache-dir and --memory-limit reach prepare as a cache in that folder and a byte count (3GiB = 3 * 2**30),
    and --no-cache passes no cache."""
    run(scene_file, "-q", "--cache-dir", str(tmp_path / "c"), "--memory-limit", "3GiB")
    assert stages.cache.directory == tmp_path / "c" and stages.memory_limit == 3 * 2**30
    run(scene_file, "-q", "--no-cache")
    assert stages.cache is None


@pytest.mark.parametrize("limit", ["lots", "-1GiB", "0", "4 parsecs"])
def test_bad_memory_limit_is_a_usage_error(scene_file, stages, limit):
    """A --memory-limit that is not a positive size is a usage error (exit 2) naming the option."""
    result = run(scene_file, "--memory-limit", limit)
    assert result.exit_code == 2 and "--memory-limit" in result.stderr


# --- bench stability ----------------------------------------------------------------------------


def test_bench_stability_exits_1_with_a_summary_when_a_case_fails(tmp_path, monkeypatch):
    """`bench stability` exits 1 when a case fails, with a pass/fail/refused count and the failure listed in
    stability.md, and 0 when none does; the cases faked: one passes, one is refused (a clear message is an
    answer), one fails."""
    from fdrender.verify import stability

    outcomes = [stability.Outcome("zoom", "fourier", "zoom 1", "rms", 1e-7, 1e-4, "pass", "", 0.1),
                stability.Outcome("zoom", "linear", "zoom 1", "rms", float("nan"), 0.03, "refused", "no", 0.1),
                stability.Outcome("views", "cubic", "elevation +90", "rms", 0.5, 1e-3, "fail",
                                  "0.5 exceeds the tolerance 0.001", 0.1)]
    monkeypatch.setattr(stability, "measure_all", lambda settings: outcomes)
    result = run("bench", "stability", "--out", str(tmp_path))
    assert result.exit_code == 1
    assert f"wrote {tmp_path / 'stability.csv'}" in result.stdout
    assert ("fdrender: error: 3 cases: 1 pass, 1 fail, 1 refused (the failures are listed at the end of "
            f"{tmp_path / 'stability.md'})") in result.stderr
    assert "- fail: views, cubic, elevation +90: 0.5 exceeds the tolerance 0.001" in (tmp_path / "stability.md").read_text()
    monkeypatch.setattr(stability, "measure_all", lambda settings: outcomes[:2])
    result = run("bench", "stability", "--quick", "--out", str(tmp_path))
    assert result.exit_code == 0 and "2 cases: 1 pass, 0 fail, 1 refused" in result.stdout
