"""Inputs that used to end in a traceback end in one line, `fdrender: error: ...` and exit 1: a TIFF resolution
of 0, TOML nested too deeply for the parser, file names longer than the file system takes, and a volume too
large for `fdrender info`'s copies (MemoryError)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cli_support import run

import fdrender.io.volume as volume_module
from fdrender.errors import OutputError
from fdrender.io.image import write_frame
from fdrender.io.volume import load_volume, read_header
from fdrender.renderer.pipeline import Frame
from fdrender.scene import VolumeSpec

LONG = "a" * 300  # over the 255 bytes of a file name


@pytest.fixture
def here(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def one_line(result, start: str) -> None:
    assert result.exit_code == 1, result.stderr
    assert result.stderr.startswith(f"fdrender: error: {start}"), result.stderr
    assert result.stderr.count("\n") == 1


def test_a_tiff_resolution_of_zero_states_no_spacing(here):
    """XResolution 0/1 used to divide by zero in the header reader; it now states no spacing (so the scene's or 1
    applies), and the stack loads."""
    import tifffile

    a = np.arange(120, dtype=np.uint16).reshape(4, 5, 6)
    tifffile.imwrite("z.tif", a, imagej=True, resolution=(1, 1), metadata={"axes": "ZYX"})
    with tifffile.TiffFile("z.tif") as tif:
        offset = tif.pages[0].tags["XResolution"].valueoffset
    blob = bytearray(Path("z.tif").read_bytes())
    blob[offset:offset + 4] = bytes(4)  # numerator 0
    Path("z.tif").write_bytes(bytes(blob))
    assert read_header(VolumeSpec(path=here / "z.tif")).spacing is None
    np.testing.assert_array_equal(load_volume(VolumeSpec(path=here / "z.tif")), a)
    result = run("info", "z.tif")
    assert result.exit_code == 0 and "spacing   not stated" in result.output


@pytest.mark.parametrize("value", ["[" * 5000 + "]" * 5000, "{a = " * 5000 + "1" + "}" * 5000])
def test_toml_nested_too_deeply_is_an_invalid_scene(here, value):
    """Arrays or inline tables 5,000 deep exhaust the TOML parser's recursion: one line naming the file, not a
    RecursionError; the same value given to --set is taken as text and refused as the key's wrong type."""
    Path("deep.toml").write_text(f"x = {value}\n")
    one_line(run("validate", "deep.toml"), "deep.toml: invalid TOML: arrays or inline tables nested too deeply")
    Path("ok.toml").write_text('[volume]\nphantom = "marschner-lobb"\nshape = [8, 8, 8]\n'
                               '[[transfer_function.points]]\nvalue = 0.0\nopacity = 0.5\n')
    one_line(run("validate", "ok.toml", "--set", f"camera.zoom={value}"), "command line: camera.zoom: not a number")


def test_file_names_longer_than_the_file_system_takes_are_one_line_errors(here):
    """A volume path of a 300-byte name is a scene error naming the reason (not 'not found', not a traceback); the
    library refuses it as a VolumeError, and an output name as long as an OutputError."""
    Path("long.toml").write_text(f'[volume]\npath = "{LONG}.npy"\nspacing = [1, 1, 1]\n'
                                 '[[transfer_function.points]]\nvalue = 0.0\nopacity = 0.5\n')
    one_line(run("validate", "long.toml"), "long.toml: volume.path: cannot be looked up (File name too long): ")
    with pytest.raises(volume_module.VolumeError, match=r": cannot be read \(got File name too long; expected a readable"):
        load_volume(VolumeSpec(path=here / f"{LONG}.npy"))
    frame = Frame(rgba=np.zeros((2, 2, 4), np.float32), mode="composite")
    with pytest.raises(OutputError, match=rf"^{here / LONG}.png: cannot write: File name too long$"):
        write_frame(here / f"{LONG}.png", frame)


def test_memory_running_out_in_info_is_one_line(here, monkeypatch):
    """A volume whose header fits but whose copies for `fdrender info` do not: the MemoryError is reported as the
    volume being too large to describe, exit 1."""
    np.save("v.npy", np.zeros((4, 4, 4), np.float32))

    def exhausted(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr(volume_module, "_load", exhausted)
    one_line(run("info", "v.npy"), f"{here / 'v.npy'}: too large to describe (got a numpy .npy volume of (4, 4, 4) float32; ")


@pytest.mark.parametrize("command", [(), ("validate",)])
def test_a_sampling_distance_that_asks_for_too_many_slices_is_refused_before_allocating(here, command):
    """sampling_distance = 1e-6 lies in the documented range but asks for ~10^7 slices of a 24^3 box: render and
    validate refuse it in one line naming the key and the smallest distance that fits, before the view's sample
    arrays are made (they used to take gigabytes, then fail with advice about zoom), and nothing is written."""
    (here / "s.toml").write_text('[volume]\nphantom = "marschner-lobb"\nshape = [24, 24, 24]\n'
                                 '[render]\nmode = "mip"\nsampling_distance = 1e-6\n[output]\npath = "x.png"\n')
    result = run(*command, "s.toml")
    one_line(result, "s.toml: render.sampling_distance: this view would take ")
    assert "(got 1e-06; expected at least " in result.stderr and "200000 slices at most" in result.stderr
    assert not (here / "x.png").exists()
