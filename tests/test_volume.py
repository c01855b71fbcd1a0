"""load_volume: every source, and a clear VolumeError for every kind of bad input."""

import os
import pickle
import zipfile

import numpy as np
import pytest

from fdrender.errors import VolumeError
from fdrender.io.phantoms import marschner_lobb
from fdrender.io.volume import load_volume
from fdrender.scene import VolumeSpec


def vol(shape_zyx=(3, 4, 5), dtype=np.float32):
    return np.arange(np.prod(shape_zyx), dtype=np.float64).reshape(shape_zyx).astype(dtype)


def load_error(spec) -> str:
    with pytest.raises(VolumeError) as info:
        load_volume(spec)
    return str(info.value)


# --- good input ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "dtype, expected",
    [(np.uint8, np.float32), (np.int16, np.float32), (np.float16, np.float32),
     (np.float32, np.float32), (np.float64, np.float64)],
)
def test_npy_dtypes(tmp_path, dtype, expected):
    """.npy volumes of integer and half dtypes load as float32, float32 and float64 keep their type, C-contiguous and
    equal to the data."""
    a = vol(dtype=dtype)
    np.save(tmp_path / "v.npy", a)
    out = load_volume(VolumeSpec(path=tmp_path / "v.npy"))
    assert out.dtype == expected and out.shape == (3, 4, 5) and out.flags.c_contiguous
    np.testing.assert_array_equal(out, a.astype(expected))


def test_npy_fortran_order_and_big_endian_come_back_c_native(tmp_path):
    """A Fortran-ordered big-endian .npy (with an upper-case suffix) loads as a writable C-contiguous native float32
    array with the same values."""
    a = np.asfortranarray(vol()).astype(">f4")
    with open(tmp_path / "f.NPY", "wb") as f:  # suffix is case-insensitive
        np.save(f, a)
    out = load_volume(VolumeSpec(path=tmp_path / "f.NPY"))
    assert out.flags.c_contiguous and out.dtype == np.dtype("float32") and out.dtype.isnative
    np.testing.assert_array_equal(out, vol())
    out[0, 0, 0] = 1.0  # the caller owns a writable array


@pytest.mark.parametrize("byte_order, code", [("little", "<"), ("big", ">")])
def test_raw_round_trip(tmp_path, byte_order, code):
    """A raw int16 file of negative values loads exactly in the byte order given; the other byte order gives other
    numbers, so the option is honoured."""
    a = (vol((2, 3, 4), np.float64) * 1000 - 5000).astype(np.int16)  # negative values too
    (tmp_path / "v.raw").write_bytes(a.astype(code + "i2").tobytes())
    spec = VolumeSpec(path=tmp_path / "v.raw", shape=(4, 3, 2), dtype="int16", byte_order=byte_order)
    out = load_volume(spec)
    assert out.shape == (2, 3, 4) and out.dtype == np.float32
    np.testing.assert_array_equal(out, a.astype(np.float32))
    # Reading with the wrong byte order gives different numbers: the option really is honoured.
    other = "big" if byte_order == "little" else "little"
    wrong = load_volume(VolumeSpec(path=tmp_path / "v.raw", shape=(4, 3, 2), dtype="int16", byte_order=other))
    assert not np.array_equal(wrong, out)


def test_raw_float64_big_endian(tmp_path):
    """A big-endian float64 raw file loads as float64 with the exact values."""
    a = vol((2, 2, 3), np.float64) / 7
    (tmp_path / "d.raw").write_bytes(a.astype(">f8").tobytes())
    out = load_volume(VolumeSpec(path=tmp_path / "d.raw", shape=(3, 2, 2), dtype="float64", byte_order="big"))
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, a)


def test_npz_member_selection(tmp_path):
    """A single-array .npz loads its only member; a two-array one loads the member volume.array names."""
    a, b = vol(), vol() * 2
    np.savez(tmp_path / "one.npz", density=a)
    np.testing.assert_array_equal(load_volume(VolumeSpec(path=tmp_path / "one.npz")), a)
    np.savez_compressed(tmp_path / "two.npz", a=a, b=b)
    np.testing.assert_array_equal(load_volume(VolumeSpec(path=tmp_path / "two.npz", array="b")), b)
    np.testing.assert_array_equal(load_volume(VolumeSpec(path=tmp_path / "two.npz", array="a")), a)


def test_phantom_marschner_lobb():
    """A phantom source loads as phantoms.marschner_lobb of that shape, in [z, y, x] order; without a shape it is
    refused, as the scene refuses it."""
    out = load_volume(VolumeSpec(phantom="marschner-lobb", shape=(9, 7, 5)))
    assert out.shape == (5, 7, 9) and out.dtype == np.float64
    np.testing.assert_array_equal(out, marschner_lobb((9, 7, 5)))
    # no default lattice: the scene requires volume.shape for a phantom, and so does the loader
    assert "invalid shape (got None; expected volume.shape" in load_error(VolumeSpec(phantom="marschner-lobb"))


# --- bad input: each case names the file and the problem -----------------------------------------


def test_missing_file(tmp_path):
    """A missing volume file is refused with its path and 'not found'."""
    msg = load_error(VolumeSpec(path=tmp_path / "nope.npy"))
    assert str(tmp_path / "nope.npy") in msg and "not found" in msg


def test_directory_instead_of_file(tmp_path):
    """A folder named like a volume file is refused saying it is a directory."""
    (tmp_path / "d.npy").mkdir()
    assert "is a directory" in load_error(VolumeSpec(path=tmp_path / "d.npy"))


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root reads any file")
def test_unreadable_file(tmp_path):
    """A file without read permission (for users other than root) is refused with 'permission denied'."""
    p = tmp_path / "v.npy"
    np.save(p, vol())
    p.chmod(0)
    try:
        assert "permission denied" in load_error(VolumeSpec(path=p))
    finally:
        p.chmod(0o644)


def test_unreadable_file_simulated(tmp_path, monkeypatch):
    """A failed open (PermissionError, raised by patching open so it works as root too) is refused with the path and
    'permission denied'."""
    # Also covered where tests run as root (CI containers), by failing the open itself.
    import builtins

    p = tmp_path / "v.npy"
    np.save(p, vol())
    real_open = builtins.open

    def deny(file, *args, **kwargs):
        if str(file) == str(p):
            raise PermissionError(13, "Permission denied", str(file))
        return real_open(file, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", deny)
    msg = load_error(VolumeSpec(path=p))
    assert msg.startswith(str(p)) and "permission denied" in msg


def test_unknown_suffix(tmp_path):
    """A file of an unknown extension is refused naming the extension and the supported formats."""
    (tmp_path / "v.vtk").write_bytes(b"# vtk DataFile Version 3.0\n")
    msg = load_error(VolumeSpec(path=tmp_path / "v.vtk"))
    assert "unknown volume format" in msg and "'.vtk'" in msg and ".npy, .npz, .raw, .nii" in msg


def test_truncated_npy(tmp_path):
    """A .npy 10 bytes short is refused as truncated with the sizes got and expected and the header's shape and
    dtype."""
    p = tmp_path / "t.npy"
    np.save(p, vol(dtype=np.float32))
    full = p.stat().st_size
    p.write_bytes(p.read_bytes()[:-10])
    msg = load_error(VolumeSpec(path=p))
    assert "truncated .npy file" in msg
    assert f"got {full - 10} bytes; expected {full}" in msg and "(3, 4, 5) float32" in msg


def test_npy_header_truncated(tmp_path):
    """A .npy cut inside its header is refused as a damaged header."""
    p = tmp_path / "h.npy"
    np.save(p, vol())
    p.write_bytes(p.read_bytes()[:20])
    assert "damaged .npy header" in load_error(VolumeSpec(path=p))


def test_not_a_numpy_file(tmp_path):
    """A text file named .npy is refused as not a numpy file, quoting its first bytes."""
    p = tmp_path / "text.npy"
    p.write_text("hello, world\n")
    msg = load_error(VolumeSpec(path=p))
    assert "not a numpy .npy file" in msg and "got first bytes b'hello,'" in msg


def test_empty_file(tmp_path):
    """An empty .npy is refused as not a numpy file, saying it is empty."""
    p = tmp_path / "empty.npy"
    p.write_bytes(b"")
    assert "not a numpy .npy file (got an empty file" in load_error(VolumeSpec(path=p))


def test_pickle_is_refused(tmp_path):
    """A pickle named .npy is recognised as pickled Python data and refused, without unpickling."""
    p = tmp_path / "evil.npy"
    p.write_bytes(pickle.dumps({"volume": [1, 2, 3]}))
    msg = load_error(VolumeSpec(path=p))
    assert "not a numpy .npy file" in msg and "pickled Python data" in msg


def test_object_array_is_refused(tmp_path):
    """An object-dtype .npy is refused as holding Python objects, which would need pickle."""
    p = tmp_path / "obj.npy"
    a = np.empty((2, 2, 2), dtype=object)
    a[...] = "x"
    np.save(p, a, allow_pickle=True)
    msg = load_error(VolumeSpec(path=p))
    assert "holds Python objects" in msg and "pickle" in msg


def test_npz_saved_as_npy_gets_a_hint(tmp_path):
    """An .npz archive named .npy is refused with the hint that it is a zip archive, maybe an .npz."""
    p = tmp_path / "arch.npy"
    with open(p, "wb") as f:
        np.savez(f, a=vol())
    assert "a zip archive; an .npz file?" in load_error(VolumeSpec(path=p))


@pytest.mark.parametrize(
    "array, fragment",
    [(np.zeros((4, 5)), "not a 3-D volume (got shape (4, 5), 2-D"),
     (np.zeros((2, 2, 2, 2, 2)), "not a 3-D volume (got shape (2, 2, 2, 2, 2), 5-D"),
     (np.zeros((2, 3, 3, 3)), "volume.index: 4-D data needs an index (got shape (2, 3, 3, 3), 2 volumes of 3x3x3"),
     (np.zeros((0, 3, 3)), "empty volume (got shape (0, 3, 3)"),
     (np.zeros((2, 2, 2), dtype=np.complex64), "complex data (got dtype complex64"),
     (np.zeros((2, 2, 2), dtype="U3"), "non-numeric data (got dtype <U3"),
     (np.zeros((2, 2, 2), dtype=[("a", "f4")]), "non-numeric data")],
)
def test_bad_array_content(tmp_path, array, fragment):
    """Arrays that are not a 3-D numeric volume (2-D, 5-D, 4-D without index, empty, complex, strings,
    structured) are refused with the path and what is wrong."""
    p = tmp_path / "bad.npy"
    np.save(p, array)
    msg = load_error(VolumeSpec(path=p))
    assert msg.startswith(f"{p}: ") and fragment in msg


def test_nan_and_inf_are_counted(tmp_path):
    """Non-finite voxels are refused with the counts of NaN and infinities and the first one's (x, y, z)."""
    a = vol()
    a[0, 1, 2] = np.nan
    a[1, 0, 0] = np.nan
    a[2, 3, 4] = -np.inf
    p = tmp_path / "nan.npy"
    np.save(p, a)
    msg = load_error(VolumeSpec(path=p))
    assert "non-finite voxels (got 2 NaN and 1 infinite of 60, the first at x=2, y=1, z=0" in msg


def test_float64_overflowing_float32_is_not_silently_inf(tmp_path):
    """A float64 voxel of 1e300 stays float64 and finite: the loader does not cast to float32 and make it inf."""
    a = vol(dtype=np.float64)
    a[0, 0, 0] = 1e300  # float64 stays float64, so this is a finite, legal voxel
    p = tmp_path / "big.npy"
    np.save(p, a)
    assert load_volume(VolumeSpec(path=p))[0, 0, 0] == 1e300


def test_raw_size_mismatch(tmp_path):
    """A raw file whose size disagrees with shape and dtype is refused with the arithmetic (100
    bytes vs 48 = 4×3×2 × 2 of int16)."""
    p = tmp_path / "v.raw"
    p.write_bytes(b"\0" * 100)
    msg = load_error(VolumeSpec(path=p, shape=(4, 3, 2), dtype="int16"))
    assert "file size does not match" in msg and "got 100 bytes; expected 48 = 4×3×2 × 2 bytes of int16" in msg


def test_raw_needs_shape_and_dtype(tmp_path):
    """A raw file without shape or dtype, with an unknown or complex dtype, or with an invalid byte order is refused
    naming the key and the rule."""
    p = tmp_path / "v.raw"
    p.write_bytes(b"\0" * 8)
    assert "needs volume.shape" in load_error(VolumeSpec(path=p, dtype="uint8"))
    assert "needs volume.dtype" in load_error(VolumeSpec(path=p, shape=(2, 2, 2)))
    assert "not a numpy dtype (got 'uint9'" in load_error(VolumeSpec(path=p, shape=(2, 2, 2), dtype="uint9"))
    assert "complex data" in load_error(VolumeSpec(path=p, shape=(1, 1, 1), dtype="complex64"))
    msg = load_error(VolumeSpec(path=p, shape=(2, 2, 2), dtype="uint8", byte_order="middle"))
    assert "invalid volume.byte_order (got 'middle'; expected 'little' or 'big')" in msg


def test_raw_nan_counted(tmp_path):
    """Non-finite values in a raw file are counted and located like those of an .npy."""
    a = np.zeros((2, 2, 2), dtype="<f4")
    a[1, 1, 1] = np.inf
    p = tmp_path / "v.raw"
    p.write_bytes(a.tobytes())
    msg = load_error(VolumeSpec(path=p, shape=(2, 2, 2), dtype="float32"))
    assert "got 0 NaN and 1 infinite of 8, the first at x=1, y=1, z=1" in msg


def test_npz_ambiguous_lists_members(tmp_path):
    """An .npz of several arrays without volume.array is refused listing the members and naming the key."""
    np.savez(tmp_path / "two.npz", density=vol(), mask=vol())
    msg = load_error(VolumeSpec(path=tmp_path / "two.npz"))
    assert "cannot tell which array" in msg and "got 2 arrays: 'density', 'mask'" in msg and "volume.array" in msg


def test_npz_missing_member_lists_members(tmp_path):
    """A volume.array that names no member is refused listing the members there are."""
    np.savez(tmp_path / "one.npz", density=vol())
    msg = load_error(VolumeSpec(path=tmp_path / "one.npz", array="ct"))
    assert "no array named 'ct' (got arrays: 'density'" in msg


def test_npz_empty_archive(tmp_path):
    """An .npz with no arrays is refused saying it has none."""
    np.savez(tmp_path / "none.npz")
    assert "got 0 arrays: none" in load_error(VolumeSpec(path=tmp_path / "none.npz"))


def test_npz_not_a_zip(tmp_path):
    """An .npy renamed .npz is refused as not an .npz archive."""
    p = tmp_path / "fake.npz"
    np.save(tmp_path / "real.npy", vol())
    p.write_bytes((tmp_path / "real.npy").read_bytes())
    assert "not a numpy .npz archive" in load_error(VolumeSpec(path=p))


def test_npz_truncated(tmp_path):
    """A truncated .npz is refused as a damaged archive."""
    p = tmp_path / "cut.npz"
    np.savez(p, a=vol())
    p.write_bytes(p.read_bytes()[:200])
    assert "damaged .npz archive" in load_error(VolumeSpec(path=p))


def test_npz_member_content_checked(tmp_path):
    """The chosen .npz member gets the same content checks as an .npy (non-finite, not 3-D), and the message names
    the member."""
    a = vol()
    a[0, 0, 0] = np.nan
    np.savez(tmp_path / "m.npz", good=vol(), bad=a, flat=np.zeros(3))
    msg = load_error(VolumeSpec(path=tmp_path / "m.npz", array="bad"))
    assert f"{tmp_path / 'm.npz'}: array 'bad': non-finite voxels (got 1 NaN" in msg
    assert "not a 3-D volume" in load_error(VolumeSpec(path=tmp_path / "m.npz", array="flat"))


def test_npz_object_member_refused(tmp_path):
    """An .npz member of object dtype is refused as holding Python objects."""
    p = tmp_path / "obj.npz"
    a = np.empty((2, 2, 2), dtype=object)
    with zipfile.ZipFile(p, "w") as zf:
        with zf.open("a.npy", "w") as f:
            np.lib.format.write_array(f, a, allow_pickle=True)
    assert "holds Python objects" in load_error(VolumeSpec(path=p))


def test_source_must_be_exactly_one(tmp_path):
    """A spec with no source, both a path and a phantom, an unknown phantom or a too-thin phantom shape is refused by
    the loader itself, not only by the scene parser."""
    assert "no source" in load_error(VolumeSpec())
    assert "both a path and a phantom" in load_error(VolumeSpec(path=tmp_path / "v.npy", phantom="marschner-lobb"))
    assert "unknown phantom (got 'bunny'" in load_error(VolumeSpec(phantom="bunny"))
    assert "invalid shape (got (1, 4, 4)" in load_error(VolumeSpec(phantom="marschner-lobb", shape=(1, 4, 4)))
