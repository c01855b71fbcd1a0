"""`fdrender info VOLUME`, and real-volume scene keys (index, nan, presets, ParaView) through the CLI."""

import json

import numpy as np
from cli_support import run

from fdrender.config import format_size
from fdrender.renderer import spectrum


def write_nifti(path, shape_xyz=(6, 5, 4), zooms=(0.5, 0.5, 2.0), extra=()):
    import nibabel

    data = np.arange(np.prod(shape_xyz + extra), dtype=np.int16).reshape(shape_xyz + extra) - 100
    nibabel.save(nibabel.Nifti1Image(data, np.diag([*zooms, 1.0])), str(path))
    return data


def test_info_prints_the_facts(tmp_path):
    """info on a NIfTI volume prints its format, shape and spacing in (x, y, z), dtype, value range and the size of
    its cached half spectrum, computed here from spectrum.extended_shape."""
    write_nifti(tmp_path / "v.nii.gz")
    result = run("info", str(tmp_path / "v.nii.gz"))
    assert result.exit_code == 0, result.stderr
    out = result.stdout
    assert f"{tmp_path / 'v.nii.gz'}: NIfTI" in out
    assert "shape     6 x 5 x 4 (x, y, z)" in out and "dtype     int16" in out
    assert "spacing   0.5 x 0.5 x 2 (x, y, z)" in out and "values    -100 .. 19" in out
    padded = spectrum.extended_shape((4, 5, 6), "zero")
    half = padded[0] * padded[1] * (padded[2] // 2 + 1) * 8
    assert f"spectrum  {format_size(half)} cached" in out


def test_info_4d_names_the_index(tmp_path):
    """info on 4-D NIfTI with --index 2 says which of the 3 volumes it describes and shows that volume's value range
    (-98 .. 259, from the data's arange)."""
    write_nifti(tmp_path / "t.nii", extra=(3,))
    result = run("info", str(tmp_path / "t.nii"), "--index", "2")
    assert result.exit_code == 0, result.stderr
    assert "one of 3 volumes (volume.index = 2)" in result.stdout and "values    -98 .. 259" in result.stdout  # t = 2: -100 + 2 + 3 n


def test_info_refuses_bad_files_and_images(tmp_path):
    """A truncated NRRD and an unreadable PNG are exit 1 with a message naming the file and the problem, and no
    traceback."""
    (tmp_path / "bad.nrrd").write_text("NRRD0004\ntype: short\ndimension: 3\nsizes: 100 100 100\nencoding: raw\n"
                                       "endian: little\n\n" + "x" * 10)
    result = run("info", str(tmp_path / "bad.nrrd"))
    assert result.exit_code == 1
    assert "bad.nrrd: truncated NRRD file: the header claims more voxels than the file holds (got 10 bytes" in result.stderr
    assert "Traceback" not in result.stderr
    (tmp_path / "frame.png").write_bytes(b"\x89PNG")
    result = run("info", str(tmp_path / "frame.png"))  # an image: its metadata, here unreadable
    assert result.exit_code == 1 and f"{tmp_path / 'frame.png'}: cannot read image" in result.stderr
    assert "Traceback" not in result.stderr


def test_scene_with_4d_volume_needs_index(tmp_path):
    """A scene on 4-D data without volume.index is exit 1 naming the key and the data's shape, and writes nothing;
    with --set volume.index=1 it renders (exit 0)."""
    write_nifti(tmp_path / "t.nii", extra=(3,))
    scene = tmp_path / "s.toml"
    scene.write_text('[volume]\npath = "t.nii"\n[render]\nmode = "mip"\n[camera]\nsize = [8, 8]\n'
                     f'[output]\npath = "{tmp_path / "o.exr"}"\n')
    result = run("render", str(scene), "--no-cache", "-q")
    assert result.exit_code == 1
    assert "t.nii: volume.index: 4-D data needs an index (got shape (3, 4, 5, 6)" in result.stderr
    assert not (tmp_path / "o.exr").exists()
    result = run("render", str(scene), "--no-cache", "-q", "--set", "volume.index=1")
    assert result.exit_code == 0, result.stderr and (tmp_path / "o.exr").exists()


def test_bad_preset_range_and_paraview_messages(tmp_path):
    """validate names each transfer-function mistake with its key: a misspelt preset (with a suggestion), a range
    missing or not used by the preset, two sources of points, a ParaView file without opacity points."""
    base = '[volume]\nphantom = "marschner-lobb"\nshape = [8, 8, 8]\n[output]\npath = "o.exr"\n'
    cases = {
        '[transfer_function]\npreset = "ct-bones"\n':
            's.toml: transfer_function.preset: unknown value, did you mean "ct-bone"? (got "ct-bones"; expected one of',
        '[transfer_function]\npreset = "mri-head"\n':
            "s.toml: transfer_function.range: missing, required by preset 'mri-head' (expected [lo, hi]",
        '[transfer_function]\npreset = "ct-bone"\nrange = [0, 1]\n':
            "s.toml: transfer_function.range: not used by preset 'ct-bone' (got [0, 1]; expected no range",
        '[transfer_function]\npreset = "ct-bone"\npoints = []\n':
            "s.toml: transfer_function: more than one source of points (points, preset)",
        '[transfer_function]\nparaview = "cmap.json"\n':
            's.toml: transfer_function.paraview: ' + str(tmp_path / "cmap.json") + ': no opacity ("Points")',
    }
    (tmp_path / "cmap.json").write_text(json.dumps([{"RGBPoints": [0, 0, 0, 0, 1, 1, 1, 1]}]))
    for table, message in cases.items():
        (tmp_path / "s.toml").write_text(base + table)
        result = run("validate", str(tmp_path / "s.toml"))
        assert result.exit_code == 1 and message in result.stderr, (table, result.stderr)
