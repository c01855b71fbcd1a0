"""Outputs that cannot lose data: a short write (a full disk) is an error that keeps the old file, --skip-existing
renders again a frame that does not decode whole, and frame patterns and output paths that would overwrite
another frame or the volume are refused before anything is rendered."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from cli_support import run

from fdrender.errors import OutputError, VolumeError
from fdrender.io import image
from fdrender.run import frames as frames_module
from fdrender.run import orbit
from fdrender.run.load import load_scene

SCENE = """\
[volume]
phantom = "marschner-lobb"
shape = [10, 10, 10]

[camera]
size = [24, 24]

[[transfer_function.points]]
value = 0.0
opacity = 0.0
[[transfer_function.points]]
value = 1.0
opacity = 0.5

[output]
path = "out/f_{frame:02d}.png"

[orbit]
frames = 2
"""

# A PNG of noise over a file size limit: the kernel refuses the bytes past it (EFBIG once SIGXFSZ is ignored),
# as a full disk refuses them (ENOSPC); OIIO's PNG writer then reports success with a cut file.
FULL_DISK = textwrap.dedent("""
    import resource, signal, sys
    import numpy as np
    from fdrender.errors import OutputError
    from fdrender.io.image import write_frame
    from fdrender.renderer.pipeline import Frame
    rgba = np.random.default_rng(0).uniform(0, 1, (256, 256, 4)).astype(np.float32)
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (8192, 8192))
    for target in sys.argv[1:]:
        try:
            write_frame(target, Frame(rgba=rgba, mode="composite"))
            print("written")
        except OutputError as err:
            print(err)
""")


@pytest.fixture
def here(tmp_path, monkeypatch):
    """tmp_path as the current folder, holding scene.toml (two 24x24 PNG frames into out/)."""
    monkeypatch.chdir(tmp_path)
    Path("scene.toml").write_text(SCENE)
    return tmp_path


def test_a_write_cut_short_by_the_file_system_is_an_error_and_keeps_the_old_file(tmp_path):
    """Under an 8 KiB file size limit (the file system refusing bytes as a full disk does) a PNG and an EXR write
    each fail with an OutputError naming the path; the old frames are left bit for bit and no temporary file stays
    behind. PNG used to print nothing and leave an 8,192-byte file in the old one's place."""
    targets = [tmp_path / "frame.png", tmp_path / "frame.exr"]
    for target in targets:
        target.write_bytes(b"the previous frame")
    done = subprocess.run([sys.executable, "-c", FULL_DISK, *map(str, targets)], capture_output=True, text=True,
                          timeout=120)
    lines = done.stdout.splitlines()
    assert len(lines) == 2, done.stdout + done.stderr
    for target, line in zip(targets, lines):
        assert line.startswith(f"{target}: cannot write: "), line
        assert target.read_bytes() == b"the previous frame"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(t.name for t in targets)


def test_the_cli_exits_1_when_the_written_png_does_not_read_back(here, monkeypatch):
    """A writer that says it succeeded but left a cut file (what OIIO's PNG writer does on a full disk) is caught
    by reading the file back: exit 1, one error line, the earlier frame kept."""
    assert run("scene.toml", "--no-cache", "-q").exit_code == 0
    before = Path("out/f_00.png").read_bytes()
    real = image._oiio_write

    def cut(tmp, fmt, spec, pixels):
        failure = real(tmp, fmt, spec, pixels)
        Path(tmp).write_bytes(Path(tmp).read_bytes()[:200])
        return failure

    monkeypatch.setattr(image, "_oiio_write", cut)
    result = run("scene.toml", "--no-cache", "-q")
    assert result.exit_code == 1
    assert result.stderr.startswith("fdrender: error: out/f_00.png: cannot write: the written file does not read "
                                    "back whole (")
    assert result.stderr.endswith("is the disk full?)\n") and result.stderr.count("\n") == 1
    assert Path("out/f_00.png").read_bytes() == before


def test_skip_existing_renders_again_a_frame_that_does_not_decode_whole(here):
    """A PNG cut in its pixel data keeps a header and metadata that read fine (this scene's hash, this version);
    --skip-existing must not trust it: it is rendered again, and the other frame, whole, is skipped."""
    scene = load_scene(Path("scene.toml"))
    orbit.render_to_files(scene)
    whole = Path("out/f_01.png").read_bytes()
    Path("out/f_01.png").write_bytes(whole[:-40])  # the end of the pixel data and IEND
    assert image.read_metadata(Path("out/f_01.png"))["scene_hash"]  # the header reads, the pixels do not
    reason = frames_module.reason_to_render(scene, 1)
    assert reason.startswith("frame 1: out/f_01.png does not decode completely, rendering it again (")
    summary = orbit.render_to_files(scene, skip_existing=True)
    assert summary.skipped == [0] and [w.frame for w in summary.written] == [1]
    assert image.incomplete(Path("out/f_01.png")) is None
    pixels, _, _ = image.read_image(Path("out/f_01.png"))
    assert pixels.shape == (24, 24, 4) and pixels[..., 3].max() > 0.1  # a picture again


def test_a_frame_pattern_that_maps_two_frames_to_one_file_is_refused_before_rendering(here):
    """{frame:.0e} names frames 10 and 11 alike ('1e+01'): the scene is refused, naming both frames and the file,
    and nothing is written (it used to report twelve frames written and leave eleven files)."""
    result = run("scene.toml", "--no-cache", "--set", 'output.path="out/f{frame:.0e}.png"', "--set", "orbit.frames=12")
    assert result.exit_code == 1
    assert result.stderr == ('fdrender: error: command line: output.path: frames 10 and 11 map to one file, '
                             'out/f1e+01.png (got "out/f{frame:.0e}.png"; expected a {frame} format that gives every '
                             'frame its own name)\n')
    assert not Path("out").exists()


@pytest.mark.parametrize(("pattern", "what"), [
    ("out/f{frame:c}.png", "a NUL character in the file name"),
    ("out/f{frame:>9999}.png", "unsupported placeholder format {frame:>9999}"),
    ("out/f{frame!r}.png", "unsupported placeholder format {frame!r}"),
    ("out/" + "a" * 300 + "{frame}.png", "a file or folder name of 305 bytes"),
])
def test_frame_names_no_file_system_takes_are_one_line_errors(here, pattern, what):
    """A NUL from {frame:c}, a width of thousands, a conversion, a name over the file system's 255 bytes: each
    used to fail (or allocate) only when a frame was written, some with a traceback; now the scene check refuses
    it in one line, exit 1."""
    result = run("validate", "scene.toml", "--set", f'output.path="{pattern}"')
    assert result.exit_code == 1
    assert result.stderr.startswith(f"fdrender: error: command line: output.path: {what} (got ")
    assert result.stderr.count("\n") == 1


def test_an_output_path_that_is_the_volume_or_its_data_file_is_refused(here):
    """A NRRD volume named v.png (its content names the format) rendered to v.png, and a detached header whose data
    file is out.exr rendered to out.exr: both refused before rendering, naming the file; the volume is intact."""
    Path("v.png").write_bytes(b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 4 4 4\nencoding: raw\n\n" + bytes(range(64)))
    before = Path("v.png").read_bytes()
    Path("scene.toml").write_text(SCENE.replace('phantom = "marschner-lobb"\nshape = [10, 10, 10]', 'path = "v.png"'))
    result = run("scene.toml", "--no-cache", "--set", "orbit.frames=1", "--set", 'output.path="v.png"')
    assert result.exit_code == 1
    assert result.stderr.startswith("fdrender: error: v.png: output.path: frame 0 would overwrite the volume's file ")
    assert Path("v.png").read_bytes() == before

    Path("out.exr").write_bytes(bytes(64))
    Path("v.nhdr").write_text("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 4 4 4\nencoding: raw\ndata file: out.exr\n\n")
    scene = load_scene(Path("scene.toml"), ('volume.path="v.nhdr"', "orbit.frames=1", 'output.path="out.exr"'))
    with pytest.raises(OutputError, match=r"^out.exr: output.path: frame 0 would overwrite the volume's file .*out.exr"):
        orbit.render_to_files(scene)
    assert Path("out.exr").read_bytes() == bytes(64)


def test_a_frame_with_non_finite_pixels_is_refused_not_written(here, monkeypatch):
    """Should an overflow the volume checks did not foresee reach the image, the frame is refused with the count of
    bad pixels rather than written (as black, once PNG clips it)."""
    from fdrender.renderer import pipeline

    real = pipeline.render_frame

    def overflowing(*args, **kwargs):
        frame = real(*args, **kwargs)
        frame.rgba[0, :, :3] = np.inf  # a row of 24 pixels, 3 channels each
        return frame

    monkeypatch.setattr(pipeline, "render_frame", overflowing)
    with pytest.raises(VolumeError) as info:
        orbit.render_to_files(load_scene(Path("scene.toml")), [0])
    assert str(info.value) == ("scene.toml: frame 0: the rendered image holds non-finite values (got 72 NaN or "
                               "infinite of 2304; expected finite pixels: rescale the volume's values)")
    assert not Path("out/f_00.png").exists()
