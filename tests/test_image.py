"""image: EXR/PNG round trips with exact values, PNG alpha and range mapping, atomic writes."""

import os

import numpy as np
import pytest

import fdrender.io.image as image
from fdrender.errors import OutputError
from fdrender.io.image import read_image, write_frame
from fdrender.renderer.pipeline import Frame

# the straight-alpha rule of the linear values, without a background (the defaults are tests/test_outputs.py's)
LINEAR = {"background": None, "encoding": "linear"}
# mip and xray values: the gray map's code values are t itself, sRGB-encoded as a viewer shows them
VALUES = {"background": None}

def composite_frame(h=5, w=7, seed=0):
    rng = np.random.default_rng(seed)
    alpha = rng.uniform(0.0, 1.0, (h, w)).astype(np.float32)
    alpha[0, 0] = 0.0  # a background pixel
    straight = rng.uniform(0.0, 1.0, (h, w, 3)).astype(np.float32)
    rgba = np.concatenate([straight * alpha[..., None], alpha[..., None]], axis=2).astype(np.float32)
    return Frame(rgba=rgba, mode="composite")


def value_frame(values, mode="mip", alpha=None):
    values = np.asarray(values, dtype=np.float32)
    a = np.ones_like(values) if alpha is None else np.asarray(alpha, dtype=np.float32)
    rgba = np.stack([values, values, values, a], axis=2)
    return Frame(rgba=rgba, mode=mode)


def leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


# --- EXR -----------------------------------------------------------------------------------------


def test_exr_round_trip_rgba_aovs_metadata_exact(tmp_path):
    """An EXR keeps RGBA (negative, HDR and below-half-range values) and every AOV bit for bit as float32, prefixes
    metadata keys with 'fdrender:' once, compresses with zip, and leaves no temporary file."""
    rng = np.random.default_rng(7)
    h, w = 6, 9
    rgba = rng.normal(0.0, 3.0, (h, w, 4)).astype(np.float32)  # HDR and negative values survive too
    rgba[1, 2, 0] = 1e-30  # below half's range: float, not half, is written
    aovs = {name: rng.normal(0, 100, (h, w)).astype(np.float32) for name in ("Z", "N.X", "N.Y", "N.Z")}
    frame = Frame(rgba=rgba, mode="composite", aovs=aovs)
    write_frame(tmp_path / "f.exr", frame, metadata={"scene": "ml.toml", "frame": 3, "fdrender:version": "0.1"})

    pixels, channels, meta = read_image(tmp_path / "f.exr")
    assert channels[:4] == ["R", "G", "B", "A"]
    assert sorted(channels[4:]) == ["N.X", "N.Y", "N.Z", "Z"]
    assert pixels.dtype == np.float32 and pixels.shape == (h, w, 8)
    np.testing.assert_array_equal(pixels[..., :4], rgba)
    for name, plane in aovs.items():
        np.testing.assert_array_equal(pixels[..., channels.index(name)], plane)
    assert meta["fdrender:scene"] == "ml.toml"
    assert meta["fdrender:frame"] == "3"
    assert meta["fdrender:version"] == "0.1"  # an already-prefixed key is not prefixed twice
    assert meta["compression"] == "zip"
    assert leftovers(tmp_path) == []


def test_exr_extension_is_case_insensitive(tmp_path):
    """A path ending in .EXR is written and read back as an EXR with the same pixels."""
    frame = composite_frame()
    write_frame(tmp_path / "F.EXR", frame)
    pixels, channels, _ = read_image(tmp_path / "F.EXR")
    assert channels == ["R", "G", "B", "A"]
    np.testing.assert_array_equal(pixels, frame.rgba)


# --- PNG -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("bits", [8, 16])
def test_png_composite_is_straight_alpha(tmp_path, bits):
    """A composite frame's premultiplied colour is written to PNG as straight colour (divided by alpha, clipped,
    rounded) at 8 and 16 bits, a pixel of alpha 0 as colour 0 rather than NaN, and the metadata as a text chunk."""
    frame = composite_frame()
    write_frame(tmp_path / "c.png", frame, bit_depth=bits, metadata={"scene": "s.toml"}, **LINEAR)
    pixels, channels, meta = read_image(tmp_path / "c.png")
    top = (1 << bits) - 1
    assert channels == ["R", "G", "B", "A"] and pixels.shape == (5, 7, 4)
    rgba = frame.rgba.astype(np.float64)
    a = rgba[..., 3:]
    expected_rgb = np.where(a > 0, rgba[..., :3] / np.where(a > 0, a, 1), 0.0)
    expected = np.rint(np.clip(np.concatenate([expected_rgb, a], axis=2), 0, 1) * top)
    np.testing.assert_array_equal(np.rint(pixels.astype(np.float64) * top), expected)
    assert np.all(pixels[0, 0] == 0.0)  # A = 0: colour 0, not NaN
    assert meta["fdrender:scene"] == "s.toml"  # as a PNG text chunk


def test_png_8_bit_known_values(tmp_path):
    """Two pixels worked by hand: premultiplied (0.25, 0.1, 0.6) at alpha 0.5 becomes (128, 51, 255, 128), and
    out-of-range values clip to 0 and 255."""
    # premultiplied (0.25, 0.1, 0.6) at A = 0.5 -> straight (0.5, 0.2, 1.2 -> clipped 1.0)
    rgba = np.array([[[0.25, 0.1, 0.6, 0.5], [2.0, -1.0, 0.0, 1.0]]], dtype=np.float32)
    write_frame(tmp_path / "k.png", Frame(rgba=rgba, mode="composite"), **LINEAR)
    pixels, _, _ = read_image(tmp_path / "k.png")
    np.testing.assert_array_equal(np.rint(pixels * 255).astype(int),
                                  [[[128, 51, 255, 128], [255, 0, 0, 255]]])


def test_png_16_bit_keeps_more_levels(tmp_path):
    """A 1000-step ramp written at 16 bits keeps all 1000 levels, each the rounded value times 65535."""
    ramp = np.linspace(0, 1, 1000, dtype=np.float32)[None, :]
    write_frame(tmp_path / "r.png", value_frame(ramp), bit_depth=16, value_range=(0.0, 1.0), **VALUES)
    pixels, _, _ = read_image(tmp_path / "r.png")
    assert len(np.unique(pixels[..., 0])) == 1000
    np.testing.assert_array_equal(np.rint(pixels[0, :, 0] * 65535), np.rint(ramp[0].astype(np.float64) * 65535))


@pytest.mark.parametrize("mode", ["mip", "xray"])
def test_png_value_range_mapping(tmp_path, mode):
    """For MIP and x-ray frames, value_range (0, 3) maps values linearly to grey (1.5 -> 128) and clips below and
    above, with alpha 1."""
    values = [[-1.0, 0.0, 1.5, 3.0, 10.0]]
    write_frame(tmp_path / "v.png", value_frame(values, mode), value_range=(0.0, 3.0), **VALUES)
    pixels, _, _ = read_image(tmp_path / "v.png")
    np.testing.assert_array_equal(np.rint(pixels[0, :, 0] * 255), [0, 0, 128, 255, 255])
    np.testing.assert_array_equal(pixels[0, :, 0], pixels[0, :, 2])
    assert np.all(pixels[..., 3] == 1.0)


def test_png_auto_range_uses_covered_pixels_only(tmp_path):
    """Without value_range the grey scale spans the covered pixels only: a value of 100 where alpha is 0 does not set
    the range."""
    values = [[100.0, 2.0, 4.0, 6.0]]
    alpha = [[0.0, 1.0, 1.0, 1.0]]  # the 100 lies outside the volume's box: it must not set the range
    write_frame(tmp_path / "a.png", value_frame(values, "mip", alpha), bit_depth=16, **VALUES)
    pixels, _, _ = read_image(tmp_path / "a.png")
    np.testing.assert_array_equal(np.rint(pixels[0, :, 0] * 65535), [0, 0, 32768, 65535])
    # (pixel 0: A = 0 and no background, so no colour: straight RGB is 0 where nothing covers the pixel)
    np.testing.assert_array_equal(pixels[0, :, 3], [0.0, 1.0, 1.0, 1.0])  # alpha as given


def test_png_constant_image_is_zero(tmp_path):
    """A constant x-ray image, whose automatic range is empty, is written as black with alpha 1 instead of dividing
    by zero."""
    write_frame(tmp_path / "z.png", value_frame(np.full((2, 3), 5.0), "xray"), **VALUES)
    pixels, _, _ = read_image(tmp_path / "z.png")
    assert np.all(pixels[..., :3] == 0.0) and np.all(pixels[..., 3] == 1.0)


def test_png_bad_options(tmp_path):
    """A bit depth other than 8 or 16, an empty value range and a mode with no PNG mapping raise OutputError saying
    what was given, and no file is left."""
    frame = value_frame(np.zeros((2, 2)))
    with pytest.raises(OutputError, match=r"invalid PNG bit depth \(got 12; expected 8 or 16\)"):
        write_frame(tmp_path / "b.png", frame, bit_depth=12)
    with pytest.raises(OutputError, match=r"invalid value range \(got \(3.0, 3.0\); expected finite lo < hi\)"):
        write_frame(tmp_path / "b.png", frame, value_range=(3.0, 3.0))
    with pytest.raises(OutputError, match="cannot map mode 'weird' to PNG"):
        write_frame(tmp_path / "b.png", Frame(rgba=frame.rgba, mode="weird"))
    assert list(tmp_path.iterdir()) == []


def test_bad_frames(tmp_path):
    """Writing a frame that is not RGBA, an AOV of another size, or an AOV named like a colour channel raises
    OutputError naming the problem."""
    with pytest.raises(OutputError, match=r"not an RGBA image \(got rgba of shape \(2, 2, 3\)"):
        write_frame(tmp_path / "f.exr", Frame(rgba=np.zeros((2, 2, 3), np.float32), mode="composite"))
    with pytest.raises(OutputError, match=r"AOV 'Z' does not match the image \(got shape \(3, 2\)"):
        write_frame(tmp_path / "f.exr", Frame(rgba=np.zeros((2, 2, 4), np.float32), mode="composite",
                                            aovs={"Z": np.zeros((3, 2), np.float32)}))
    with pytest.raises(OutputError, match="invalid AOV name"):
        write_frame(tmp_path / "f.exr", Frame(rgba=np.zeros((2, 2, 4), np.float32), mode="composite",
                                            aovs={"A": np.zeros((2, 2), np.float32)}))


# --- atomic writes -------------------------------------------------------------------------------


def test_unknown_extension(tmp_path):
    """An unknown image extension is refused with the path, the extension and the supported ones, and nothing is
    written."""
    with pytest.raises(OutputError) as info:
        write_frame(tmp_path / "f.tiff", composite_frame())
    msg = str(info.value)
    assert msg.startswith(str(tmp_path / "f.tiff")) and "unknown image format (got extension '.tiff'" in msg
    assert ".exr, .png" in msg
    assert list(tmp_path.iterdir()) == []


def test_missing_folder(tmp_path):
    """Writing into a folder that does not exist raises OutputError naming the path and saying the folder does not
    exist."""
    target = tmp_path / "no" / "such" / "f.exr"
    with pytest.raises(OutputError, match="does not exist") as info:
        write_frame(target, composite_frame())
    assert str(target) in str(info.value)


def test_parent_is_a_file(tmp_path):
    """Writing below a regular file raises OutputError saying it is not a folder."""
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="is not a folder"):
        write_frame(tmp_path / "file" / "f.png", composite_frame())


def test_destination_is_a_folder(tmp_path):
    """Writing to a path that is a folder raises OutputError saying it is a folder."""
    (tmp_path / "out.exr").mkdir()
    with pytest.raises(OutputError, match="it is a folder"):
        write_frame(tmp_path / "out.exr", composite_frame())


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root writes anywhere")
def test_unwritable_folder(tmp_path):
    """Writing into a read-only folder (for users other than root) raises OutputError saying it is not writable and
    leaves the folder empty."""
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        with pytest.raises(OutputError, match="not writable"):
            write_frame(folder / "f.exr", composite_frame())
        assert list(folder.iterdir()) == []
    finally:
        folder.chmod(0o755)


@pytest.mark.parametrize("name", ["keep.exr", "keep.png"])
def test_failed_write_leaves_no_temp_and_keeps_old_file(tmp_path, monkeypatch, name):
    """When the write fails after the temporary file is complete (fsync: disk full), the error says why, the old file
    keeps its content and no temporary is left, for EXR and PNG."""
    target = tmp_path / name
    target.write_bytes(b"old content")

    def broken_fsync(path):  # fails after OIIO has written the whole temporary file
        assert path.exists() and path.name.startswith(".") and path.name.endswith(".tmp" + target.suffix)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(image, "_fsync_file", broken_fsync)
    with pytest.raises(OutputError) as info:
        write_frame(target, composite_frame())
    assert str(info.value) == f"{target}: cannot write: No space left on device"
    assert target.read_bytes() == b"old content"
    assert leftovers(tmp_path) == []


def test_oiio_failure_is_reported_and_cleaned_up(tmp_path, monkeypatch):
    """An OpenImageIO failure is reported with its message, the half-written temporary is removed and the old file is
    kept."""
    target = tmp_path / "f.exr"
    target.write_bytes(b"old")

    def failing(tmp, fmt, spec, pixels):
        tmp.write_bytes(b"half an image")
        return "simulated OIIO failure"

    monkeypatch.setattr(image, "_oiio_write", failing)
    with pytest.raises(OutputError, match=r"f\.exr: cannot write: simulated OIIO failure"):
        write_frame(target, composite_frame())
    assert target.read_bytes() == b"old" and leftovers(tmp_path) == []


def test_successful_write_replaces_existing_file(tmp_path):
    """A successful write replaces an existing file with a valid PNG and leaves nothing else in the folder."""
    target = tmp_path / "f.png"
    target.write_bytes(b"old")
    write_frame(target, composite_frame())
    assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png"]


def test_read_missing_image(tmp_path):
    """Reading an image that does not exist raises an FdrenderError saying it cannot be read."""
    from fdrender.errors import FdrenderError

    with pytest.raises(FdrenderError, match="cannot read image"):
        read_image(tmp_path / "nope.exr")
