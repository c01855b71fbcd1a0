"""The spectrum cache: keys, hits as read-only maps, concurrent writers, corruption, failing disks, the CLI."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from cli_support import PHANTOM_VOLUME, run, scene_text

from fdrender.errors import FdrenderWarning
from fdrender.io import cache as cache_module
from fdrender.io import image, volume
from fdrender.io.cache import SpectrumCache
from fdrender.renderer import pipeline
from fdrender.run.load import parse_scene
from fdrender.run.prepare import prepare

REPO = Path(__file__).resolve().parents[1]
PHANTOM = {"phantom": "marschner-lobb", "shape": [12, 12, 12]}
# a 12^3 volume, zero padded to 16^3: a (16, 16, 9) complex64 half spectrum after one 4096-byte header page
ENTRY_SIZE = 4096 + 16 * 16 * 9 * 8


def make_scene(volume_table: dict | None = None, **sections: dict):
    data = {
        "volume": dict(PHANTOM if volume_table is None else volume_table),
        "camera": {"size": [16, 16]},
        "transfer_function": {"points": [{"value": 0.0, "opacity": 0.0}, {"value": 1.0, "opacity": 0.5}]},
    }
    for name, table in sections.items():
        data.setdefault(name, {}).update(table)
    return parse_scene(data)


def key(scene) -> str:
    return cache_module.key_of(cache_module.key_material(scene))


def spectra(directory: Path) -> list[str]:
    return sorted(p.name for p in Path(directory).glob("*.spectrum"))


def frame_bytes(prepared, scene) -> bytes:
    return pipeline.render_frame(prepared, scene, scene.camera).rgba.tobytes()


@pytest.fixture
def cache(tmp_path):
    return SpectrumCache(tmp_path / "cache")


@pytest.fixture
def loads(monkeypatch):
    """Counts volume loads (a load is a miss); .forbid() makes the next one fail the test."""

    class Loads:
        count = 0
        forbidden = False

        def forbid(self):
            self.forbidden = True

    record, real = Loads(), volume.load_volume

    def load_volume(spec):
        assert not record.forbidden, "the volume was loaded: expected a cache hit"
        record.count += 1
        return real(spec)

    monkeypatch.setattr(volume, "load_volume", load_volume)
    return record


@pytest.fixture
def no_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error", FdrenderWarning)
        yield


# --- keys ----------------------------------------------------------------------------------------


def test_a_second_prepare_is_a_hit_mapped_read_only_and_equal_to_the_computed_spectrum(cache, loads, no_warnings):
    """A miss stores one entry of the expected size, a second prepare loads no volume, and both serve a read-only
    memory map equal byte for byte to the spectrum computed without a cache, with the same layout."""
    scene = make_scene()
    computed = prepare(scene).spectrum
    assert loads.count == 1
    first = prepare(scene, cache=cache)
    assert loads.count == 2 and spectra(cache.directory) == [f"{key(scene)}.spectrum"]
    assert cache.path(key(scene)).stat().st_size == ENTRY_SIZE
    loads.forbid()
    second = prepare(scene, cache=cache)
    assert spectra(cache.directory) == [f"{key(scene)}.spectrum"]
    for got in (first.spectrum, second.spectrum):  # a stored spectrum is used from its mapping too
        assert isinstance(got.data, np.memmap) and not got.data.flags.writeable
        assert got.data.dtype == computed.data.dtype == np.complex64
        assert got.data.shape == computed.data.shape == (16, 16, 9)
        assert got.data.tobytes() == computed.data.tobytes()
        assert (got.padded_shape, got.offset, got.shape) == ((16, 16, 16), (2, 2, 2), (12, 12, 12))
        assert (got.padded_shape, got.offset, got.shape) == (computed.padded_shape, computed.offset, computed.shape)
    with pytest.raises(ValueError, match="read-only"):
        second.spectrum.data[0, 0, 0] = 0


def _npy_voxel(tmp_path):
    path = tmp_path / "v.npy"
    data = np.random.default_rng(1).random((12, 12, 12), dtype=np.float32)
    np.save(path, data)

    def change():
        data[3, 4, 5] += 0.25
        np.save(path, data)  # same shape, same path, same size: only the bytes tell
        return {"path": str(path)}

    return {"path": str(path)}, change


def _raw(tmp_path, **changed):
    path = tmp_path / "v.raw"
    values = np.arange(-864, 864, dtype="<i2").reshape(12, 12, 12)  # negatives: int16 and uint16 differ
    path.write_bytes(values.tobytes())
    table = {"path": str(path), "shape": [12, 12, 12], "dtype": "int16", "byte_order": "little"}
    return table, lambda: {**table, **changed}


def _npz(tmp_path):
    path = tmp_path / "v.npz"
    rng = np.random.default_rng(2)
    np.savez(path, a=rng.random((12, 12, 12)), b=rng.random((12, 12, 12)))
    return {"path": str(path), "array": "a"}, lambda: {"path": str(path), "array": "b"}


def _changed(**changed):
    return lambda tmp_path: (PHANTOM, lambda: {**PHANTOM, **changed})


MISSES = {
    "npy voxel": _npy_voxel,
    "spacing": _changed(spacing=[1.0, 1.0, 2.0]),
    "boundary": _changed(boundary="mirror"),
    "pad_value": _changed(pad_value=-1.0),
    "raw byte_order": lambda tmp_path: _raw(tmp_path, byte_order="big"),
    "raw dtype": lambda tmp_path: _raw(tmp_path, dtype="uint16"),
    "npz member": _npz,
    "phantom shape": _changed(shape=[12, 12, 13]),
}


@pytest.mark.parametrize("case", MISSES)
def test_anything_the_spectrum_depends_on_is_in_the_key(case, tmp_path, cache, loads, no_warnings):
    """Changing any input the spectrum depends on (voxel bytes, boundary, pad value, raw dtype and byte order, npz
    member, shape), or the spacing, kept in the key to be safe, changes the key and is a miss whose entry equals a
    fresh computation: a stale hit would render the wrong volume."""
    before, change = MISSES[case](tmp_path)
    scene_a = make_scene(before)
    key_a = key(scene_a)  # before the change: a file's key is its bytes when read
    a = prepare(scene_a, cache=cache).spectrum
    scene_b = make_scene(change())
    assert key(scene_b) != key_a
    b = prepare(scene_b, cache=cache).spectrum
    assert loads.count == 2  # a miss: loaded again
    assert spectra(cache.directory) == sorted([f"{key_a}.spectrum", f"{key(scene_b)}.spectrum"])
    if case != "spacing":  # spacing scales the render, not the spectrum: in the key only to be safe
        assert not np.array_equal(a.data, b.data)  # a hit on the old entry would render the wrong volume
    assert b.data.tobytes() == prepare(scene_b).spectrum.data.tobytes()


def test_precision_is_in_the_key(cache, loads, no_warnings):
    """float32 and float64 scenes get separate keys and entries, of complex64 and complex128 data, so a hit never
    hands over a spectrum of the other precision."""
    single, double = make_scene(), make_scene(render={"precision": "float64"})
    assert key(single) != key(double)
    a = prepare(single, cache=cache).spectrum
    b = prepare(double, cache=cache).spectrum
    assert loads.count == 2 and len(spectra(cache.directory)) == 2
    assert (a.data.dtype, b.data.dtype) == (np.complex64, np.complex128)


def test_the_view_is_not_in_the_key_one_entry_serves_every_view(cache, loads, no_warnings):
    """Camera, mode, sampling, warp, background, transfer function, output and orbit leave the key unchanged: seven
    differing scenes render from one entry with one volume load."""
    scenes = [
        make_scene(),
        make_scene(camera={"azimuth": 120.0, "elevation": -40.0, "roll": 15.0, "zoom": 2.0, "size": [20, 10]}),
        make_scene(render={"mode": "mip"}),
        make_scene(render={"mode": "xray", "sampling_distance": 0.25, "warp": "linear"}),
        make_scene(render={"background": [1.0, 1.0, 1.0, 1.0], "warp_oversampling": 2.0}),
        make_scene(transfer_function={"points": [{"value": 0.5, "color": [1.0, 0.0, 0.0], "opacity": 0.8}]}),
        make_scene(output={"path": "elsewhere/x_{frame}.png"}, orbit={"frames": 3}),
    ]
    assert len({key(s) for s in scenes}) == 1
    for scene in scenes:
        prepared = prepare(scene, cache=cache)
        pipeline.render_frame(prepared, scene, scene.camera)
    assert loads.count == 1 and spectra(cache.directory) == [f"{key(scenes[0])}.spectrum"]


# --- frames from the cache -----------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["composite", "mip", "xray"])
def test_a_frame_from_a_hit_is_bitwise_the_frame_without_a_cache(mode, cache, loads):
    """For each mode, frames rendered from a freshly stored entry and from a later hit are byte-identical to the
    frame rendered without a cache."""
    scene = make_scene(render={"mode": mode}, camera={"azimuth": 37.0, "elevation": 25.0})
    expected = frame_bytes(prepare(scene), scene)
    stored = prepare(scene, cache=cache)  # a miss, rendered from the entry just written
    loads.forbid()
    hit = prepare(scene, cache=cache)
    assert isinstance(hit.spectrum.data, np.memmap)
    assert frame_bytes(stored, scene) == expected
    assert frame_bytes(hit, scene) == expected


# --- concurrent processes ------------------------------------------------------------------------

# Each child slows the FFT (so the others arrive while it holds the key's lock), logs that it computed,
# and waits for all the others before rendering, so the four really start at once.
CHILD = """
import os, pathlib, sys, time
from fdrender import cli
from fdrender.io import image
from fdrender.renderer import pipeline, spectrum
real = spectrum.compute_spectrum
def slow(*args, **kwargs):
    with open(os.environ["TEST_COMPUTED"], "a") as log:
        log.write(f"{os.getpid()}\\n")
    time.sleep(0.3)
    return real(*args, **kwargs)
spectrum.compute_spectrum = slow
barrier = pathlib.Path(os.environ["TEST_BARRIER"])
(barrier / str(os.getpid())).touch()
deadline = time.monotonic() + 30
while len(list(barrier.iterdir())) < int(os.environ["TEST_PROCESSES"]) and time.monotonic() < deadline:
    time.sleep(0.005)
cli.main()
"""


def test_four_processes_rendering_at_once_compute_and_store_one_entry(tmp_path):
    """Four CLI processes started together on one scene compute the spectrum once (the others wait on the key's lock,
    then hit), leave one entry and no temporary file, write identical frames, and the entry equals an in-process
    computation."""
    (tmp_path / "scene.toml").write_text(scene_text(PHANTOM_VOLUME))
    (tmp_path / "barrier").mkdir()
    cache_dir = tmp_path / "shared-cache"
    env = {**os.environ, "TEST_BARRIER": str(tmp_path / "barrier"), "TEST_COMPUTED": str(tmp_path / "computed"),
           "TEST_PROCESSES": "4", "PYTHONPATH": str(REPO)}
    children = [
        subprocess.Popen([sys.executable, "-c", CHILD, "scene.toml", "-o", f"out/frame{n}.exr",
                          "--cache-dir", str(cache_dir)],
                         cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for n in range(4)
    ]
    results = [(child.communicate(timeout=60)[1], child.returncode) for child in children]
    for stderr, rc in results:
        assert rc == 0, stderr
        assert "warning" not in stderr
    computed = (tmp_path / "computed").read_text().split()
    assert len(computed) == 1  # the others waited on the lock and then hit the entry
    scene = make_scene()
    assert spectra(cache_dir) == [f"{key(scene)}.spectrum"]
    assert list(cache_dir.glob(".*.tmp")) == [] and list(cache_dir.glob("*.tmp")) == []
    outputs = [(tmp_path / "out" / f"frame{n}.exr").read_bytes() for n in range(4)]
    assert all(o == outputs[0] for o in outputs)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FdrenderWarning)
        entry = SpectrumCache(cache_dir).load(key(scene))
    assert entry is not None and entry.data.tobytes() == prepare(scene).spectrum.data.tobytes()
    pixels, _, _ = image.read_image(tmp_path / "out" / "frame0.exr")
    assert np.array_equal(pixels[..., :4], pipeline.render_frame(prepare(scene), scene, scene.camera).rgba)


# --- corrupted entries ---------------------------------------------------------------------------


def _header_span(raw: bytes) -> tuple[int, int]:
    length = int.from_bytes(raw[8:16], "little")
    return 16, 16 + length


def _truncate(raw: bytes) -> tuple[bytes, str]:
    return raw[: len(raw) // 2], f"truncated or overlong ({len(raw) // 2} bytes; expected {len(raw)})"


MISMATCH = "checksum mismatch (corrupted data or header)"


def _flip(raw: bytes, at: int) -> bytes:
    return raw[:at] + bytes([raw[at] ^ 0x01]) + raw[at + 1:]


def _flip_data(raw: bytes) -> tuple[bytes, str]:
    return _flip(raw, 4096 + 1000), "checksum mismatch"


def _flip_in_header(needle: bytes, message: str):
    def corrupt(raw: bytes) -> tuple[bytes, str]:
        start, stop = _header_span(raw)
        at = raw.index(needle, start, stop) + len(needle) - 1  # the needle's last byte
        return _flip(raw, at), message

    return corrupt


CORRUPTIONS = {
    "truncated to half": _truncate,
    "truncated in the header": lambda raw: (raw[:40], "unreadable header (header cut short)"),
    "data byte flipped": _flip_data,
    # '{' -> 'z': no longer JSON
    "header brace flipped": lambda raw: (_flip(raw, 16), "unreadable header (header is not JSON"),
    # the offset 2 -> 3: still valid JSON, but the voxels would sit one sample off
    "header offset flipped": _flip_in_header(b'"offset": [2', MISMATCH),
    # padded_shape 16 -> 17: valid JSON, the data's size unchanged
    "header padded_shape flipped": _flip_in_header(b'"padded_shape": [16', MISMATCH),
    # "zero" -> "{ero": what `cache info` shows would be wrong
    "header material flipped": _flip_in_header(b'"boundary": "z', MISMATCH),
    "garbage": lambda raw: (bytes(range(256)) * 9, "unreadable header (not an fdrender spectrum)"),
    "empty": lambda raw: (b"", "unreadable header (not an fdrender spectrum)"),
}


@pytest.mark.parametrize("case", CORRUPTIONS)
def test_a_corrupted_entry_warns_is_recomputed_and_replaced(case, cache, loads):
    """Each corruption (truncation, a flipped data or header byte, garbage, an empty file) gives exactly one warning
    naming the entry and the defect, a recomputed frame equal to the clean one, and a whole replacement that later
    hits silently."""
    scene = make_scene()
    clean = frame_bytes(prepare(scene), scene)
    prepare(scene, cache=cache)
    path = cache.path(key(scene))
    corrupted, why = CORRUPTIONS[case](path.read_bytes())
    path.write_bytes(corrupted)
    with pytest.warns(FdrenderWarning) as record:
        prepared = prepare(scene, cache=cache)
    messages = [str(w.message) for w in record if issubclass(w.category, FdrenderWarning)]
    assert len(messages) == 1, messages
    assert messages[0].startswith(f"{path}: {why}")
    assert messages[0].endswith("; recomputing the spectrum")
    assert loads.count == 3  # recomputed
    assert frame_bytes(prepared, scene) == clean
    assert spectra(cache.directory) == [path.name] and path.stat().st_size == ENTRY_SIZE
    loads.forbid()
    with warnings.catch_warnings():
        warnings.simplefilter("error", FdrenderWarning)
        again = prepare(scene, cache=cache)  # the replacement is whole: a hit, silently
    assert frame_bytes(again, scene) == clean


# --- caches that cannot be written ---------------------------------------------------------------

# The tests run as root, which writes through any permission bits: a chmod'ed read-only folder would
# still be written. A regular file where the folder should be fails for root too.


@pytest.fixture
def scene_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "scene.toml").write_text(scene_text(PHANTOM_VOLUME))
    return "scene.toml"


@pytest.mark.parametrize("how", ["--cache-dir", "FDRENDER_CACHE_DIR"])
def test_a_cache_folder_that_is_a_file_warns_and_renders_without_it(how, scene_file, tmp_path, monkeypatch):
    """A cache location that is a regular file, given by option or environment, gives one 'rendering without it'
    warning; the frame is still written and the file is left untouched."""
    blocker = tmp_path / "not-a-folder"
    blocker.write_bytes(b"x")
    if how == "FDRENDER_CACHE_DIR":
        monkeypatch.setenv("FDRENDER_CACHE_DIR", str(blocker))
        result = run(scene_file)
    else:
        result = run(scene_file, "--cache-dir", str(blocker))
    assert result.exit_code == 0, result.stderr
    warned = [line for line in result.stderr.splitlines() if line.startswith("fdrender: warning:")]
    assert warned == [
        f"fdrender: warning: cannot write the spectrum cache in {blocker} (not a directory); rendering without it"]
    assert (tmp_path / "out" / "frame.exr").is_file()
    assert blocker.read_bytes() == b"x"


def test_a_cache_folder_that_is_a_file_is_silent_with_quiet(scene_file, tmp_path):
    """With -q the same unusable cache location prints nothing on stderr and the frame is still written."""
    blocker = tmp_path / "not-a-folder"
    blocker.write_bytes(b"x")
    result = run(scene_file, "-q", "--cache-dir", str(blocker))
    assert result.exit_code == 0 and result.stderr == ""
    assert (tmp_path / "out" / "frame.exr").is_file()


@pytest.mark.parametrize("quiet", [False, True])
def test_the_cli_reports_a_corrupted_entry_unless_quiet(quiet, scene_file, tmp_path):
    """Through the CLI an emptied entry is reported with its path and the reason (nothing with -q), and is rewritten
    to its full size."""
    assert run(scene_file, "--cache-dir", "c").exit_code == 0
    path = Path("c") / f"{key(make_scene())}.spectrum"
    path.write_bytes(b"")
    result = run(scene_file, "--cache-dir", "c", *(["-q"] if quiet else []))
    assert result.exit_code == 0, result.stderr
    if quiet:
        assert result.stderr == ""
    else:
        assert result.stderr.splitlines()[0] == (
            f"fdrender: warning: {path}: unreadable header (not an fdrender spectrum); recomputing the spectrum")
    assert path.stat().st_size == ENTRY_SIZE


class _FillingDisk:
    """cache.py's `os`, except that its files hold `room` bytes and then fail with ENOSPC."""

    def __init__(self, room: int):
        self.room, self.attempts = room, 0

    def __getattr__(self, name):
        return getattr(os, name)

    def fdopen(self, fd, mode="r"):
        disk, real = self, os.fdopen(fd, mode)

        class Full:
            def __enter__(self):
                return self

            def __exit__(self, *exc):
                real.close()

            def write(self, data):
                disk.attempts += 1
                if len(data) > disk.room:
                    raise OSError(errno.ENOSPC, "No space left on device")
                disk.room -= len(data)
                return real.write(data)

            def __getattr__(self, name):
                return getattr(real, name)

        return Full()


def test_a_full_disk_warns_leaves_no_temporary_file_and_renders(cache, loads, monkeypatch):
    """A disk that fills up after the header page gives one warning, leaves only the lock file (no entry, no .tmp),
    and the in-memory spectrum renders the same frame as an uncached prepare."""
    disk = _FillingDisk(room=4096)  # the header page fits, the data does not
    monkeypatch.setattr(cache_module, "os", disk)
    scene = make_scene()
    with pytest.warns(FdrenderWarning) as record:
        prepared = prepare(scene, cache=cache)
    assert [str(w.message) for w in record] == [
        f"cannot write the spectrum cache in {cache.directory} (No space left on device); rendering without it"]
    assert disk.attempts == 2
    assert sorted(p.name for p in cache.directory.iterdir()) == [f".{key(scene)}.lock"]  # no entry, no .tmp
    assert not isinstance(prepared.spectrum.data, np.memmap)
    monkeypatch.undo()
    assert frame_bytes(prepared, scene) == frame_bytes(prepare(scene), scene)


def test_a_full_disk_through_the_cli_warns_and_writes_the_frame(scene_file, tmp_path, monkeypatch):
    """Through the CLI a disk with no room prints the 'No space left on device' warning, writes the frame and leaves
    nothing but lock files in the cache folder."""
    monkeypatch.setattr(cache_module, "os", _FillingDisk(room=0))
    result = run(scene_file, "--cache-dir", "c")
    assert result.exit_code == 0, result.stderr
    assert ("fdrender: warning: cannot write the spectrum cache in c (No space left on device); "
            "rendering without it") in result.stderr.splitlines()
    assert (tmp_path / "out" / "frame.exr").is_file()
    assert [p.name for p in (tmp_path / "c").iterdir() if not p.name.endswith(".lock")] == []


# --- where the cache is --------------------------------------------------------------------------


def test_no_cache_writes_nothing(scene_file, tmp_path):
    """--no-cache writes nothing to the environment's cache nor to a --cache-dir given beside it, and the frame is
    still rendered."""
    result = run(scene_file, "--no-cache")
    assert result.exit_code == 0, result.stderr
    assert list(Path(os.environ["FDRENDER_CACHE_DIR"]).iterdir()) == []
    result = run(scene_file, "--no-cache", "--cache-dir", "c")
    assert result.exit_code == 0 and not (tmp_path / "c").exists()
    assert (tmp_path / "out" / "frame.exr").is_file()


def test_the_environment_names_the_cache_and_cache_dir_wins_over_it(scene_file, tmp_path):
    """Without options the entry goes to FDRENDER_CACHE_DIR; --cache-dir puts it in the named folder instead;
    resolve_directory follows the same rule."""
    from_env = Path(os.environ["FDRENDER_CACHE_DIR"])
    name = f"{key(make_scene(PHANTOM))}.spectrum"
    assert run(scene_file).exit_code == 0
    assert spectra(from_env) == [name]
    assert run(scene_file, "--cache-dir", "c").exit_code == 0
    assert spectra(tmp_path / "c") == [name]
    assert spectra(from_env) == [name]
    assert cache_module.resolve_directory(None) == from_env
    assert cache_module.resolve_directory(Path("c")) == Path("c")


# --- cache info / cache clear --------------------------------------------------------------------


def _fill(directory: Path, *scenes) -> list[Path]:
    cache = SpectrumCache(directory)
    for scene in scenes:
        prepare(scene, cache=cache)
    return [cache.path(key(s)) for s in scenes]


def _age(path: Path, seconds: float) -> None:
    then = time.time() - seconds
    os.utime(path, (then, then))


def test_cache_info_lists_entries_their_volumes_and_the_total(tmp_path):
    """`cache info` prints the folder's entry count and total size, then one line per entry, least recently used
    first, with its size and the volume it was made from (phantom or file, boundary, precision), checked against
    sizes computed from the layouts."""
    npy = tmp_path / "v.npy"
    np.save(npy, np.ones((12, 12, 12), np.float32))
    phantom, from_file = _fill(tmp_path / "c", make_scene(), make_scene({"path": str(npy), "boundary": "mirror"}))
    _age(phantom, 100)  # listed first: oldest use first
    result = run("cache", "info", "--cache-dir", str(tmp_path / "c"))
    assert result.exit_code == 0, result.stderr
    mirror_size = 4096 + 22 * 22 * 12 * 8
    assert from_file.stat().st_size == mirror_size
    lines = result.stdout.splitlines()
    assert lines[0] == f"{tmp_path / 'c'}: 2 entries, {(ENTRY_SIZE + mirror_size) / 1024:.1f} KiB"
    assert len(lines) == 3
    assert lines[1].startswith(f"  {phantom.name}    22.0 KiB  used ")
    assert lines[1].endswith("  phantom marschner-lobb (12x12x12, zero, float32)")
    assert lines[2].startswith(f"  {from_file.name}    49.4 KiB  used ")
    assert lines[2].endswith(f"  {npy} (mirror, float32)")


def test_cache_info_shows_an_unreadable_entry_and_an_empty_cache(tmp_path):
    """`cache info` reports an empty folder as '0 entries, 0 B' and lists a file that is no spectrum as an unreadable
    header instead of failing."""
    (tmp_path / "c").mkdir()
    result = run("cache", "info", "--cache-dir", str(tmp_path / "c"))
    assert result.exit_code == 0 and result.stdout == f"{tmp_path / 'c'}: 0 entries, 0 B\n"
    (tmp_path / "c" / "junk.spectrum").write_bytes(b"not a spectrum")
    result = run("cache", "info", "--cache-dir", str(tmp_path / "c"))
    assert result.exit_code == 0
    assert result.stdout.splitlines()[0] == f"{tmp_path / 'c'}: 1 entries, 14 B"
    assert result.stdout.splitlines()[1].endswith("  unreadable header")


def test_cache_clear_removes_every_entry(tmp_path):
    """`cache clear` removes every entry and reports their count and summed size."""
    paths = _fill(tmp_path / "c", make_scene(), make_scene(render={"precision": "float64"}))
    total = sum(p.stat().st_size for p in paths)
    result = run("cache", "clear", "--cache-dir", str(tmp_path / "c"))
    assert result.exit_code == 0, result.stderr
    assert result.stdout == f"removed 2 entries, {total / 1024:.1f} KiB from {tmp_path / 'c'}\n"
    assert spectra(tmp_path / "c") == []


def test_cache_clear_older_than_keeps_recent_entries(tmp_path):
    """`cache clear --older-than 1h` removes the entry last used two hours ago and keeps the one used thirty minutes
    ago."""
    old, recent = _fill(tmp_path / "c", make_scene(), make_scene(volume={**PHANTOM, "boundary": "periodic"}))
    _age(old, 2 * 3600)
    _age(recent, 30 * 60)
    result = run("cache", "clear", "--older-than", "1h", "--cache-dir", str(tmp_path / "c"))
    assert result.exit_code == 0, result.stderr
    assert result.stdout == f"removed 1 entries, 22.0 KiB from {tmp_path / 'c'}\n"
    assert spectra(tmp_path / "c") == [recent.name]


def test_cache_clear_max_size_removes_the_least_recently_used_first(tmp_path, loads):
    """`cache clear --max-size` removes least recently used entries until the rest fit, counting a hit as a use; a
    limit one byte smaller removes the next one too."""
    scenes = [make_scene({**PHANTOM, "shape": [12, 12, n]}) for n in (12, 13, 14)]
    paths = _fill(tmp_path / "c", *scenes)
    for path, age in zip(paths, (300, 200, 100), strict=True):
        _age(path, age)
    loads.forbid()
    prepare(scenes[0], cache=SpectrumCache(tmp_path / "c"))  # a hit is a use: now the most recent
    sizes = [p.stat().st_size for p in paths]
    limit = sizes[0] + sizes[2]  # room for two: the least recently used of the three must go
    result = run("cache", "clear", "--max-size", str(limit), "--cache-dir", str(tmp_path / "c"))
    assert result.exit_code == 0, result.stderr
    assert result.stdout == f"removed 1 entries, {sizes[1] / 1024:.1f} KiB from {tmp_path / 'c'}\n"
    assert spectra(tmp_path / "c") == sorted([paths[0].name, paths[2].name])
    result = run("cache", "clear", "--max-size", str(limit - 1), "--cache-dir", str(tmp_path / "c"))
    assert result.exit_code == 0 and spectra(tmp_path / "c") == [paths[0].name]


@pytest.mark.parametrize(("option", "value", "message"), [
    ("--older-than", "soon", "'soon' is not an age (e.g. 30s, 12h, 7d, 2w)"),
    ("--older-than", "-1h", "'-1h' is not an age"),
    ("--older-than", "nan", "'nan' is not an age"),
    ("--max-size", "big", "'big' is not a size (e.g. 4GiB, 512MiB, 2GB)"),
    ("--max-size", "0", "'0' is not a positive size"),
])
def test_cache_clear_refuses_a_bad_age_or_size(option, value, message, tmp_path):
    """Ages and sizes that are not valid (words, negative, nan, zero) are usage errors (exit 2) naming the option and
    the expected form, and nothing is removed."""
    paths = _fill(tmp_path / "c", make_scene())
    result = run("cache", "clear", option, value, "--cache-dir", str(tmp_path / "c"))
    assert result.exit_code == 2
    assert f"Invalid value for '{option}'" in result.stderr and message in result.stderr
    assert spectra(tmp_path / "c") == [paths[0].name]  # nothing removed


def test_header_records_what_the_entry_was_made_from(cache):
    """The entry's JSON header keeps the key material (it hashes back to the entry's key) and the data layout, which
    `cache info` and corruption checks rely on."""
    scene = make_scene()
    prepare(scene, cache=cache)
    raw = cache.path(key(scene)).read_bytes()
    start, stop = _header_span(raw)
    header = json.loads(raw[start:stop])
    assert cache_module.key_of(header["material"]) == key(scene)
    assert header["layout"] == {"dtype": "<c8", "data_shape": [16, 16, 9], "padded_shape": [16, 16, 16],
                                "offset": [2, 2, 2], "shape": [12, 12, 12]}
