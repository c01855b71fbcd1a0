"""Every volume format from a file the test writes: voxels, axis order, spacing, and refusals before allocating."""

import dataclasses
import gzip
import io
import json
import plistlib
import struct
import tarfile

import numpy as np
import pytest

from fdrender import config
from fdrender.errors import FdrenderWarning, ResourceError, VolumeError
from fdrender.io import formats, volume
from fdrender.io.volume import load_volume, read_header, volume_shape
from fdrender.run.load import parse_scene
from fdrender.scene import VolumeSpec


def ramp(shape_zyx=(4, 5, 6), dtype=np.int16):
    """Every voxel distinct: z * 100 + y * 10 + x, so a swapped or flipped axis shows."""
    z, y, x = np.indices(shape_zyx)
    return (z * 100 + y * 10 + x).astype(dtype)


def error_of(spec) -> str:
    with pytest.raises(VolumeError) as info:
        load_volume(spec)
    return str(info.value)


# --- NRRD ----------------------------------------------------------------------------------------


def test_nrrd_axes_spacing_and_values(tmp_path):
    """An NRRD written by pynrrd comes back as the same (z, y, x) array, every voxel distinct so a swapped axis
    shows, with its format, shape and space-direction spacing in the header."""
    import nrrd

    a = ramp()
    path = tmp_path / "v.nrrd"
    # pynrrd writes a C-order array with sizes fastest first when index_order="C"
    nrrd.write(str(path), a, {"space directions": np.diag([0.5, 0.7, 2.0]), "space": "left-posterior-superior"},
               index_order="C")
    header = read_header(VolumeSpec(path=path))
    assert header.format == "NRRD" and header.shape == (4, 5, 6) and header.spacing == (0.5, 0.7, 2.0)
    np.testing.assert_array_equal(load_volume(VolumeSpec(path=path)), a)


def test_nrrd_detached_header_and_truncation(tmp_path):
    """A detached .nhdr header reads its raw data file with the given spacings; a data file 8 bytes short is refused
    with the byte counts got and expected (232 vs 240)."""
    a = ramp((3, 4, 5), np.float32)
    (tmp_path / "v.raw").write_bytes(a.astype("<f4").tobytes())
    text = ("NRRD0004\ntype: float\ndimension: 3\nsizes: 5 4 3\nspacings: 1 1 3\nencoding: raw\n"
            "endian: little\ndata file: v.raw\n\n")
    (tmp_path / "v.nhdr").write_text(text)
    spec = VolumeSpec(path=tmp_path / "v.nhdr")
    np.testing.assert_array_equal(load_volume(spec), a)
    assert read_header(spec).spacing == (1.0, 1.0, 3.0)
    (tmp_path / "v.raw").write_bytes(a.astype("<f4").tobytes()[:-8])
    msg = error_of(spec)
    assert msg.startswith(f"{tmp_path / 'v.nhdr'}: truncated NRRD file: the header claims more voxels than the file "
                          "holds (got 232 bytes of voxel data; expected 240 bytes)")


def test_nrrd_4d_needs_an_index(tmp_path):
    """A vector NRRD (channel axis first) is refused without volume.index, naming its 4-D shape; index 1 gives the
    second channel as (z, y, x), and the spacing comes from the three spatial directions."""
    import nrrd

    data = np.stack([ramp((3, 4, 5)), -ramp((3, 4, 5))])  # (channel, z, y, x)
    directions = np.array([[np.nan] * 3, [1.0, 0, 0], [0, 1.0, 0], [0, 0, 2.0]])
    path = tmp_path / "vec.nrrd"
    # sizes fastest first: channel, x, y, z (a vector per voxel, as ITK writes them)
    nrrd.write(str(path), data.transpose(0, 3, 2, 1),
               {"space directions": directions, "kinds": ["vector", "domain", "domain", "domain"]})
    assert "volume.index: 4-D data needs an index (got shape (2, 3, 4, 5)" in error_of(VolumeSpec(path=path))
    np.testing.assert_array_equal(load_volume(VolumeSpec(path=path, index=1)), -ramp((3, 4, 5)))
    assert read_header(VolumeSpec(path=path)).spacing == (1.0, 1.0, 2.0)


# --- NIfTI ---------------------------------------------------------------------------------------


def test_nifti_is_turned_to_ras_with_its_spacing(tmp_path):
    """A NIfTI whose affine flips x and swaps j and k is turned to RAS+: shape, spacing and every voxel match the
    hand-made permutation of the distinct-valued ramp, and the header names the orientation."""
    import nibabel

    a = ramp((4, 5, 6)).transpose(2, 1, 0)  # nibabel's (i, j, k) array
    # i runs to the left (x flipped), j and k are swapped: j goes up (superior), k goes anterior
    affine = np.array([[-0.5, 0, 0, 0], [0, 0, 3.0, 0], [0, 2.0, 0, 0], [0, 0, 0, 1]])
    path = tmp_path / "v.nii.gz"
    nibabel.save(nibabel.Nifti1Image(a, affine), str(path))
    header = read_header(VolumeSpec(path=path))
    # RAS+: x = i reversed (6), y = k (4 samples), z = j (5)
    assert header.shape == (5, 4, 6) and header.spacing == (0.5, 3.0, 2.0)
    out = load_volume(VolumeSpec(path=path))
    expected = a[::-1, :, :].transpose(1, 2, 0)  # (x, y=k, z=j) -> [z, y, x] is [j, k, x]
    np.testing.assert_array_equal(out, expected.astype(np.float32))
    assert "RAS" in header.orientation


def test_nifti_rescale_slope_and_truncation(tmp_path):
    """A NIfTI's scale slope and intercept are applied (float32 result equal to ramp * 0.5 - 1024), and a file 10
    bytes short, plain or gzipped, is refused as truncated."""
    import nibabel

    a = ramp((3, 4, 5)).transpose(2, 1, 0)
    image = nibabel.Nifti1Image(a, np.eye(4))
    image.header.set_slope_inter(0.5, -1024)
    path = tmp_path / "v.nii"
    nibabel.save(image, str(path))
    rescaled = load_volume(VolumeSpec(path=path))
    assert rescaled.dtype == np.float32  # nibabel scales in float64; int16 files render in float32
    np.testing.assert_allclose(rescaled, ramp((3, 4, 5)) * 0.5 - 1024)
    blob = path.read_bytes()
    path.write_bytes(blob[:-10])
    assert "truncated NIfTI file: the header claims more voxels than the file holds" in error_of(VolumeSpec(path=path))
    gz = tmp_path / "t.nii.gz"
    gz.write_bytes(gzip.compress(blob[:-10]))
    assert "truncated NIfTI file" in error_of(VolumeSpec(path=gz))


def test_nifti_4d_index(tmp_path):
    """A 4-D NIfTI series is refused without an index, naming its shape and volume count; index 2 gives the third
    volume exactly, and index 3 is out of range with the valid range given."""
    import nibabel

    series = np.stack([ramp((3, 4, 5)) + 1000 * t for t in range(3)], axis=-1).transpose(2, 1, 0, 3)
    path = tmp_path / "t.nii"
    nibabel.save(nibabel.Nifti1Image(series, np.eye(4)), str(path))
    assert "4-D data needs an index (got shape (3, 3, 4, 5), 3 volumes of 5x4x3" in error_of(VolumeSpec(path=path))
    np.testing.assert_array_equal(load_volume(VolumeSpec(path=path, index=2)), ramp((3, 4, 5)) + 2000)
    assert "out of range (got 3; expected an integer in 0..2" in error_of(VolumeSpec(path=path, index=3))


# --- DICOM ---------------------------------------------------------------------------------------


def write_dicom_series(folder, slices_hu, spacing_xy=(0.7, 0.6), positions=None, shuffle=(2, 0, 3, 1),
                       thickness=None):
    """A CT series of int16 slices stored as (HU + 1024) / 2 with RescaleSlope 2, RescaleIntercept -1024.
    thickness: no geometry (ImageOrientation/PositionPatient), but SliceThickness and InstanceNumber."""
    from pydicom.dataset import FileDataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    folder.mkdir()
    series = generate_uid()
    positions = positions if positions is not None else [10.0 + 2.5 * z for z in range(len(slices_hu))]
    for n, z in enumerate(shuffle):  # files written in an order unrelated to the slices' positions
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = CTImageStorage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = FileDataset(str(folder / f"IM{n:04d}.dcm"), {}, file_meta=meta, preamble=b"\0" * 128)
        ds.SOPClassUID, ds.SOPInstanceUID, ds.SeriesInstanceUID = CTImageStorage, meta.MediaStorageSOPInstanceUID, series
        ds.Modality = "CT"
        ds.Rows, ds.Columns = slices_hu[z].shape
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 1
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.PixelSpacing = [spacing_xy[1], spacing_xy[0]]  # (between rows, between columns)
        if thickness is None:
            ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
            ds.ImagePositionPatient = [0.0, 0.0, positions[z]]
            ds.InstanceNumber = n + 1
        else:
            ds.SliceThickness, ds.InstanceNumber = thickness, z + 1
        ds.RescaleSlope, ds.RescaleIntercept = 2, -1024
        ds.PixelData = ((slices_hu[z] + 1024) // 2).astype("<i2").tobytes()
        ds.save_as(str(folder / f"IM{n:04d}.dcm"), enforce_file_format=True)
    (folder / "README.txt").write_text("not DICOM: skipped")


def test_dicom_series_order_spacing_and_hounsfield(tmp_path):
    """A CT series written in shuffled file order loads ordered by slice position, with pixel spacing and position
    step as spacing, and values rescaled to Hounsfield units exactly; a single file is refused with a hint to name
    the folder."""
    hu = ramp((4, 3, 5)).astype(np.float64) * 2 - 1000  # even, so (hu + 1024) / 2 is exact
    write_dicom_series(tmp_path / "ct", list(hu))
    spec = VolumeSpec(path=tmp_path / "ct")
    header = read_header(spec)
    assert header.format == "DICOM" and header.shape == (4, 3, 5)
    np.testing.assert_allclose(header.spacing, (0.7, 0.6, 2.5))
    np.testing.assert_array_equal(load_volume(spec), hu.astype(np.float32))
    one = error_of(VolumeSpec(path=tmp_path / "ct" / "IM0000.dcm"))
    assert "IM0000.dcm: a single DICOM file (got a file; expected volume.path naming the folder" in one


def test_dicom_without_geometry_is_ordered_by_instance_and_spaced_by_thickness(tmp_path):
    """Without position and orientation tags the slices are ordered by InstanceNumber and spaced by SliceThickness (3
    mm, not the instance step of 1)."""
    hu = ramp((4, 3, 5)).astype(np.float64) * 2 - 1000
    write_dicom_series(tmp_path / "ct", list(hu), thickness=3.0)
    header = read_header(VolumeSpec(path=tmp_path / "ct"))
    np.testing.assert_allclose(header.spacing, (0.7, 0.6, 3.0))  # not the InstanceNumber step, 1
    np.testing.assert_array_equal(load_volume(VolumeSpec(path=tmp_path / "ct")), hu.astype(np.float32))


def test_dicom_uneven_slices_are_refused(tmp_path):
    """Slices at uneven positions (steps of 2.5 and 5 mm) are refused with the range of steps, instead of being
    rendered as if even."""
    hu = ramp((4, 3, 5)).astype(np.float64) * 2 - 1000
    write_dicom_series(tmp_path / "ct", list(hu), positions=[0.0, 2.5, 5.0, 10.0])
    assert "DICOM slices unevenly spaced (got steps from 2.5 to 5 mm" in error_of(VolumeSpec(path=tmp_path / "ct"))


# --- MetaImage -----------------------------------------------------------------------------------


def metaimage(tmp_path, name, body: bytes, a, extra="", data_file="LOCAL", msb=False):
    nz, ny, nx = a.shape
    text = (f"ObjectType = Image\nNDims = 3\nBinaryData = True\nElementByteOrderMSB = {msb}\n{extra}"
            f"DimSize = {nx} {ny} {nz}\nElementSpacing = 0.25 0.5 4\nElementType = MET_SHORT\n"
            f"ElementDataFile = {data_file}\n")
    (tmp_path / name).write_bytes(text.encode() + body)
    return tmp_path / name


def test_metaimage_local_detached_big_endian_compressed(tmp_path):
    """MetaImage with local, detached, big-endian and zlib-compressed data all load the same array and spacing;
    truncated data and an unsupported element type are refused by name."""
    import zlib

    a = ramp((3, 4, 5))
    cases = [
        metaimage(tmp_path, "a.mha", a.astype("<i2").tobytes(), a),
        metaimage(tmp_path, "b.mha", a.astype(">i2").tobytes(), a, msb=True),
        metaimage(tmp_path, "c.mha", zlib.compress(a.astype("<i2").tobytes()), a, extra="CompressedData = True\n"),
    ]
    (tmp_path / "d.raw").write_bytes(a.astype("<i2").tobytes())
    cases.append(metaimage(tmp_path, "d.mhd", b"", a, data_file="d.raw"))
    for path in cases:
        spec = VolumeSpec(path=path)
        assert read_header(spec).spacing == (0.25, 0.5, 4.0), path
        np.testing.assert_array_equal(load_volume(spec), a, err_msg=str(path))
    truncated = metaimage(tmp_path, "t.mha", a.astype("<i2").tobytes()[:-2], a)
    assert "truncated MetaImage data: the header claims more voxels than the file holds (got 118 bytes" in \
        error_of(VolumeSpec(path=truncated))
    bad = metaimage(tmp_path, "u.mha", b"", a).read_text().replace("MET_SHORT", "MET_STRING")
    (tmp_path / "u.mha").write_text(bad)
    assert "unsupported MetaImage ElementType (got MET_STRING" in error_of(VolumeSpec(path=tmp_path / "u.mha"))


# --- TIFF ----------------------------------------------------------------------------------------


def test_tiff_stack_spacing_and_channels(tmp_path):
    """An ImageJ TIFF stack loads with its XY resolution and Z spacing; a two-channel hyperstack needs an index and
    index 1 gives the second channel; a single page or one RGB page is refused as not a stack."""
    import tifffile

    a = ramp((4, 5, 6), np.uint16)
    path = tmp_path / "stack.tif"
    tifffile.imwrite(str(path), a, imagej=True, resolution=(1 / 0.2, 1 / 0.3), metadata={"spacing": 1.5, "axes": "ZYX"})
    header = read_header(VolumeSpec(path=path))
    assert header.shape == (4, 5, 6)
    np.testing.assert_allclose(header.spacing, (0.2, 0.3, 1.5), rtol=1e-6)
    np.testing.assert_array_equal(load_volume(VolumeSpec(path=path)), a)
    two = np.stack([a, a + 1], axis=1)  # (z, c, y, x), as ImageJ stores hyperstacks
    tifffile.imwrite(str(tmp_path / "c.tif"), two, imagej=True, metadata={"axes": "ZCYX"})
    assert "4-D data needs an index (got shape (2, 4, 5, 6)" in error_of(VolumeSpec(path=tmp_path / "c.tif"))
    np.testing.assert_array_equal(load_volume(VolumeSpec(path=tmp_path / "c.tif", index=1)), a + 1)
    tifffile.imwrite(str(tmp_path / "one.tif"), a[0])
    assert "a single 2-D image, not a stack" in error_of(VolumeSpec(path=tmp_path / "one.tif"))
    # one RGB page has three axes, but only two of them spatial
    tifffile.imwrite(str(tmp_path / "rgb.tif"), ramp((5, 6, 3), np.uint8), photometric="rgb")
    assert "a single 2-D image, not a stack (got axes YXS" in error_of(VolumeSpec(path=tmp_path / "rgb.tif"))


# --- InVesalius and VolPack ----------------------------------------------------------------------


def write_inv3(path, a, spacing, size=None):
    plist = plistlib.dumps({"matrix": {"dtype": "int16", "filename": "matrix.dat", "shape": list(a.shape)},
                            "spacing": list(spacing), "modality": "CT"})
    blob = a.astype("<i2").tobytes()[:size]
    with tarfile.open(str(path), "w:gz") as tar:
        for name, data in (("tmpx/main.plist", plist), ("tmpx/matrix.dat", blob)):
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))


def test_inv3_project(tmp_path):
    """An InVesalius .inv3 project loads its matrix and spacing; a matrix.dat 20 bytes short is refused with the byte
    counts."""
    a = ramp((3, 4, 5)) - 1024
    write_inv3(tmp_path / "p.inv3", a, (0.9, 0.9, 1.5))
    spec = VolumeSpec(path=tmp_path / "p.inv3")
    assert read_header(spec).spacing == (0.9, 0.9, 1.5)
    np.testing.assert_array_equal(load_volume(spec), a)
    write_inv3(tmp_path / "t.inv3", a, (1, 1, 1), size=100)
    assert "truncated matrix.dat: the header claims more voxels than the file holds (got 100 bytes of voxel data; " \
           "expected 120 bytes)" in error_of(VolumeSpec(path=tmp_path / "t.inv3"))


def write_den(path, a, order="<", length=None):
    nz, ny, nx = a.shape
    lens = (nx, ny, nz)
    values = [1, 0, 0, 0, *(n - 1 for n in lens), *lens, 0, 0, 0, *(n - 1 for n in lens), *lens,
              0, 0, 0, *(n - 1 for n in lens), *lens, 0]
    head = struct.pack(order + "h" * 29 + "i", *values, a.size if length is None else length)
    path.write_bytes(head + a.astype(np.uint8).tobytes())


@pytest.mark.parametrize("order", ["<", ">"])
def test_den_file_either_byte_order(tmp_path, order):
    """A VolPack .den file loads the same voxels in either byte order; a header whose map_length disagrees with its
    dimensions is refused, quoting both."""
    a = ramp((3, 4, 5), np.uint8)
    write_den(tmp_path / "v.den", a, order)
    assert len(read_header(VolumeSpec(path=tmp_path / "v.den")).shape) == 3
    np.testing.assert_array_equal(load_volume(VolumeSpec(path=tmp_path / "v.den")), a)
    write_den(tmp_path / "bad.den", a, order, length=7)
    assert "inconsistent .den header (got map_len [5, 4, 3] and map_length 7" in error_of(VolumeSpec(path=tmp_path / "bad.den"))


# --- choosing the reader, refusing before allocating ---------------------------------------------


def test_reader_chosen_by_content(tmp_path):
    """The reader is chosen by the file's content: an NRRD without an extension loads, and an NRRD named .nii is
    refused saying what it really is."""
    import nrrd

    a = ramp()
    nrrd.write(str(tmp_path / "noext"), a, index_order="C")
    np.testing.assert_array_equal(load_volume(VolumeSpec(path=tmp_path / "noext")), a)
    nrrd.write(str(tmp_path / "wrong.nii"), a, index_order="C")
    msg = error_of(VolumeSpec(path=tmp_path / "wrong.nii"))
    assert "the contents are NRRD, not what the extension says (got a NRRD file named 'wrong.nii'; expected a NIfTI" in msg


def test_huge_header_is_refused_before_reading(tmp_path, monkeypatch):
    """A volume larger than the available memory is refused from its header with a ResourceError, without the voxel
    reader being called; volume_shape still answers from the header alone."""
    import nrrd

    a = ramp((3, 4, 5))
    nrrd.write(str(tmp_path / "v.nrrd"), a, index_order="C")
    monkeypatch.setattr(volume, "available_memory", lambda: 100)  # less than the 120 bytes stored

    def never(*args):
        raise AssertionError("the voxels were read")

    monkeypatch.setitem(formats.FORMATS, "NRRD", dataclasses.replace(formats.FORMATS["NRRD"], read=never))
    with pytest.raises(ResourceError, match=r"v.nrrd: too large to load \(got a NRRD volume of \(3, 4, 5\) int16"):
        load_volume(VolumeSpec(path=tmp_path / "v.nrrd"))
    assert volume_shape(VolumeSpec(path=tmp_path / "v.nrrd")) == (3, 4, 5)  # the shape needs no voxel
    assert config.available_memory() > 100  # only the module's name was replaced


def test_nan_is_replaced_when_the_scene_says_so(tmp_path):
    """Non-finite voxels are refused by default; volume.nan = -1000 replaces NaN and infinity with -1000 and leaves
    the other voxels as they are; 'error' keeps the refusal."""
    a = ramp().astype(np.float32)
    a[1, 2, 3], a[0, 0, 0] = np.nan, np.inf
    np.save(tmp_path / "n.npy", a)
    assert "non-finite voxels (got 1 NaN and 1 infinite" in error_of(VolumeSpec(path=tmp_path / "n.npy"))
    scene = parse_scene({"volume": {"path": str(tmp_path / "n.npy"), "nan": -1000},
                         "render": {"mode": "mip"}})
    out = load_volume(scene.volume)
    assert out[1, 2, 3] == out[0, 0, 0] == -1000 and out[2, 2, 2] == a[2, 2, 2]
    assert parse_scene({"volume": {"path": str(tmp_path / "n.npy"), "nan": "error"},
                        "render": {"mode": "mip"}}).volume.nan is None


def test_scene_takes_the_spacing_from_the_header_unless_it_sets_one(tmp_path):
    """The scene takes a file's spacing from its header unless volume.spacing is given; a format without spacing
    (.npy) gets 1, 1, 1."""
    import nrrd

    nrrd.write(str(tmp_path / "v.nrrd"), ramp(), {"spacings": [0.5, 0.5, 2.0]}, index_order="C")
    base = {"render": {"mode": "mip"}}
    assert parse_scene({"volume": {"path": str(tmp_path / "v.nrrd")}, **base}).volume.spacing == (0.5, 0.5, 2.0)
    given = parse_scene({"volume": {"path": str(tmp_path / "v.nrrd"), "spacing": [1, 1, 1]}, **base})
    assert given.volume.spacing == (1.0, 1.0, 1.0)
    np.save(tmp_path / "v.npy", ramp())
    assert parse_scene({"volume": {"path": str(tmp_path / "v.npy")}, **base}).volume.spacing == (1.0, 1.0, 1.0)


def test_description_reports_range_memory_and_non_finite(tmp_path):
    """describe reports shape, value range (0 to 345 for the ramp) ignoring NaN, the non-finite count, and spectrum
    bytes equal to the half spectrum of the extended shape."""
    from fdrender.renderer import spectrum

    a = ramp((4, 5, 6)).astype(np.float32)
    a[0, 0, 1] = np.nan
    np.save(tmp_path / "v.npy", a)
    d = volume.describe(VolumeSpec(path=tmp_path / "v.npy"))
    assert d.shape == (4, 5, 6) and d.value_range == (0.0, 345.0) and d.non_finite == 1
    padded = spectrum.extended_shape((4, 5, 6), "zero")
    assert d.spectrum_bytes == padded[0] * padded[1] * (padded[2] // 2 + 1) * 8
    assert json.dumps(d.header.dtype.name) == '"float32"'


def test_header_missing_a_required_field_is_named(tmp_path):
    """An NRRD header without 'sizes' is refused with a message naming the file, the format and the missing field."""
    (tmp_path / "v.nrrd").write_text("NRRD0004\ntype: short\ndimension: 3\nencoding: raw\n\n")
    msg = error_of(VolumeSpec(path=tmp_path / "v.nrrd"))
    assert msg.startswith(f"{tmp_path / 'v.nrrd'}: ") and "NRRD" in msg and "sizes" in msg


@pytest.mark.parametrize(("damage", "file"), [("garbage", "IM0001.dcm"), ("truncated", "IM0002.dcm")])
def test_a_damaged_first_or_last_dicom_slice_fails_the_series_naming_the_file(tmp_path, damage, file):
    """The file holding the first slice overwritten with garbage, or the last slice's file cut after its preamble:
    either used to be skipped, leaving an evenly spaced volume one slice short (exit 0). Now the series fails,
    naming the file; the README beside the slices is still left out without a word. With volume.skip_unreadable the
    file is left out as the user chose, with one warning naming it."""
    hu = ramp((4, 3, 5)).astype(np.float64) * 2 - 1000
    write_dicom_series(tmp_path / "ct", list(hu))  # IM0001 holds slice 0, IM0002 slice 3
    target = tmp_path / "ct" / file
    target.write_bytes(b"not a slice " * 40 if damage == "garbage" else target.read_bytes()[:200])
    message = error_of(VolumeSpec(path=tmp_path / "ct"))
    assert message.startswith(f"{target}: a file of the DICOM series cannot be read (got ")
    assert message.endswith("; expected every DICOM file of the folder readable (replace or remove the damaged file, "
                            "or set volume.skip_unreadable = true to leave it out))")
    # the user's choice: left out with a warning naming it, three slices of the four
    with pytest.warns(FdrenderWarning) as record:
        loaded = load_volume(VolumeSpec(path=tmp_path / "ct", skip_unreadable=True))
    assert [str(w.message) for w in record] == [f"{message}; left out (volume.skip_unreadable)"]
    np.testing.assert_array_equal(loaded, hu[1:] if file == "IM0001.dcm" else hu[:3])
