"""Outputs people use directly: backgrounds in every mode, honest PNG colour, colour maps and bars, steady orbit
ranges, movies, the starter scene, the band-limit warning, and the smaller CLI answers (docs/scene.md's [output])."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from cli_support import run

import fdrender.io.image as image
from fdrender.errors import OutputError
from fdrender.renderer import colormap
from fdrender.renderer import bandlimit, spectrum
from fdrender.renderer.pipeline import Frame


@pytest.fixture
def here(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def blob(n: int = 16, sigma: float = 0.3) -> np.ndarray:
    z, y, x = np.mgrid[-1:1:n * 1j, -1:1:n * 1j, -1:1:n * 1j]
    return np.exp(-(x * x + y * y + z * z) / (2 * sigma * sigma)).astype(np.float32)


def ball(n: int = 32) -> np.ndarray:
    z, y, x = np.mgrid[-1:1:n * 1j, -1:1:n * 1j, -1:1:n * 1j]
    return x * x + y * y + z * z < 0.5


def write_scene(mode: str, extra: str = "", output: str = "out.png", volume: str = "blob.npy") -> None:
    if not Path("blob.npy").exists():
        np.save("blob.npy", blob())
    render = f'mode = "{mode}"' + ("\niso_value = 0.5" if mode == "iso" else "")
    tf = "" if mode != "composite" else ("[transfer_function]\npoints = [{ value = 0.1, opacity = 0.0 }, "
                                         "{ value = 1.0, color = [1, 0.5, 0.25], opacity = 0.5 }]\n")
    Path("scene.toml").write_text(f'[volume]\npath = "{volume}"\n[camera]\nsize = [24, 20]\n[render]\n{render}\n'
                                  f'{tf}[output]\npath = "{output}"\n{extra}')


def png_chunks(path: Path) -> dict[str, bytes]:
    data, chunks, at = path.read_bytes(), {}, 8
    while at < len(data):
        (length,) = struct.unpack(">I", data[at:at + 4])
        chunks[data[at + 4:at + 8].decode()] = data[at + 8:at + 8 + length]
        at += 12 + length
    return chunks


def pixels_of(path: Path) -> np.ndarray:
    return np.rint(image.read_image(path)[0] * 255)


# --- backgrounds --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["composite", "mip", "xray", "iso"])
def test_png_default_background_is_opaque_black_in_every_mode(here, mode):
    """Without render.background every mode's PNG is opaque (A = 255 everywhere) and black where no ray meets the
    volume (the corner), while the EXR of the same frame keeps the coverage in A (0 at the corner)."""
    write_scene(mode)
    assert run("scene.toml", "--no-cache").exit_code == 0
    png = pixels_of(Path("out.png"))
    assert np.all(png[..., 3] == 255) and np.all(png[0, 0, :3] == 0)
    write_scene(mode, output="out.exr")
    assert run("scene.toml", "--no-cache").exit_code == 0
    exr = image.read_image(Path("out.exr"))[0]
    assert exr[0, 0, 3] == 0.0


def test_mip_png_is_composited_over_the_background_and_its_exr_is_not(here):
    """A white background under a mip: the uncovered corner is white (255) in the PNG, no warning says it is
    ignored; the EXR keeps raw values (the corner 0, A = 0) whatever the background."""
    write_scene("mip", output="out.png")
    Path("scene.toml").write_text(Path("scene.toml").read_text().replace('[render]\n', '[render]\nbackground = [1, 1, 1]\n'))
    result = run("scene.toml", "--no-cache")
    assert result.exit_code == 0 and "background" not in result.stderr
    png = pixels_of(Path("out.png"))
    assert png[0, 0].tolist() == [255, 255, 255, 255]
    assert run("scene.toml", "--no-cache", "-o", "out.exr").exit_code == 0
    exr = image.read_image(Path("out.exr"))[0]
    assert exr[0, 0].tolist() == [0.0, 0.0, 0.0, 0.0] and exr[10, 12, 3] == 1.0


def test_a_transparent_background_keeps_the_png_transparent(here):
    """background = [0, 0, 0, 0] is the way to a transparent PNG: the corner's A is 0."""
    write_scene("composite", extra="")
    Path("scene.toml").write_text(Path("scene.toml").read_text().replace('[render]\n', '[render]\nbackground = [0, 0, 0, 0]\n'))
    assert run("scene.toml", "--no-cache").exit_code == 0
    assert pixels_of(Path("out.png"))[0, 0, 3] == 0


def test_background_mixes_in_linear_light():
    """Half coverage of a linear 1.0 over opaque black is linear 0.5: sRGB code round(255 * 0.7354) = 188."""
    rgba = np.zeros((1, 1, 4), np.float32)
    rgba[..., :3], rgba[..., 3] = 0.5, 0.5  # premultiplied white at half coverage
    straight, _ = image.display_rgba(Path("x.png"), Frame(rgba=rgba, mode="composite"))
    np.testing.assert_allclose(straight[0, 0], [0.5, 0.5, 0.5, 1.0])
    assert round(float(colormap.srgb_encode(np.array(0.5))) * 255) == 188


# --- PNG colour ---------------------------------------------------------------------------------------------


def test_png_is_srgb_encoded_and_says_so_or_linear_and_says_that(tmp_path):
    """Linear 0.5 is written as sRGB code 188 with the sRGB chunk (and gAMA 1/2.2); with encoding = "linear" it is
    written as 128 with gAMA 1.0 and no sRGB chunk, so neither file declares what its values are not."""
    rgba = np.zeros((2, 2, 4), np.float32)
    rgba[...] = (0.5, 0.5, 0.5, 1.0)
    frame = Frame(rgba=rgba, mode="composite")
    image.write_frame(tmp_path / "s.png", frame)
    image.write_frame(tmp_path / "l.png", frame, encoding="linear")
    s, l = png_chunks(tmp_path / "s.png"), png_chunks(tmp_path / "l.png")
    assert "sRGB" in s and struct.unpack(">I", s["gAMA"])[0] == 45455
    assert "sRGB" not in l and "cHRM" not in l and struct.unpack(">I", l["gAMA"])[0] == 100000
    assert pixels_of(tmp_path / "s.png")[0, 0, 0] == 188 and pixels_of(tmp_path / "l.png")[0, 0, 0] == 128


def test_srgb_curve_round_trips_and_matches_the_standard():
    """IEC 61966-2-1: encode(0.0031308) = 0.04045, encode(1) = 1, encode(0.18) = 0.4614; decode inverts encode."""
    x = np.linspace(0, 1, 1001)
    np.testing.assert_allclose(colormap.srgb_decode(colormap.srgb_encode(x)), x, atol=1e-12)
    np.testing.assert_allclose(colormap.srgb_encode(np.array([0.0031308, 1.0, 0.18])), [0.04045, 1.0, 0.46135],
                               atol=2e-5)


# --- colour maps and the colour bar -------------------------------------------------------------------------


def ramp_frame(w: int = 64, h: int = 40) -> Frame:
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., :3] = np.linspace(0, 1, w, dtype=np.float32)[None, :, None]
    return Frame(rgba=rgba, mode="mip")


@pytest.mark.parametrize("name, low, high", [
    ("viridis", (68, 1, 84), (253, 231, 37)), ("magma", (0, 0, 4), (252, 253, 191)),
    ("inferno", (0, 0, 4), (252, 255, 164)), ("plasma", (13, 8, 135), (240, 249, 33)),
    ("cividis", (0, 34, 78), (254, 232, 56)), ("gray", (0, 0, 0), (255, 255, 255)),
])
def test_colormap_ends_are_the_published_maps(tmp_path, name, low, high):
    """A mip ramp over [0, 1] through each map: the first and last columns are the map's published end colours
    (matplotlib's viridis family, cividis, gray) in sRGB code values, within one step."""
    image.write_frame(tmp_path / "m.png", ramp_frame(), value_range=(0.0, 1.0), colormap=name)
    px = pixels_of(tmp_path / "m.png")
    np.testing.assert_allclose(px[5, 0, :3], low, atol=1)
    np.testing.assert_allclose(px[5, -1, :3], high, atol=1)


def test_colorbar_is_a_strip_with_the_map_and_its_labels(tmp_path):
    """With a colour bar the PNG is wider by colorbar_width(H); the bar's top is the map at 1, its bottom at 0, and
    text is drawn beside it (pixels that are not the background)."""
    frame = ramp_frame(w=80, h=96)
    image.write_frame(tmp_path / "c.png", frame, value_range=(0.0, 1.0), colormap="viridis", colorbar="HU")
    px = pixels_of(tmp_path / "c.png")
    assert px.shape[1] == 80 + image.colorbar_width(96)
    margin, bar, _ = image._colorbar_layout(96)
    x = 80 + margin + bar // 2
    np.testing.assert_allclose(px[margin, x, :3], (253, 231, 37), atol=2)
    np.testing.assert_allclose(px[96 - margin - 1, x, :3], (68, 1, 84), atol=2)
    labels = px[:, 80 + 2 * margin + bar:, :3]
    assert labels.min() == 0 and labels.max() > 200 and (labels > 128).sum() > 20  # white text on black


# --- steady ranges ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["mip", "xray"])
def test_an_orbit_uses_one_range_bounded_from_the_volume_and_records_it(here, mode):
    """Every frame of a mip or xray orbit records the same range: mip [min, max] of the voxels, xray [0, D max]
    with D the box's diagonal in voxel units (16 sqrt 3); `fdrender info` prints it with its rule."""
    write_scene(mode, output="o/f_{frame}.png")
    Path("scene.toml").write_text(Path("scene.toml").read_text() + "[orbit]\nframes = 3\n")
    assert run("scene.toml", "--no-cache").exit_code == 0
    recorded = {image.read_metadata(Path(f"o/f_{f}.png"))["range"] for f in range(3)}
    assert len(recorded) == 1
    lo, hi = (float(v) for v in recorded.pop().split())
    voxels = blob()
    expected = (float(voxels.min()), float(voxels.max())) if mode == "mip" else (0.0, 16 * 3 ** 0.5 * float(voxels.max()))
    np.testing.assert_allclose((lo, hi), expected, rtol=1e-6)
    shown = run("info", "o/f_1.png").stdout
    assert f"range: {lo!r} {hi!r}" in shown and f"range_rule: orbit: {mode} bound from the volume" in shown


def test_one_frame_keeps_its_own_range_and_records_it(here):
    """A single mip frame maps its own min..max (the rule says so), and output.range wins where it is given."""
    write_scene("mip")
    assert run("scene.toml", "--no-cache").exit_code == 0
    meta = image.read_metadata(Path("out.png"))
    assert meta["range_rule"] == "frame min..max" and float(meta["range"].split()[1]) <= 1.0
    assert run("scene.toml", "--no-cache", "--set", "output.range=[0, 2]").exit_code == 0
    meta = image.read_metadata(Path("out.png"))
    assert meta["range"] == "0.0 2.0" and meta["range_rule"] == "output.range"


# --- movies -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_an_orbit_movie_decodes_to_its_frames(here, suffix):
    """output.movie holds the orbit's frames in order: decoded, each is within 6 codes (mean) of its PNG; a movie
    is whole or absent (no temporary file is left)."""
    pytest.importorskip("imageio_ffmpeg")
    from fdrender.io import movie

    write_scene("mip", output="o/f_{frame}.png", extra=f'movie = "orbit{suffix}"\nfps = 10\n')
    Path("scene.toml").write_text(Path("scene.toml").read_text() + "[orbit]\nframes = 4\n")
    result = run("scene.toml", "--no-cache")
    assert result.exit_code == 0 and f"wrote movie orbit{suffix}" in result.stderr
    decoded = movie.read_movie(Path(f"orbit{suffix}"))
    pngs = movie.png_frames([Path(f"o/f_{f}.png") for f in range(4)])
    assert len(decoded) == 4
    for got, want in zip(decoded, pngs, strict=True):
        assert np.abs(got[:20, :24].astype(float) - want).mean() < 6
    assert sorted(p.name for p in here.iterdir() if p.name.startswith(".")) == []


def test_movie_command_and_its_errors(here, monkeypatch):
    """`fdrender movie` writes the PNGs given as a movie; an unknown extension is a usage error (exit 2), and
    without imageio-ffmpeg the message says how to install it."""
    pytest.importorskip("imageio_ffmpeg")
    for f in range(2):
        image.write_frame(Path(f"f{f}.png"), ramp_frame(w=30, h=20), value_range=(0.0, 1.0 + f))
    result = run("movie", "f0.png", "f1.png", "-o", "m.webm", "--fps", "5")
    assert result.exit_code == 0 and Path("m.webm").stat().st_size > 0
    assert run("movie", "f0.png", "-o", "m.avi").exit_code == 2
    import builtins

    real_import = builtins.__import__

    def no_ffmpeg(name, *args, **kwargs):
        if name == "imageio_ffmpeg":
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ffmpeg)
    result = run("movie", "f0.png", "-o", "n.mp4")
    assert result.exit_code == 1 and "pip install 'fdrender[movie]'" in result.stderr and not Path("n.mp4").exists()


def test_movie_needs_png_frames(here):
    """output.movie with EXR frames is a scene error naming both keys' rule."""
    write_scene("mip", output="o/f_{frame}.exr", extra='movie = "orbit.mp4"\n')
    Path("scene.toml").write_text(Path("scene.toml").read_text() + "[orbit]\nframes = 2\n")
    result = run("validate", "scene.toml")
    assert result.exit_code == 1 and "output.movie: needs PNG frames" in result.stderr


# --- the starter scene --------------------------------------------------------------------------------------


def test_new_writes_a_starter_scene_that_renders(here):
    """`fdrender new sphere.npy` writes a scene (a boolean mask: iso at 0.5, window "hann", a zoom for ~512 pixels, at most 8)
    that validates; `fdrender sphere.npy` renders that scene unwritten; validate on a volume points to both."""
    np.save("sphere.npy", ball(16))
    result = run("new", "sphere.npy", "-o", "s.toml")
    assert result.exit_code == 0, result.stderr
    text = Path("s.toml").read_text()
    assert 'path = "sphere.npy"' in text and 'window = "hann"' in text and "iso_value = 0.5" in text
    assert "zoom = 8 " in text  # 512 / (16 sqrt 3) = 18.5, held to the largest starter zoom, 8
    assert run("validate", "s.toml").exit_code == 0
    assert run("new", "sphere.npy", "-o", "s.toml").exit_code == 1  # no overwrite without --force
    result = run("sphere.npy", "--no-cache", "--set", "camera.zoom=1")
    assert result.exit_code == 0 and "starter scene" in result.stderr and Path("sphere.png").exists()
    result = run("validate", "sphere.npy")
    assert result.exit_code == 1 and "not UTF-8 text" in result.stderr and "fdrender new sphere.npy" in result.stderr


def test_starter_transfer_function_hides_the_background(here):
    """For a smooth volume the starter's first point is Otsu's threshold between background and blob (opacity 0),
    and its last is opaque-ish at the 99.5th percentile."""
    from fdrender.run import starter

    np.save("blob.npy", blob(24))
    text = starter.starter_text(Path("blob.npy"), here)
    assert 'mode = "composite"' in text and "opacity = 0.0" in text and "opacity = 0.3" in text
    first = float(text.split("{ value = ")[1].split(",")[0])
    assert 0.0 < first < float(np.percentile(blob(24), 99.5))


# --- where sinc rings ---------------------------------------------------------------------------------------


def test_band_limit_measure_tells_masks_from_smooth_data():
    """The top octave over the octave below: a binary sphere and labels (whatever their size) above 0.5, a Gaussian
    blob and the same sphere under a Hann window well below it."""
    def energies(volume, window="none"):
        s = spectrum.compute_spectrum(np.asarray(volume, np.float32), "zero", window=window)
        return bandlimit.octave_energies(s.data, s.padded_shape)

    for n in (32, 64):
        assert bandlimit.ringing_axes(energies(ball(n))) == ["x", "y", "z"]
        assert min(r for _, r in energies(ball(n))) > 0.6
    labels = np.add.outer(np.arange(32) // 8, np.arange(32) // 8)[None].repeat(32, axis=0)
    assert {"x", "y"} <= set(bandlimit.ringing_axes(energies(labels)))
    assert bandlimit.ringing_axes(energies(blob(32))) == []
    assert bandlimit.ringing_axes(energies(ball(32), "hann")) == []


def test_a_mask_renders_with_one_ringing_warning_and_info_reports_it(here):
    """A boolean mask is accepted (as 0 and 1); its render warns once, naming volume.window = "hann"; with the
    window it does not; `fdrender info` and validate say the volume is not band-limited."""
    np.save("mask.npy", ball(24))
    Path("m.toml").write_text('[volume]\npath = "mask.npy"\n[camera]\nsize = [16, 16]\n[render]\nmode = "mip"\n'
                              '[output]\npath = "m.png"\n')
    result = run("m.toml", "--no-cache")
    assert result.exit_code == 0 and result.stderr.count("not band-limited") == 1
    assert 'volume.window = "hann"' in result.stderr
    result = run("m.toml", "--no-cache", "--set", "volume.window=hann")
    assert result.exit_code == 0 and "band-limited" not in result.stderr
    assert "not band-limited along x, y, z" in run("info", "mask.npy").stdout
    assert "not band-limited" in run("validate", "m.toml").stderr
    assert "not band-limited" not in run("validate", "m.toml", "--set", "volume.window=hann").stderr


# --- the smaller things -------------------------------------------------------------------------------------


def test_validate_refuses_what_render_refuses_for_memory_naming_the_command_line(here):
    """validate runs render's memory checks before anything is allocated: a zoom set with --set that needs more
    than --memory-limit fails both, each naming '--set camera.zoom' rather than the scene file."""
    write_scene("mip")
    args = ("--set", "camera.zoom=64", "--set", "camera.size=[3000, 3000]", "--memory-limit", "50MiB")
    for command in (("validate", "scene.toml"), ("scene.toml", "--no-cache")):
        result = run(*command, *args)
        assert result.exit_code == 1 and "command line (--set camera.size): a 3000x3000 image needs" in result.stderr


def test_a_misspelt_command_gets_a_did_you_mean(here):
    """`fdrender valdate x.toml` is a usage error (exit 2) that names validate, not an extra argument."""
    result = run("valdate", "x.toml")
    assert result.exit_code == 2 and "did you mean 'validate'" in result.stderr


def test_ctrl_c_exits_130_naming_what_was_written_and_skip_existing(here, monkeypatch):
    """An interrupt during frame 1 of 3 exits 130 (as shells report SIGINT), says 1 of 3 frames were written and
    suggests --skip-existing."""
    from fdrender.renderer import pipeline

    real = pipeline.render_frame
    calls = []

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(pipeline, "render_frame", interrupted)
    write_scene("mip", output="o/f_{frame}.png")
    Path("scene.toml").write_text(Path("scene.toml").read_text() + "[orbit]\nframes = 3\n")
    result = run("scene.toml", "--no-cache")
    assert result.exit_code == 130
    assert "interrupted: 1 of 3 frames written (o/f_0.png)" in result.stderr and "--skip-existing" in result.stderr


def test_a_volume_path_from_set_says_it_is_relative_to_the_current_folder(here):
    """--set volume.path resolves against the current folder, and its not-found message says so."""
    write_scene("mip")
    result = run("validate", "scene.toml", "--set", 'volume.path="nowhere.npy"')
    assert result.exit_code == 1 and "relative to the current folder (a path given with --set is)" in result.stderr


@pytest.mark.parametrize("mode, extra, output, warned", [
    ("mip", "bit_depth = 16\n", "out.exr", "output.bit_depth: ignored with an .exr output.path"),
    ("composite", "range = [0, 1]\n", "out.png", 'output.range: ignored with render.mode = "composite"'),
    ("iso", 'colormap = "viridis"\n', "out.png", 'output.colormap: ignored with render.mode = "iso"'),
    ("mip", "fps = 12\n", "out.png", "output.fps: ignored without output.movie"),
])
def test_ignored_output_keys_are_warned_of_one_way(here, mode, extra, output, warned):
    """Output keys that change nothing for the frame at hand are warnings of one form, like the others."""
    write_scene(mode, extra=extra, output=output)
    result = run("validate", "scene.toml")
    assert result.exit_code == 0 and f"fdrender: warning: scene.toml: {warned}" in result.stderr


def test_write_frame_refuses_a_bad_encoding(tmp_path):
    """An encoding other than srgb and linear is an OutputError naming both."""
    with pytest.raises(OutputError, match="expected one of srgb, linear"):
        image.write_frame(tmp_path / "x.png", ramp_frame(), encoding="gamma")


def test_png_keys_enter_the_scene_hash_and_the_defaults_hash_as_before():
    """A colour map, an encoding and a transparent background change PNG pixels, so they change the scene hash
    (--skip-existing renders such frames again); at their defaults the hash is what it was before they existed."""
    from dataclasses import replace

    from fdrender.io import provenance
    from fdrender.scene import OutputSpec, RenderSpec, Scene, VolumeSpec

    scene = Scene(volume=VolumeSpec(phantom="marschner-lobb", shape=(8, 8, 8)), render=RenderSpec(mode="mip"))
    base = provenance.canonical_scene(scene, scene.camera)
    assert base["render"]["background"] == [0.0, 0.0, 0.0, 0.0] and set(base["output"]) == {"bit_depth", "range"}
    hashes = {provenance.scene_hash(s, s.camera) for s in (
        scene, replace(scene, output=OutputSpec(colormap="viridis")), replace(scene, output=OutputSpec(encoding="linear")),
        replace(scene, render=RenderSpec(mode="mip", background=(0.0, 0.0, 0.0, 0.0))))}
    assert len(hashes) == 4


def test_a_colormap_transfer_function_takes_the_maps_colours():
    """transfer_function.colormap = "viridis" over [10, 20]: at 15 (the middle point) the colour is viridis(0.5)
    decoded to linear light and the opacity half of 0.2; at 10 it is transparent; the range is required."""
    from fdrender.errors import SceneError
    from fdrender.renderer import optics
    from fdrender.run.load import parse_scene

    data = {"volume": {"phantom": "marschner-lobb", "shape": [8, 8, 8]},
            "transfer_function": {"colormap": "viridis", "range": [10, 20]}}
    tf = parse_scene(data).transfer_function
    color, opacity = optics.classify(np.array([15.0, 10.0]), tf)
    np.testing.assert_allclose(color[:, 0], colormap.srgb_decode(colormap.lookup("viridis", np.array(0.5))), rtol=1e-12)
    np.testing.assert_allclose(opacity, [0.1, 0.0], atol=1e-12)
    del data["transfer_function"]["range"]
    with pytest.raises(SceneError, match="transfer_function.range: missing, required with transfer_function.colormap"):
        parse_scene(data)
