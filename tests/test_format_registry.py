"""The registry of volume formats: each suffix names one format, each content test recognises its own files and
no other's, a format registered from outside the package loads like a built-in, and docs/formats.md lists the
registry as it is."""

import re
import struct
from pathlib import Path

import numpy as np
import pytest
from test_formats import metaimage, ramp, write_den, write_dicom_series, write_inv3

from fdrender.errors import VolumeError
from fdrender.io import cache, formats, volume
from fdrender.io.formats import Format, Header, Notes, Probe
from fdrender.io.volume import load_volume, read_header, volume_shape
from fdrender.run.load import parse_scene
from fdrender.scene import VolumeSpec

DOCS = Path(__file__).resolve().parents[1] / "docs" / "formats.md"
BUILT_IN = ("NIfTI", "NRRD", "MetaImage", "TIFF", "InVesalius", "VolPack .den", "DICOM")
# The suffixes as the "unknown volume format" message listed them before the registry: it must not change.
SUFFIXES = (".npy", ".npz", ".raw", ".nii", ".nii.gz", ".nrrd", ".nhdr", ".mhd", ".mha", ".tif", ".tiff", ".inv3",
            ".den", ".dcm")


def names() -> tuple[str, ...]:
    return tuple(fmt.name for fmt in formats.registered())


def claimants(path) -> list[str]:
    """Every registered format whose content test accepts the file, not only the one sniff picks."""
    probe = Probe(path)
    return [f.name for f in formats.registered() if f.magic is not None and f.magic(probe) is not None]


# --- consistency ---------------------------------------------------------------------------------


def test_each_suffix_names_exactly_one_format_and_the_longest_wins():
    """A suffix two formats claimed would make the choice depend on their order; a numpy suffix claimed by a format
    would never reach it (volume.py reads those itself). The suffix list in messages is what it was."""
    assert names() == BUILT_IN
    owners = {}
    for fmt in formats.registered():
        for suffix in fmt.suffixes:
            owners.setdefault(suffix, []).append(fmt.name)
            assert formats.of_suffix(f"dir.x/Volume{suffix.upper()}") is fmt  # any case, only the name counts
    assert all(len(names) == 1 for names in owners.values()), owners
    assert not set(owners) & set(volume.NUMPY_SUFFIXES)
    assert formats.of_suffix("head.nii.gz").name == "NIfTI" and formats.of_suffix("v.raw.gz") is None
    assert formats.of_suffix("notes.txt") is None and formats.of_suffix("nii") is None
    assert volume.SUFFIXES == SUFFIXES == (*volume.NUMPY_SUFFIXES, *formats.suffixes())


def test_every_module_of_the_package_registers_its_format():
    """A new format is a module in fdrender/io/formats/ and nothing else: importing the package imports each of
    its modules, and each built-in format is the FORMAT of one of them."""
    import importlib
    import pkgutil

    modules = [m.name for m in pkgutil.iter_modules(formats.__path__) if not m.name.startswith("_")]
    assert len(modules) == len(BUILT_IN)
    registered_by = {importlib.import_module(f"fdrender.io.formats.{m}").FORMAT.name: m for m in modules}
    assert sorted(registered_by) == sorted(BUILT_IN)
    assert all(formats.FORMATS[name] is importlib.import_module(f"fdrender.io.formats.{m}").FORMAT
               for name, m in registered_by.items())


def test_each_format_has_both_readers_and_notes_that_match_what_it_does():
    """docs/formats.md is made from the notes: a signature or data-file note where the format has no content test
    or no detached files (or the reverse) would document something the code does not do."""
    for fmt in formats.registered():
        assert callable(fmt.header) and callable(fmt.read), fmt.name
        assert fmt.description and "\n" not in fmt.description and fmt.suffixes, fmt.name
        assert bool(fmt.notes.signature) == (fmt.magic is not None), fmt.name
        assert bool(fmt.notes.data_files) == (fmt.detached is not None), fmt.name
        assert fmt.notes.layout, fmt.name


def test_register_refuses_a_taken_name_or_suffix():
    """A second format under a taken name, or claiming another's suffix, or an upper-case suffix (the lookup
    lower-cases names, so it could never match) is refused with what is wrong, and the registry stays as it was."""
    nrrd = formats.FORMATS["NRRD"]
    with pytest.raises(ValueError, match="'NRRD' is registered already"):
        formats.register(nrrd)
    with pytest.raises(ValueError, match=r"suffix '\.nhdr' belongs to 'NRRD'"):
        formats.register(Format("Other", "x", (".nhdr",), 99, nrrd.header, nrrd.read, nrrd.notes))
    with pytest.raises(ValueError, match=r"suffix '\.NHDR' is not a lower-case"):
        formats.register(Format("Other", "x", (".NHDR",), 99, nrrd.header, nrrd.read, nrrd.notes))
    assert names() == BUILT_IN and len(formats.FORMATS) == len(BUILT_IN)  # nothing half-registered


def written_files(tmp_path) -> dict[str, list[Path]]:
    """A file (or folder) of each format as its usual writer makes it, by the name sniff should give."""
    import nibabel
    import nrrd
    import tifffile

    a = ramp((3, 4, 5))
    nrrd.write(str(tmp_path / "a.nrrd"), a, index_order="C")
    nibabel.save(nibabel.Nifti1Image(a.T, np.eye(4)), str(tmp_path / "a.nii"))
    nibabel.save(nibabel.Nifti1Image(a.T, np.eye(4)), str(tmp_path / "a.nii.gz"))
    tifffile.imwrite(str(tmp_path / "a.tif"), a.astype(np.uint16), imagej=True, metadata={"axes": "ZYX"})
    tifffile.imwrite(str(tmp_path / "big.tif"), a.astype(np.uint16), bigtiff=True, photometric="minisblack")
    write_inv3(tmp_path / "a.inv3", a, (1, 1, 1))
    write_den(tmp_path / "a.den", a.astype(np.uint8))
    write_dicom_series(tmp_path / "ct", list(a.astype(np.float64) * 2 - 1000), shuffle=(2, 0, 1))
    np.save(tmp_path / "a.npy", a)
    np.savez(tmp_path / "a.npz", a=a)
    (tmp_path / "a.raw").write_bytes(a.tobytes())
    return {
        "NRRD": [tmp_path / "a.nrrd"],
        "NIfTI": [tmp_path / "a.nii", tmp_path / "a.nii.gz"],
        "MetaImage": [metaimage(tmp_path, "a.mha", a.astype("<i2").tobytes(), a)],
        "TIFF": [tmp_path / "a.tif", tmp_path / "big.tif"],
        "InVesalius": [tmp_path / "a.inv3"],
        "DICOM": [tmp_path / "ct", tmp_path / "ct" / "IM0000.dcm"],
        None: [tmp_path / "a.den", tmp_path / "a.npy", tmp_path / "a.npz", tmp_path / "a.raw"],
    }


def test_each_writers_file_is_claimed_by_its_own_content_test_and_no_other(tmp_path):
    """Content tests that overlap would make a file's format depend on which signature sits earlier; on the files
    the usual writers make none does. .den and numpy files have no content test: their suffix names them."""
    for name, paths in written_files(tmp_path).items():
        for path in paths:
            assert claimants(path) == ([] if name is None else [name]), path
            assert formats.sniff(path) == name, path
    assert formats.sniff(tmp_path / "a.nrrd") == formats.sniff(str(tmp_path / "a.nrrd"))  # str or Path


def test_the_earliest_signature_wins(tmp_path):
    """A NRRD whose attached voxels happen to hold NIfTI's magic at byte 344, and a TIFF whose bytes hold DICOM's
    at byte 128, are still what their first bytes say: a payload cannot take over its container."""
    head = b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 20 20 1\nencoding: raw\n\n"
    data = bytearray(400)
    data[344 - len(head):348 - len(head)] = b"n+1\x00"
    (tmp_path / "v.nrrd").write_bytes(head + bytes(data))
    assert claimants(tmp_path / "v.nrrd") == ["NIfTI", "NRRD"] and formats.sniff(tmp_path / "v.nrrd") == "NRRD"
    np.testing.assert_array_equal(load_volume(VolumeSpec(path=tmp_path / "v.nrrd")),
                                  np.frombuffer(bytes(data), np.uint8).reshape(1, 20, 20))
    tif = bytearray(200)
    tif[:4], tif[128:132] = b"II*\x00", b"DICM"
    (tmp_path / "dual").write_bytes(bytes(tif))
    assert claimants(tmp_path / "dual") == ["TIFF", "DICOM"] and formats.sniff(tmp_path / "dual") == "TIFF"


def test_detached_files_come_from_the_format_of_the_suffix(tmp_path):
    """The cache digests these with the header: a .nhdr's data file, a .mhd's ElementDataFile; none for an attached
    header or an unreadable one (load_volume reports that)."""
    (tmp_path / "v.nhdr").write_text("NRRD0004\ntype: short\ndimension: 3\nsizes: 5 4 3\nencoding: raw\n"
                                     "data file: v.raw\n\n")
    assert formats.detached_files(tmp_path / "v.nhdr") == [tmp_path / "v.raw"]
    a = ramp((3, 4, 5))
    assert formats.detached_files(metaimage(tmp_path, "d.mhd", b"", a, data_file="d.raw")) == [tmp_path / "d.raw"]
    assert formats.detached_files(metaimage(tmp_path, "l.mha", a.tobytes(), a)) == []
    (tmp_path / "bad.mhd").write_text("no header here\n")
    assert formats.detached_files(tmp_path / "bad.mhd") == []
    assert formats.detached_files(tmp_path / "v.nii") == formats.detached_files(tmp_path / "v.npy") == []


# --- a format from outside the package -----------------------------------------------------------

def toy_line(path) -> tuple[list[str], int]:
    """A toy file's first line, 'TOYVOL nx ny nz [data file]', in words, and the offset of the byte after it."""
    blob = Path(path).read_bytes()
    end = blob.index(b"\n") + 1
    return blob[:end].decode().split(), end


def toy_header(path) -> Header:
    words, end = toy_line(path)
    nx, ny, nz = (int(n) for n in words[1:4])
    stored = (Path(path).parent / words[4]).stat().st_size if len(words) > 4 else Path(path).stat().st_size - end
    if stored < nx * ny * nz:
        raise VolumeError(f"{path}: truncated toy volume (got {stored} bytes; expected {nx * ny * nz})")
    return Header("Toy", (nz, ny, nx), np.dtype(np.uint8), (1.0, 1.0, 2.0), "x fastest")


def toy_read(path, header: Header, index) -> np.ndarray:
    words, end = toy_line(path)
    blob = (Path(path).parent / words[4]).read_bytes() if len(words) > 4 else Path(path).read_bytes()[end:]
    return np.frombuffer(blob, np.uint8, count=int(np.prod(header.shape))).reshape(header.shape)


TOY = Format(
    "Toy", "a made-up format: a line of sizes, then uint8 voxels or the name of the file that holds them",
    (".toyvol",), 1000, toy_header, toy_read,
    Notes(signature="`TOYVOL` at byte 0", layout="the first line", spacing="always (1, 1, 2)", stacks="",
          compression="", data_files="the first line's fifth word", library=""),
    magic=lambda probe: 0 if probe.head.startswith(b"TOYVOL ") else None,
    detached=lambda path: [Path(path).parent / w for w in toy_line(path)[0][4:5]],
)


@pytest.fixture
def toy():
    formats.register(TOY)
    yield TOY
    if "Toy" in formats.FORMATS:  # the test may have taken it out already
        formats.unregister("Toy")


def test_a_format_registered_from_outside_loads_like_a_built_in(tmp_path, toy):
    """Registering a Format is all a new format needs: load_volume, read_header, volume_shape, the scene's
    spacing default, sniffing, the suffix list in messages and the cache key all find it, and none does once it
    is unregistered."""
    a = ramp((3, 4, 5), np.uint8)
    (tmp_path / "v.toyvol").write_bytes(b"TOYVOL 5 4 3\n" + a.tobytes())
    spec = VolumeSpec(path=tmp_path / "v.toyvol")
    out = load_volume(spec)
    assert out.dtype == np.float32 and out.flags.c_contiguous
    np.testing.assert_array_equal(out, a)
    assert read_header(spec) == Header("Toy", (3, 4, 5), np.dtype(np.uint8), (1.0, 1.0, 2.0), "x fastest")
    assert volume_shape(spec) == (3, 4, 5)
    scene = parse_scene({"volume": {"path": str(spec.path)}, "render": {"mode": "mip"}})
    assert scene.volume.spacing == (1.0, 1.0, 2.0)  # the header's, as for every format

    (tmp_path / "noext").write_bytes(b"TOYVOL 5 4 3\n" + a.tobytes())  # found by content
    np.testing.assert_array_equal(load_volume(VolumeSpec(path=tmp_path / "noext")), a)
    (tmp_path / "w.nrrd").write_bytes(b"TOYVOL 5 4 3\n" + a.tobytes())
    assert "the contents are Toy, not what the extension says (got a Toy file named 'w.nrrd'; expected a NRRD" \
        in error_of(VolumeSpec(path=tmp_path / "w.nrrd"))
    (tmp_path / "t.toyvol").write_bytes(b"TOYVOL 5 4 3\n" + a.tobytes()[:-1])
    assert error_of(VolumeSpec(path=tmp_path / "t.toyvol")) == \
        f"{tmp_path / 't.toyvol'}: truncated toy volume (got 59 bytes; expected 60)"
    (tmp_path / "v.vtk").write_bytes(b"# vtk DataFile")
    assert f"expected one of {', '.join(SUFFIXES)}, .toyvol, or a folder of DICOM files" in \
        error_of(VolumeSpec(path=tmp_path / "v.vtk"))

    (tmp_path / "h.toyvol").write_text("TOYVOL 5 4 3 h.bin\n")
    (tmp_path / "h.bin").write_bytes(a.tobytes())
    assert formats.detached_files(tmp_path / "h.toyvol") == [tmp_path / "h.bin"]
    detached = parse_scene({"volume": {"path": str(tmp_path / "h.toyvol")}, "render": {"mode": "mip"}})
    np.testing.assert_array_equal(load_volume(detached.volume), a)
    before = cache.key_material(detached)
    (tmp_path / "h.bin").write_bytes((a + 1).tobytes())  # the header is the same: only the data file changed
    assert cache.key_material(detached) != before

    formats.unregister("Toy")
    assert names() == BUILT_IN and volume.SUFFIXES == SUFFIXES
    assert error_of(spec) == (f"{spec.path}: unknown volume format (got suffix '.toyvol'; expected one of "
                              f"{', '.join(SUFFIXES)}, or a folder of DICOM files)")
    assert formats.sniff(tmp_path / "noext") is None and formats.detached_files(tmp_path / "h.toyvol") == []


def error_of(spec) -> str:
    with pytest.raises(VolumeError) as info:
        load_volume(spec)
    return str(info.value)


# --- docs/formats.md -----------------------------------------------------------------------------

BEGIN, END = "<!-- begin: python -m fdrender.io.formats -->\n", "<!-- end: python -m fdrender.io.formats -->\n"


def test_docs_list_the_registry_as_it_is():
    """The list and table between the markers are what `python -m fdrender.io.formats` prints now, and the numpy
    section names exactly volume.py's own suffixes: a format added, renamed or changed without the docs fails."""
    text = DOCS.read_text(encoding="utf-8")
    assert text.count(BEGIN) == text.count(END) == 1
    generated = text[text.index(BEGIN) + len(BEGIN):text.index(END)]
    assert generated == formats.table(), ("docs/formats.md is out of date: put the output of "
                                          "`python -m fdrender.io.formats` between its markers")
    numpy_section = text[text.index("## numpy and raw files"):]
    numpy_section = numpy_section[:numpy_section.index("\n## ", 1)]
    assert re.findall(r"^\| `(\.[a-z]+)`", numpy_section, flags=re.MULTILINE) == list(volume.NUMPY_SUFFIXES)


def test_the_docs_example_module_is_a_working_format(tmp_path):
    """The module docs/formats.md gives as the recipe registers, loads through load_volume, refuses a truncated
    file, and its content test claims its files alone."""
    text = DOCS.read_text(encoding="utf-8")
    source = re.search(r"```python\n(.*?)```", text[text.index("## Adding a format"):], flags=re.DOTALL).group(1)
    exec(compile(source, str(DOCS), "exec"), {"__name__": "vox8_example"})  # noqa: S102 - our own docs; registers VOX8
    try:
        a = ramp((3, 4, 5), np.uint8)
        (tmp_path / "v.vox8").write_bytes(b"VOX8" + struct.pack("<3I", 5, 4, 3) + a.tobytes())
        np.testing.assert_array_equal(load_volume(VolumeSpec(path=tmp_path / "v.vox8")), a)
        assert read_header(VolumeSpec(path=tmp_path / "v.vox8")).format == "VOX8"
        assert claimants(tmp_path / "v.vox8") == ["VOX8"]
        (tmp_path / "t.vox8").write_bytes(b"VOX8" + struct.pack("<3I", 5, 4, 3) + a.tobytes()[:-1])
        assert "t.vox8: truncated VOX8 file: the header claims more voxels than the file holds (got 59 bytes" \
            in error_of(VolumeSpec(path=tmp_path / "t.vox8"))
        for paths in written_files(tmp_path).values():
            assert all("VOX8" not in claimants(path) for path in paths)
    finally:
        formats.unregister("VOX8")
