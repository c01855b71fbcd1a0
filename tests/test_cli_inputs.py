"""Bad input through the real stages: exit codes, messages naming the file and key, nothing written."""

from __future__ import annotations

import builtins
import io
import pickle
import re
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cli_support import PHANTOM_VOLUME, run, scene_text

import fdrender.errors
import fdrender.io.volume
from fdrender.cli import cli
from fdrender.renderer import pipeline
from fdrender.scene import VolumeSpec

SCENE = scene_text('path = "{volume}"')

PHANTOM = scene_text(PHANTOM_VOLUME)


def assert_failed(result, *fragments: str, exit_code: int = 1) -> None:
    assert result.exit_code == exit_code, result.stderr
    for fragment in fragments:
        assert fragment in result.stderr
    assert "Traceback" not in result.stderr + result.stdout
    assert result.stdout == ""


def assert_nothing_written() -> None:
    out = Path("out")
    assert not out.exists() or list(out.rglob("*")) == []


@pytest.fixture
def here(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def render_volume(name: str, *args: str):
    Path("scene.toml").write_text(SCENE.format(volume=name))
    return run("scene.toml", *args)


def good_volume(shape=(8, 8, 8)) -> np.ndarray:
    return np.random.default_rng(0).random(shape, dtype=np.float32)


# --- volumes ------------------------------------------------------------------------------------


def test_missing_volume_file(here):
    """A volume path that does not exist is exit 1 naming the scene's volume.path and the file, with no traceback and
    no output written."""
    result = render_volume("nope.npy")
    assert_failed(result, "scene.toml: volume.path: file not found:", "nope.npy")
    assert_nothing_written()


def test_unreadable_volume(here, monkeypatch):
    """A volume file the process may not open (open patched to deny, since root ignores chmod) is exit 1 saying it
    cannot be read and why, and writes nothing."""
    np.save("v.npy", good_volume())
    target = (here / "v.npy").resolve()

    def denying_open(file, *args, **kwargs):  # we may be root, for whom chmod 000 denies nothing
        if Path(file).resolve() == target:
            raise PermissionError(13, "Permission denied", str(file))
        return builtins.open(file, *args, **kwargs)

    monkeypatch.setattr(fdrender.io.volume, "open", denying_open, raising=False)
    result = render_volume("v.npy")
    assert_failed(result, "v.npy: cannot be read (got permission denied")
    assert_nothing_written()


def _truncated_npy():
    np.save("v.npy", good_volume())
    data = Path("v.npy").read_bytes()
    Path("v.npy").write_bytes(data[:-100])


def _text_npy():
    Path("v.npy").write_text("0 1 2 3\n4 5 6 7\n")


def _pickled_npy():
    objects = np.empty((4, 4, 4), dtype=object)
    objects[...] = [{}] * 4
    np.save("v.npy", objects, allow_pickle=True)


def _nan_npy():
    volume = good_volume()
    volume[3, 2, 1] = np.nan
    np.save("v.npy", volume)


def _inf_npy():
    volume = good_volume()
    volume[0, 0, 5] = -np.inf
    np.save("v.npy", volume)


@pytest.mark.parametrize(("make", "fragment"), [
    (_truncated_npy, "v.npy: truncated .npy file (got "),
    (_text_npy, "v.npy: not a numpy .npy file (got first bytes b'0 1 2 ';"),
    (_pickled_npy, "v.npy: holds Python objects (got dtype object;"),
    (lambda: np.save("v.npy", np.zeros((4, 4), np.float32)), "v.npy: not a 3-D volume (got shape (4, 4), 2-D;"),
    (lambda: np.save("v.npy", np.zeros((0, 4, 4), np.float32)), "v.npy: empty volume (got shape (0, 4, 4);"),
    (_nan_npy, "v.npy: non-finite voxels (got 1 NaN and 0 infinite of 512, the first at x=1, y=2, z=3;"),
    (_inf_npy, "v.npy: non-finite voxels (got 0 NaN and 1 infinite of 512, the first at x=5, y=0, z=0;"),
], ids=["truncated", "text", "pickled", "2d", "empty", "nan", "inf"])
def test_bad_npy(here, make, fragment):
    """Each broken .npy (truncated, text, pickled objects, 2-D, empty, NaN, infinity) is exit 1 with a message giving
    the file's whole path, what is wrong and where (the first non-finite voxel's x, y, z), and writes nothing."""
    make()
    result = render_volume("v.npy")
    assert_failed(result, "fdrender: error: ", fragment)
    assert str(here / "v.npy") in result.stderr  # the whole path, not just the name
    assert_nothing_written()


def test_pickled_data_is_never_unpickled(here, monkeypatch):
    """An object .npy is refused without pickle.load or pickle.loads being called, so a volume file cannot run code."""
    _pickled_npy()
    monkeypatch.setattr(pickle, "load", lambda *a, **k: pytest.fail("unpickled"))
    monkeypatch.setattr(pickle, "loads", lambda *a, **k: pytest.fail("unpickled"))
    assert_failed(render_volume("v.npy"), "holds Python objects")


def test_raw_of_the_wrong_size(here):
    """A raw file whose size is not shape times dtype size is exit 1 with the sizes got and expected
    (100 vs 64 = 4×4×4 × 1 bytes), and writes nothing."""
    Path("v.raw").write_bytes(bytes(100))
    Path("scene.toml").write_text(SCENE.format(volume="v.raw").replace(
        'path = "v.raw"', 'path = "v.raw"\nshape = [4, 4, 4]\ndtype = "uint8"'))
    result = run("scene.toml")
    assert_failed(result, "v.raw: file size does not match volume.shape and volume.dtype (got 100 bytes; "
                          "expected 64 = 4×4×4 × 1 bytes of uint8)")
    assert_nothing_written()


def test_npz_with_two_arrays_and_no_array_key(here):
    """An .npz of two arrays without volume.array is exit 1 listing the members and how to choose one."""
    np.savez("v.npz", density=good_volume(), mask=good_volume())
    result = render_volume("v.npz")
    assert_failed(result, "v.npz: cannot tell which array to render (got 2 arrays: 'density', 'mask'; "
                          "expected exactly one, or volume.array naming one)")
    assert_nothing_written()


def test_npz_member_errors_name_the_member(here):
    """A problem with the chosen .npz member (here 2-D) names the member in the message."""
    np.savez("v.npz", density=np.zeros((4, 4), np.float32))
    result = render_volume("v.npz", "--set", "volume.array=density")
    assert_failed(result, "v.npz: array 'density': not a 3-D volume")
    assert_nothing_written()


def test_a_good_npy_renders(here):
    """The same scene with a valid .npy renders and writes only frame.exr, so the failures above come from the
    volumes, not the scene."""
    # the same scene with a good volume: the failures above are the volume's, not the scene's
    np.save("v.npy", good_volume())
    result = render_volume("v.npy")
    assert result.exit_code == 0, result.stderr
    assert [p.name for p in Path("out").iterdir()] == ["frame.exr"]


# --- scene problems -----------------------------------------------------------------------------


def render_phantom(text: str = PHANTOM, *args: str):
    Path("scene.toml").write_text(text)
    return run("scene.toml", *args)


def test_toml_syntax_error_names_the_line(here):
    """A TOML syntax error through the real stages is exit 1 naming the file and line 7, and writes nothing."""
    result = render_phantom(PHANTOM.replace("size = [16, 16]", "size = [16, 16]\nzoom = = 2"))
    assert_failed(result, "fdrender: error: scene.toml: invalid TOML:", "line 7")
    assert_nothing_written()


@pytest.mark.parametrize(("args", "fragment"), [
    (["--set", "camera.zoom=[1]"], "command line: camera.zoom: not a number (got [1];"),
    (["--set", "camera.zoom=65"], "command line: camera.zoom: out of range (got 65; expected a number in (0, 64])"),
    (["--set", "render.sampling_distance=0"], "command line: render.sampling_distance: out of range (got 0;"),
    (["--set", "camera.size=[0, 10]"], "command line: camera.size: out of range (got [0, 10]"),
    (["--set", "transfer_function.points=[{value=0.0, opacity=1.5}]"],
     "command line: transfer_function.points[0].opacity: out of range (got 1.5;"),
    (["--set", "transfer_function.points=[{value=1.0}, {value=0.0}]"],
     "command line: transfer_function.points[1].value: points must be sorted by value"),
    (["--set", "render.mode=surface"], "command line: render.mode: unknown value (got \"surface\";"),
    (["--set", "render.method=spatial"], "command line: render.method: unknown value (got \"spatial\";"),
    (["--set", "volume.boundary=wrap"], "command line: volume.boundary: unknown value (got \"wrap\";"),
    (["-o", "out/frame.jpg"], 'command line: output.path: unsupported file extension (got "out/frame.jpg";'),
], ids=["type", "zoom", "sampling", "size", "opacity", "unsorted", "mode", "method", "boundary", "jpg"])
def test_bad_value_on_the_command_line(here, args, fragment):
    """Each bad --set or -o value (type, range, unsorted points, unknown mode, method or boundary, unsupported
    extension) is exit 1 labelled 'command line' with the key and rule, and writes nothing."""
    assert_failed(render_phantom(PHANTOM, *args), f"fdrender: error: {fragment}")
    assert_nothing_written()


def test_unknown_section_in_the_scene_file(here):
    """A misspelt section in the scene file is exit 1 with the closest section name suggested."""
    result = render_phantom(PHANTOM + "\n[rendr]\nmode = \"mip\"\n")
    assert_failed(result, 'fdrender: error: scene.toml: rendr: unknown section, did you mean "render"?')


def test_wrong_type_in_the_scene_file(here):
    """A string where a number is expected is exit 1 naming the key and the value got."""
    result = render_phantom(PHANTOM.replace("size = [16, 16]", 'size = [16, 16]\nazimuth = "north"'))
    assert_failed(result, 'fdrender: error: scene.toml: camera.azimuth: not a number (got "north";')


@pytest.mark.parametrize(("args", "fragment"), [
    (["--frames", "1:2:3:4"], "Invalid value for '--frames': '1:2:3:4' is not START:STOP[:STEP]"),
    (["--set", "novalue"], "Invalid value for '--set': 'novalue' is not KEY=VALUE"),
])
def test_bad_command_line_syntax_exits_2(here, args, fragment):
    """Malformed --frames and --set are usage errors (exit 2) that show the expected form, and nothing is written."""
    assert_failed(render_phantom(PHANTOM, *args), fragment, exit_code=2)
    assert_nothing_written()


# --- memory -------------------------------------------------------------------------------------


def test_scene_beyond_the_memory_is_refused(here):
    """A volume whose spectrum needs more than --memory-limit is refused before rendering, with the need, the limit
    and the ways out (smaller volume, periodic boundary, a higher limit), and nothing is written."""
    result = render_phantom(PHANTOM.replace("[12, 12, 12]", "[32, 32, 32]"), "--memory-limit", "1MiB")
    assert_failed(result, "fdrender: error: scene.toml: computing the spectrum of the volume needs about ",
                  "but the limit is 1.0 MiB", "use a smaller volume", 'volume.boundary = "periodic"',
                  "raise --memory-limit")
    assert_nothing_written()


def test_view_beyond_the_memory_names_zoom(here):
    """A view whose intermediate image and slice batch exceed the limit (zoom 64 on 12³ in 10 MiB) is refused naming
    camera.zoom and camera.size as the remedy."""
    # the spectrum of 12^3 fits in 10 MiB; zoom 64 makes every slice's zoomed copy some 30 MiB
    result = render_phantom(PHANTOM, "--set", "camera.zoom=64", "--memory-limit", "10MiB")
    # the zoom came from --set, so the message names the command line, not the scene file
    assert_failed(result, "command line (--set camera.zoom): the intermediate image and one batch of slices of this "
                  "view needs about ", "reduce camera.zoom or camera.size")
    assert_nothing_written()


def test_huge_phantom_is_refused_before_it_is_generated(here, monkeypatch):
    """A 2000³ phantom is refused in under 0.5 s without generating it, and the estimate it prints lies between 2 and
    32 float32 copies of the volume."""
    monkeypatch.setattr(fdrender.io.volume.phantoms, "marschner_lobb",
                        lambda shape: pytest.fail("the phantom was generated"))
    started = time.perf_counter()
    result = render_phantom(PHANTOM.replace("[12, 12, 12]", "[2000, 2000, 2000]"))
    elapsed = time.perf_counter() - started
    assert_failed(result, "computing the spectrum of the volume needs about ", "available")
    assert elapsed < 0.5
    assert_nothing_written()
    # sensible: at least the padded volume and its spectrum (2 x 2000^3 float32), at most a few dozen copies
    need = float(re.search(r"needs about ([0-9.]+) GiB", result.stderr).group(1))
    assert 2 * 2000**3 * 4 / 2**30 < need < 32 * 2000**3 * 4 / 2**30


def test_huge_npy_is_refused_from_its_header(here, monkeypatch):
    """A 2000³ .npy is judged from its header alone: with only the header present it is reported truncated, and were
    it whole it is refused for memory, in both cases without reading a voxel."""
    # only the header of a 2000^3 float32 .npy: refused as truncated, before any voxel is read
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f4", "fortran_order": False,
                                                  "shape": (2000, 2000, 2000)})
    Path("v.npy").write_bytes(header.getvalue())
    monkeypatch.setenv("FDRENDER_MEMORY_LIMIT", "64GiB")
    monkeypatch.setattr(fdrender.io.volume, "_read_items", lambda *a: pytest.fail("voxels were read"))
    assert_failed(render_volume("v.npy"), "v.npy: truncated .npy file")
    # were the file whole, its header alone says it does not fit
    whole = len(header.getvalue()) + 2000**3 * 4
    monkeypatch.setattr(fdrender.io.volume, "_file_size", lambda fp: whole)
    assert_failed(render_volume("v.npy"), "scene.toml: computing the spectrum of the volume needs about ")
    assert_nothing_written()


def test_out_of_memory_while_rendering_is_an_error(here, monkeypatch):
    """A MemoryError while rendering becomes exit 1 'out of memory' with numpy's message (or a generic one when it
    has none) and the zoom/size remedy, and nothing is written."""
    def render_frame(*args, **kwargs):
        raise MemoryError("Unable to allocate 1.00 TiB for an array with shape (512, 1024, 1024)")

    monkeypatch.setattr(pipeline, "render_frame", render_frame)
    result = render_phantom()
    assert_failed(result, "fdrender: error: scene.toml: out of memory (Unable to allocate 1.00 TiB",
                  "reduce camera.zoom or camera.size")
    assert_nothing_written()
    monkeypatch.setattr(pipeline, "render_frame", lambda *a, **k: (_ for _ in ()).throw(MemoryError()))
    assert_failed(render_phantom(), "scene.toml: out of memory (an allocation failed;")


# --- volume_shape: the shape without the voxels -------------------------------------------------


def test_volume_shape_matches_load_volume(here):
    """volume_shape gives the (z, y, x) shape load_volume gives, for a phantom, an .npy, a big-endian raw file and
    an .npz (its member's header, inside the archive), without the voxels."""
    np.save("v.npy", good_volume((3, 4, 5)))
    np.asfortranarray(good_volume((3, 4, 5))).astype(">i2").tofile("v.raw")
    np.savez("v.npz", good_volume((3, 4, 5)))
    specs = [
        VolumeSpec(phantom="marschner-lobb", shape=(5, 4, 3)),
        VolumeSpec(path=here / "v.npy"),
        VolumeSpec(path=here / "v.raw", shape=(5, 4, 3), dtype="int16", byte_order="big"),
        VolumeSpec(path=here / "v.npz"),
    ]
    for spec in specs:
        assert fdrender.io.volume.volume_shape(spec) == fdrender.io.volume.load_volume(spec).shape == (3, 4, 5)


def test_volume_shape_reports_what_load_volume_reports(here):
    """For a 2-D .npy, a raw file of the wrong size, a missing file and a too-thin phantom, volume_shape raises the
    same VolumeError message as load_volume."""
    np.save("v.npy", np.zeros((4, 4), np.float32))
    Path("v.raw").write_bytes(bytes(10))
    for spec in (VolumeSpec(path=here / "v.npy"), VolumeSpec(path=here / "v.raw", shape=(2, 2, 2), dtype="uint8"),
                 VolumeSpec(path=here / "missing.npy"), VolumeSpec(phantom="marschner-lobb", shape=(1, 4, 4))):
        with pytest.raises(fdrender.errors.VolumeError) as shape_error:
            fdrender.io.volume.volume_shape(spec)
        with pytest.raises(fdrender.errors.VolumeError) as load_error:
            fdrender.io.volume.load_volume(spec)
        assert str(shape_error.value) == str(load_error.value)


# --- progress -----------------------------------------------------------------------------------


def test_no_progress_text_when_stderr_is_not_a_terminal(here):
    """When stderr is not a terminal the only stderr line is 'wrote ... in ...': no progress bar text lands in logs."""
    result = render_phantom()
    assert result.exit_code == 0, result.stderr
    assert result.stderr.startswith("wrote out/frame.exr in ") and result.stderr.count("\n") == 1
    assert "rendering" not in result.stderr and "%" not in result.stderr


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_slice_progress_bar_on_a_terminal(monkeypatch):
    """The slice progress bar draws up to 100% on a terminal, and is None when not asked for or when stderr is not a
    terminal."""
    from fdrender.cli import progress as cli_module

    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    with cli_module._slice_progress(show=True) as progress:
        for done in (10, 20, 40):
            progress(done, 40)
    assert "rendering" in terminal.getvalue() and "100%" in terminal.getvalue()
    with cli_module._slice_progress(show=False) as progress:
        assert progress is None
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    with cli_module._slice_progress(show=True) as progress:
        assert progress is None


def test_single_frame_on_a_terminal_shows_the_slices(here, monkeypatch):
    """A single frame rendered with a terminal stderr passes a progress callback to render_frame and shows the bar to
    100%; with -q it passes None and prints nothing."""
    seen = []
    real = pipeline.render_frame

    def render_frame(prepared, scene, camera, progress=None):
        seen.append(progress)
        return real(prepared, scene, camera, progress)

    monkeypatch.setattr(pipeline, "render_frame", render_frame)
    Path("scene.toml").write_text(PHANTOM)
    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)  # CliRunner would put its own, non-terminal stderr
    cli.main(["scene.toml"], prog_name="fdrender", standalone_mode=False)
    assert len(seen) == 1 and callable(seen[0])
    assert "rendering" in terminal.getvalue() and "100%" in terminal.getvalue()
    assert "wrote out/frame.exr" in terminal.getvalue()
    seen.clear()
    monkeypatch.setattr(sys, "stderr", terminal := Terminal())
    cli.main(["scene.toml", "-q"], prog_name="fdrender", standalone_mode=False)
    assert seen == [None] and terminal.getvalue() == ""


# --- orbits end to end --------------------------------------------------------------------------


ORBIT = PHANTOM.replace('path = "out/frame.exr"', 'path = "out/{frame:03d}.exr"') + (
    "[orbit]\nframes = 3\ndegrees = 100\n")


@pytest.mark.parametrize(("args", "expected"), [([], [0, 1, 2]), (["--frames", "1:3"], [1, 2])])
def test_orbit_writes_every_frame_with_its_azimuth(here, args, expected):
    """An orbit writes the selected frames only, each with its frame number and azimuth 10 + 100 f / 3 in the
    metadata and something drawn."""
    from fdrender.io.image import read_image

    Path("scene.toml").write_text(ORBIT.replace("size = [16, 16]", "size = [16, 16]\nazimuth = 10"))
    result = run("scene.toml", *args)
    assert result.exit_code == 0, result.stderr
    assert sorted(p.name for p in Path("out").iterdir()) == [f"{f:03d}.exr" for f in expected]
    for f in expected:
        pixels, _, metadata = read_image(Path(f"out/{f:03d}.exr"))
        assert metadata["fdrender:frame"] == str(f)
        assert float(metadata["fdrender:azimuth"]) == pytest.approx(10 + 100 * f / 3, abs=1e-3)
        assert pixels[..., 3].max() > 0


def test_unknown_section_from_the_command_line_is_labelled_so(tmp_path):
    """A misspelt section in --set is reported as from the 'command line', with the closest section suggested."""
    scene = tmp_path / "scene.toml"
    scene.write_text('[volume]\nphantom = "marschner-lobb"\nshape = [8, 8, 8]\n[output]\npath = "a.exr"\n')
    result = run(str(scene), "--set", "camra.zoom=2")
    assert_failed(result, 'command line: camra: unknown section, did you mean "camera"?')


def test_values_that_would_overflow_float32_are_refused(here):
    """Voxels near 1e37 are refused because their float32 spectrum would overflow, and the message suggests float64
    precision."""
    np.save("v.npy", np.full((8, 8, 8), 1e37, dtype=np.float32))
    result = render_volume("v.npy")
    assert_failed(result, "would overflow float32 spectra", 'render.precision = "float64"')
    assert_nothing_written()


def test_a_default_image_beyond_the_size_limit_is_refused(here):
    """A default image size (200³ at zoom 64) beyond 16384 pixels is refused naming camera.zoom and suggesting
    camera.size."""
    Path("scene.toml").write_text(PHANTOM.replace("size = [16, 16]\n", "zoom = 64\n").replace(
        "shape = [12, 12, 12]", "shape = [200, 200, 200]"))
    result = run("scene.toml")
    assert_failed(result, "camera.zoom", "exceeds 16384", "set camera.size")
    assert_nothing_written()


@pytest.mark.parametrize("limit", ["x", "0.5", "lots"])
def test_a_memory_limit_that_is_no_size_is_a_usage_error(here, limit):
    """--memory-limit values that are not a size ('x', '0.5', 'lots') are usage errors (exit 2)."""
    result = render_phantom(PHANTOM, "--memory-limit", limit)
    assert_failed(result, "Invalid value for '--memory-limit'", exit_code=2)


def test_cache_commands_on_a_file_say_it_is_not_a_directory(here):
    """cache info and cache clear on a regular file are exit 1 saying the cache directory is not a directory."""
    Path("blocker").write_text("not a folder")
    for command in ("info", "clear"):
        result = run("cache", command, "--cache-dir", "blocker")
        assert_failed(result, "blocker: the cache directory is not a directory")


def test_every_command_prints_warnings_as_fdrender_lines(here):
    """A warning raised during validate (output.range ignored in composite mode) is printed as an 'fdrender: warning:'
    line, not as a Python warning with its class name."""
    Path("scene.toml").write_text(PHANTOM.replace('[output]', '[output]\nrange = [0, 1]'))
    result = run("validate", "scene.toml")
    assert result.exit_code == 0
    assert 'fdrender: warning: scene.toml: output.range: ignored with render.mode = "composite"' in result.stderr
    assert "FdrenderWarning" not in result.stderr


def test_values_that_would_overflow_float64_are_refused(here):
    """With render.precision = "float64", voxels near 1e305 (finite, legal float64) used to give a black MIP and
    exit 0, their spectrum having overflowed; they are refused like float32's, advising to rescale."""
    np.save("v.npy", np.full((8, 8, 8), 1e305, dtype=np.float64))
    result = render_volume("v.npy", "--no-cache", "--set", 'render.precision="float64"', "--set", 'render.mode="mip"')
    assert_failed(result, "would overflow float64 spectra (rescale the data)")
    assert_nothing_written()
