"""Readers bounded by their header's claim: compressed data is inflated only up to the size the header claims,
detached data far larger than the claim is refused, .npz members are checked against memory before their data
is read, and a detached header's data file must lie in the header's own folder."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import zlib

import numpy as np
import pytest

import fdrender.io.volume as volume_module
from fdrender.errors import ResourceError, VolumeError
from fdrender.io import formats
from fdrender.io.volume import load_volume, read_header
from fdrender.run import prepare as prepare_module
from fdrender.run.load import parse_scene
from fdrender.scene import VolumeSpec

BOMB = 128 * 2**20  # inflated bytes; 0.6 MB compressed (under the far-larger bound, so inflation is what stops it)


def zeros_stream(size: int, wbits: int = zlib.MAX_WBITS) -> bytes:
    """`size` zero bytes as one deflate stream (zlib or gzip framing), compressed fast."""
    compressor = zlib.compressobj(1, zlib.DEFLATED, wbits)
    chunk = bytes(2**20)
    return b"".join(compressor.compress(chunk) for _ in range(size // len(chunk))) + compressor.flush()


def error_of(spec) -> str:
    with pytest.raises(VolumeError) as info:
        load_volume(spec)
    return str(info.value)


# Loads the volume under an address-space limit 64 MiB above what the interpreter holds once imported, so a
# reader that inflates the bomb fails the test with a MemoryError instead of taking the machine's memory.
UNDER_LIMIT = textwrap.dedent("""
    import resource, sys
    from fdrender.errors import VolumeError
    from fdrender.io.volume import load_volume
    from fdrender.scene import VolumeSpec
    with open("/proc/self/status") as status:
        vm = next(int(line.split()[1]) * 1024 for line in status if line.startswith("VmSize:"))
    resource.setrlimit(resource.RLIMIT_AS, (vm + 64 * 2**20, resource.RLIM_INFINITY))
    try:
        load_volume(VolumeSpec(path=sys.argv[1]))
    except VolumeError as err:
        print(err)
        sys.exit(1)
""")


def load_under_limit(path) -> subprocess.CompletedProcess:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-c", UNDER_LIMIT, str(path)], capture_output=True, text=True,
                          timeout=120, env=env)


def test_a_compressed_metaimage_that_inflates_past_its_claim_is_refused_within_the_memory_limit(tmp_path):
    """A 0.6 MB .mha whose zlib data claims 8^3 bytes and inflates to 128 MiB: decompression stops just past the 512
    bytes claimed and the file is refused by name, under an address-space limit the whole inflation would break."""
    path = tmp_path / "bomb.mha"
    path.write_bytes(b"ObjectType = Image\nNDims = 3\nDimSize = 8 8 8\nElementType = MET_UCHAR\n"
                     b"CompressedData = True\nElementDataFile = LOCAL\n" + zeros_stream(BOMB))
    done = load_under_limit(path)
    assert done.returncode == 1, done.stdout + done.stderr
    assert done.stdout == (f"{path}: MetaImage data inflates to more than the header claims (got more than 512 bytes; "
                           "expected 512 bytes)\n")


def test_a_gzip_nrrd_that_inflates_past_its_claim_is_refused_within_the_memory_limit(tmp_path):
    """The same bomb as NRRD gzip data: pynrrd inflated all of it; now the reader stops at the claim."""
    path = tmp_path / "bomb.nrrd"
    path.write_bytes(b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 8 8 8\nencoding: gzip\n\n"
                     + zeros_stream(BOMB, 16 + zlib.MAX_WBITS))
    done = load_under_limit(path)
    assert done.returncode == 1, done.stdout + done.stderr
    assert done.stdout == (f"{path}: NRRD data inflates to more than the header claims (got more than 512 bytes; "
                           "expected 512 bytes)\n")


def test_compressed_data_within_its_claim_still_loads(tmp_path):
    """The bound is the claim, not less: zlib MetaImage and gzip and bzip2 NRRD data of exactly the claimed size,
    each voxel distinct, come back as the array written."""
    import bz2
    import gzip

    a = np.arange(60, dtype="<u2").reshape(3, 4, 5)
    (tmp_path / "m.mha").write_bytes(b"NDims = 3\nDimSize = 5 4 3\nElementType = MET_USHORT\nCompressedData = True\n"
                                     b"ElementDataFile = LOCAL\n" + zlib.compress(a.tobytes()))
    for name, blob, encoding in (("g.nrrd", gzip.compress(a.tobytes()), "gzip"),
                                 ("b.nrrd", bz2.compress(a.tobytes()), "bzip2")):
        (tmp_path / name).write_bytes(f"NRRD0004\ntype: ushort\ndimension: 3\nsizes: 5 4 3\nendian: little\n"
                                      f"encoding: {encoding}\n\n".encode() + blob)
    for name in ("m.mha", "g.nrrd", "b.nrrd"):
        np.testing.assert_array_equal(load_volume(VolumeSpec(path=tmp_path / name)), a, err_msg=name)


@pytest.mark.parametrize("kind", ["nhdr", "mhd"])
def test_a_detached_data_file_far_larger_than_the_claim_is_refused(tmp_path, kind):
    """A header claiming 8^3 bytes whose data file holds 4 MiB is refused from its header, naming the header and
    the sizes, before a byte of data is read."""
    (tmp_path / "big.raw").write_bytes(bytes(4 * 2**20))
    if kind == "nhdr":
        (tmp_path / "v.nhdr").write_text("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 8 8 8\nencoding: raw\n"
                                         "data file: big.raw\n\n")
        what = "the NRRD data"
    else:
        (tmp_path / "v.mhd").write_text("NDims = 3\nDimSize = 8 8 8\nElementType = MET_UCHAR\nElementDataFile = big.raw\n")
        what = "the MetaImage data"
    path = tmp_path / f"v.{kind}"
    assert error_of(VolumeSpec(path=path)) == (f"{path}: {what} is far larger than the header claims (got 4194304 "
                                               f"bytes; expected about 512 bytes, at most {2 * 512 + 2**20})")


def test_an_npz_member_is_checked_against_memory_before_its_data_is_read(tmp_path, monkeypatch):
    """An .npz member of 2 MiB with 1 MiB available is refused as too large from its own header, and its voxels
    are never read; the member's shape is known without them, so --memory-limit refuses it before loading."""
    np.savez(tmp_path / "v.npz", v=np.zeros((64, 64, 64), np.float64))
    spec = VolumeSpec(path=tmp_path / "v.npz")
    monkeypatch.setattr(volume_module, "available_memory", lambda: 2**20)
    monkeypatch.setattr(volume_module, "_read_items", lambda *a, **k: pytest.fail("the voxels were read"))
    with pytest.raises(ResourceError) as info:
        load_volume(spec)
    assert str(info.value).startswith(f"{tmp_path / 'v.npz'}: array 'v': too large to load (got a numpy .npz volume "
                                      "of (64, 64, 64) float64")
    assert volume_module.volume_shape(spec) == (64, 64, 64)

    scene = parse_scene({"volume": {"path": str(tmp_path / "v.npz")}, "camera": {"size": [8, 8]},
                         "transfer_function": {"points": [{"value": 0.0, "opacity": 0.5}]}})
    monkeypatch.setattr(volume_module, "load_volume", lambda *a: pytest.fail("loaded before the memory check"))
    with pytest.raises(ResourceError, match="computing the spectrum of the volume"):
        prepare_module.prepare(scene, memory_limit=2**20)


# --- detached files stay beside their header -----------------------------------------------------


def detached_header(folder, kind: str, name: str):
    """A .nhdr or .mhd in `folder` naming `name` as its 2x2x2 uchar data file."""
    if kind == "nhdr":
        text = f"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: {name}\n\n"
    else:
        text = f"NDims = 3\nDimSize = 2 2 2\nElementType = MET_UCHAR\nElementDataFile = {name}\n"
    path = folder / f"v.{kind}"
    path.write_text(text)
    return path


@pytest.mark.parametrize("kind", ["nhdr", "mhd"])
def test_a_detached_data_file_outside_the_headers_folder_is_refused(tmp_path, kind):
    """'../secret', an absolute path and a symbolic link in the folder that leads out of it are each refused with
    the file named and the rule; the same file in the folder, or in a subfolder, loads. The spectrum cache's key
    (which digests the data file) leaves it out too, so no byte of it is read."""
    secret = tmp_path / "secret"
    secret.write_bytes(bytes(range(8)))
    folder = tmp_path / "volume"
    (folder / "data").mkdir(parents=True)
    (folder / "data" / "v.raw").write_bytes(bytes(range(8)))
    (folder / "link").symlink_to(secret)
    what = "the NRRD data file" if kind == "nhdr" else "the MetaImage ElementDataFile"
    base = os.path.realpath(folder)

    path = detached_header(folder, kind, "../secret")
    assert error_of(VolumeSpec(path=path)) == (
        f"{path}: {what} lies outside the header's folder (got '../secret', which is {os.path.realpath(secret)}; "
        f"expected a file in {base} or below it, or volume.allow_external_data = true)")
    assert formats.detached_files(path) == []  # what the cache key digests beside the header: nothing of it
    path = detached_header(folder, kind, str(secret))
    assert error_of(VolumeSpec(path=path)) == (
        f"{path}: {what} is an absolute path (got {str(secret)!r}; expected a file name relative to the header's "
        "folder, in it or below it, or volume.allow_external_data = true)")
    path = detached_header(folder, kind, "link")
    assert "lies outside the header's folder (got 'link'" in error_of(VolumeSpec(path=path))
    path = detached_header(folder, kind, "data/v.raw")
    np.testing.assert_array_equal(load_volume(VolumeSpec(path=path)).ravel(), np.arange(8))
    assert read_header(VolumeSpec(path=path)).shape == (2, 2, 2)


def test_an_invesalius_matrix_far_larger_than_its_plist_claims_is_refused(tmp_path):
    """An .inv3 whose main.plist claims 8^3 int16 voxels and whose matrix.dat holds 4 MiB (a few KB in the gzip
    tar) used to be inflated whole; it is refused from the member's size, before its data is read."""
    import io
    import plistlib
    import tarfile

    plist = plistlib.dumps({"matrix": {"dtype": "int16", "filename": "matrix.dat", "shape": [8, 8, 8]}})
    path = tmp_path / "p.inv3"
    with tarfile.open(str(path), "w:gz") as tar:
        for name, data in (("p/main.plist", plist), ("p/matrix.dat", bytes(4 * 2**20))):
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    assert error_of(VolumeSpec(path=path)) == (f"{path}: the project's matrix.dat is far larger than the header claims "
                                               f"(got 4194304 bytes; expected about 1024 bytes, at most {2 * 1024 + 2**20})")


def test_volume_allow_external_data_opts_in_to_a_data_file_outside_the_folder(tmp_path):
    """With volume.allow_external_data = true the header's '../shared/v.raw' is read (as ITK and pynrrd would),
    through load_volume and the cache key's digest (which then covers the data file's bytes); the key itself is not
    in the scene hash, since it says what may be read, not what is rendered."""
    from fdrender.io import cache as cache_module
    from fdrender.io import provenance

    (tmp_path / "shared").mkdir()
    (tmp_path / "shared" / "v.raw").write_bytes(bytes(range(8)))
    (tmp_path / "volume").mkdir()
    path = detached_header(tmp_path / "volume", "nhdr", "../shared/v.raw")
    tables = {"camera": {"size": [8, 8]}, "transfer_function": {"points": [{"value": 0.0, "opacity": 0.5}]}}
    closed = parse_scene({"volume": {"path": str(path)}, **tables})
    opened = parse_scene({"volume": {"path": str(path), "allow_external_data": True}, **tables})
    assert "lies outside the header's folder" in error_of(closed.volume)
    np.testing.assert_array_equal(load_volume(opened.volume).ravel(), np.arange(8))
    digest = cache_module.key_material(opened)["source"]["sha256"]
    (tmp_path / "shared" / "v.raw").write_bytes(bytes(range(1, 9)))
    assert cache_module.key_material(opened)["source"]["sha256"] != digest  # the data file is in the key
    assert "allow_external_data" not in provenance.canonical_scene(opened, opened.camera)["volume"]
