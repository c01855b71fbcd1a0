"""The public Python API (fdrender.render, render_orbit, Frame.write): numpy arrays in, frames and files out."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import fdrender
from fdrender.io import image, phantoms
from fdrender.run.load import load_scene
from fdrender.verify import reference

SHAPE = (40, 36, 32)
SPACING = (1.0, 0.8, 1.25)
BLOBS = [((0.0, 0.0, 0.0), 3.2, 1.0), ((4.0, -3.0, 2.0), 3.0, 0.6)]
TF = [(0.0, (0.2, 0.4, 1.0), 0.0), (0.5, (1.0, 0.9, 0.7), 0.6), (1.0, (1.0, 1.0, 1.0), 0.9)]


@pytest.fixture(scope="module")
def blobs() -> np.ndarray:
    return phantoms.gaussian_blobs(SHAPE, SPACING, BLOBS).astype(np.float32)


def relative_rms(image, ref) -> float:
    return float(np.sqrt(np.mean((image - ref) ** 2)) / np.sqrt(np.mean(ref**2)))


def test_an_array_renders_to_the_closed_form_xray(blobs):
    """An (nz, ny, nx) array with its spacing renders as a scene file of it would: the x-ray of Gaussian
    blobs matches their closed-form line integrals (fdrender's x-ray accuracy, ~1e-5)."""
    frame = fdrender.render(blobs, mode="xray", spacing=SPACING, sampling_distance=0.25,
                            camera={"azimuth": 30, "elevation": 20, "zoom": 1.5})
    camera = fdrender.CameraSpec(azimuth=30, elevation=20, zoom=1.5)
    height, width = frame.rgba.shape[:2]
    ref = reference.gaussian_xray(camera, (width, height), SHAPE, SPACING, BLOBS)
    assert ref.max() > 5 and relative_rms(frame.rgba[..., 0], ref) <= 2e-5
    assert frame.mode == "xray" and frame.camera == camera and frame.scene.volume.shape == SHAPE


def test_an_array_and_its_npy_file_give_the_same_bits(blobs, tmp_path):
    """Two ways in, one answer: the array, the .npy file passed as the volume, and a scene file naming it."""
    np.save(tmp_path / "blobs.npy", np.ascontiguousarray(blobs.transpose(2, 1, 0)).transpose(2, 1, 0))
    keys = dict(transfer_function=TF, spacing=SPACING, shading=True, camera={"azimuth": 50, "zoom": 1.2})
    from_array = fdrender.render(blobs, **keys)
    from_file = fdrender.render(tmp_path / "blobs.npy", **keys)
    (tmp_path / "scene.toml").write_text(
        'volume = { path = "blobs.npy", spacing = [1.0, 0.8, 1.25] }\n'
        "camera = { azimuth = 50, zoom = 1.2 }\nrender = { shading = true }\n[transfer_function]\npoints = [\n"
        + "".join(f"  {{ value = {v}, color = {list(c)}, opacity = {a} }},\n" for v, c, a in TF) + "]\n")
    from_scene = fdrender.render(tmp_path / "scene.toml")
    assert from_array.rgba[..., 3].max() > 0.5  # something is in view
    np.testing.assert_array_equal(from_array.rgba, from_file.rgba)
    np.testing.assert_array_equal(from_array.rgba, from_scene.rgba)


def test_a_scene_renders_from_another_camera_and_its_orbit_frames(tmp_path):
    """render(scene, camera=) turns only the camera; render_orbit's frames are render(scene, frame=f)'s bits."""
    (tmp_path / "scene.toml").write_text(
        'volume = { phantom = "marschner-lobb", shape = [20, 20, 20] }\nrender = { mode = "mip" }\n'
        "camera = { size = [24, 20] }\norbit = { frames = 3 }\noutput = { path = \"f{frame}.exr\" }\n")
    scene = load_scene(tmp_path / "scene.toml")
    turned = fdrender.render(scene, camera={"azimuth": 75, "size": [24, 20]})
    assert turned.camera.azimuth == 75 and turned.rgba.shape == (20, 24, 4)
    orbit = list(fdrender.render_orbit(scene))
    assert [f.frame for f in orbit] == [0, 1, 2]
    for frame in orbit:
        np.testing.assert_array_equal(frame.rgba, fdrender.render(scene, frame=frame.frame).rgba)
    assert not np.array_equal(orbit[0].rgba, orbit[1].rgba)


def test_an_array_turns_in_an_orbit_without_an_output_path():
    """render_orbit of an array with orbit= returns its frames (no file name needed), each turned by
    degrees / frames, frame f the same bits as render(..., frame=f)."""
    volume = phantoms.marschner_lobb((16, 16, 16)).astype(np.float32)
    keys = dict(mode="mip", orbit={"frames": 4, "degrees": 180}, camera={"size": [20, 20]})
    frames = list(fdrender.render_orbit(volume, **keys))
    assert [f.camera.azimuth for f in frames] == [30.0, 75.0, 120.0, 165.0]
    np.testing.assert_array_equal(frames[2].rgba, fdrender.render(volume, frame=2, **keys).rgba)


def test_a_frame_writes_itself_with_fdrender_metadata(blobs, tmp_path):
    """Frame.write picks EXR or PNG by extension and records what made the frame; an array's scene hash
    covers its voxels, so two arrays never share one."""
    frame = fdrender.render(blobs, mode="iso", iso_value=0.5, spacing=SPACING, camera={"zoom": 1.0})
    written = frame.write(tmp_path / "sub" / "iso.exr")
    pixels, channels, metadata = image.read_image(written)
    np.testing.assert_array_equal(pixels[..., :4], frame.rgba)
    assert channels == ["R", "G", "B", "A", "Z", "N.X", "N.Y", "N.Z"]
    assert metadata["fdrender:mode"] == "iso" and metadata["fdrender:scene"] == "<array>"
    assert metadata["fdrender:version"] == fdrender.__version__
    other = fdrender.render(blobs * 1.01, mode="iso", iso_value=0.5, spacing=SPACING, camera={"zoom": 1.0})
    other_metadata = image.read_image(other.write(tmp_path / "other.exr"))[2]
    assert other_metadata["fdrender:scene_hash"] != metadata["fdrender:scene_hash"]
    png = frame.write(tmp_path / "iso.png", bit_depth=16)
    assert image.read_image(png)[0].shape == frame.rgba.shape


def test_bad_input_says_which_key_and_why(blobs):
    """Keywords are validated as scene keys are (every problem at once, with its key path); a keyword that
    is no scene key is a TypeError; a bad array is refused as a bad file would be."""
    with pytest.raises(fdrender.SceneError) as err:
        fdrender.render(blobs, mode="mipp", sampling_distance=-1)
    message = str(err.value)
    assert 'render.mode: unknown value, did you mean "mip"?' in message and "render.sampling_distance" in message
    with pytest.raises(TypeError, match="unexpected keyword 'zoom'"):
        fdrender.render(blobs, zoom=2)
    with pytest.raises(fdrender.VolumeError, match=r"array: not a 3-D volume \(got shape \(4, 5\), 2-D"):
        fdrender.render(np.zeros((4, 5)), mode="mip")
    with pytest.raises(TypeError, match="got shape, which describe a file's layout"):
        fdrender.render(blobs, mode="mip", shape=[2, 2, 2])
    with pytest.raises(fdrender.SceneError, match="volume.phantom: the voxels are given as an array"):
        fdrender.parse_scene({"volume": {"phantom": "marschner-lobb"}}, voxels_given=True)
    noisy = blobs.copy()
    noisy[1, 2, 3] = np.nan
    with pytest.raises(fdrender.VolumeError, match="non-finite voxels"):
        fdrender.render(noisy, mode="mip")
    replaced = fdrender.render(noisy, mode="mip", nan=0.0)
    assert np.isnan(noisy[1, 2, 3]) and np.isfinite(replaced.rgba).all()  # the caller's array is untouched


def test_importing_fdrender_loads_no_numerics():
    """`import fdrender` is cheap: the API's names load when first used (the CLI's --help relies on it)."""
    code = ("import sys, fdrender; assert 'render' in fdrender.__all__; "
            "print(sorted({'numpy', 'pyfftw', 'scipy', 'OpenImageIO'} & set(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_the_module_docstring_example_runs(tmp_path, blobs, monkeypatch):
    """The example in fdrender's docstring (what `help(fdrender)` shows) runs as written."""
    monkeypatch.chdir(tmp_path)
    np.save("ct.npy", blobs)
    example = [line[4:] for line in fdrender.__doc__.splitlines() if line.startswith("    ")]
    exec("\n".join(example), {})
    assert Path("ct.png").stat().st_size > 0
