"""The spectrum cache's trust rule (docs/cache.md): folders others can write are refused, entries are the user's
(0600, 0640 shared), only regular files are opened and never through a link, entries are checked against their
key material and their layout, lock waits end, and an entry someone else could truncate is read, not mapped."""

from __future__ import annotations

import contextlib
import fcntl
import os
import subprocess
import sys
import textwrap
import threading
import warnings
from pathlib import Path

import numpy as np
import pytest
from cli_support import PHANTOM_VOLUME, run, scene_text

from fdrender.errors import CacheError, FdrenderWarning
from fdrender.io import cache as cache_module
from fdrender.io.cache import SpectrumCache
from fdrender.renderer import pipeline
from fdrender.renderer.spectrum import Spectrum
from fdrender.run.load import parse_scene
from fdrender.run.prepare import prepare

OTHER_UID = 65534  # nobody: the second user of these tests (chown needs root, as the suite runs)
as_root = pytest.mark.skipif(os.geteuid() != 0, reason="giving a file to another user needs root")


def make_scene(shape=12, boundary="zero"):
    return parse_scene({"volume": {"phantom": "marschner-lobb", "shape": [shape] * 3, "boundary": boundary},
                        "camera": {"size": [16, 16]},
                        "transfer_function": {"points": [{"value": 0.0, "opacity": 0.0}, {"value": 1.0, "opacity": 0.5}]}})


def key_and_material(scene):
    material = cache_module.key_material(scene)
    return cache_module.key_of(material), material


def frame_bytes(prepared, scene) -> bytes:
    return pipeline.render_frame(prepared, scene, scene.camera).rgba.tobytes()


def messages(record) -> list[str]:
    return [str(w.message) for w in record if issubclass(w.category, FdrenderWarning)]


def finishes(call, seconds: float = 20.0):
    """call()'s result, failing the test if it has not returned after `seconds` (a FIFO or a lock hangs for ever)."""
    result, error = [], []

    def target():
        try:
            with warnings.catch_warnings(record=True) as record:
                warnings.simplefilter("always")
                result.append(call())
                result.append(messages(record))
        except BaseException as err:  # noqa: BLE001 - re-raised in the test's thread
            error.append(err)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), f"still waiting after {seconds} s"
    if error:
        raise error[0]
    return result[0], result[1]


@pytest.fixture
def folder(tmp_path):
    path = tmp_path / "cache"
    path.mkdir(mode=0o700)
    return path


# --- the folder ----------------------------------------------------------------------------------


def test_a_cache_folder_other_users_can_write_is_refused(folder, tmp_path, monkeypatch):
    """A 0777 folder (what a shared cache used to be) is refused before a spectrum is read or written, naming the
    folder, its mode and the fixes; through the CLI that is one error line and exit 1, and nothing is cached."""
    folder.chmod(0o777)
    with pytest.raises(CacheError) as info:
        prepare(make_scene(), cache=SpectrumCache(folder))
    assert str(info.value) == (
        f"{folder}: the spectrum cache folder is writable by other users (got mode 0777; expected no group or other "
        f"write permission): they could replace its spectra; chmod go-w {folder}, use a cache folder of your own "
        "(--cache-dir), or set FDRENDER_CACHE_SHARED=1 if everyone who can write it is trusted")
    monkeypatch.chdir(tmp_path)
    Path("scene.toml").write_text(scene_text(PHANTOM_VOLUME))
    result = run("scene.toml", "--cache-dir", str(folder))
    assert result.exit_code == 1 and result.stderr.startswith(f"fdrender: error: {folder}: the spectrum cache folder")
    assert list(folder.iterdir()) == []


def test_a_shared_cache_trusts_its_group_but_not_every_user(folder):
    """Shared mode (the option, or FDRENDER_CACHE_SHARED=1) takes a group-writable folder and makes its entries 0640;
    a folder every user can write is refused even then."""
    folder.chmod(0o770)
    scene = make_scene()
    with pytest.raises(CacheError, match="writable by other users"):
        prepare(scene, cache=SpectrumCache(folder))
    prepare(scene, cache=SpectrumCache(folder, shared=True))
    key, _ = key_and_material(scene)
    assert (SpectrumCache(folder).path(key).stat().st_mode & 0o777) == 0o640
    folder.chmod(0o777)
    with pytest.raises(CacheError) as info:
        prepare(scene, cache=SpectrumCache(folder, shared=True))
    assert str(info.value).startswith(f"{folder}: the shared spectrum cache folder is writable by every user (got "
                                      "mode 0777;")


@as_root
def test_a_folder_of_another_user_is_refused_unless_shared(folder, monkeypatch):
    """A 0755 folder owned by another user could hold anyone's spectra: refused by a private cache, taken by a
    shared one ($FDRENDER_CACHE_SHARED=1)."""
    folder.chmod(0o755)
    os.chown(folder, OTHER_UID, -1)
    with pytest.raises(CacheError, match=rf"belongs to another user \(got uid {OTHER_UID}; expected your own"):
        SpectrumCache(folder).check_trusted()
    monkeypatch.setenv("FDRENDER_CACHE_SHARED", "1")
    SpectrumCache(folder).check_trusted()


def test_entries_wisdom_and_locks_are_the_users_alone_whatever_the_umask(folder):
    """With umask 0 entries used to be created 0666 (anyone could truncate or rewrite them); now the entry, the FFTW
    wisdom and the lock file are 0600, and a missing folder is made 0700."""
    old = os.umask(0)
    try:
        cache = SpectrumCache(folder / "new")
        scene = make_scene()
        prepare(scene, cache=cache)
        cache.keep_wisdom()
    finally:
        os.umask(old)
    key, _ = key_and_material(scene)
    modes = {p.name: p.stat().st_mode & 0o777 for p in cache.directory.iterdir() if not p.name.endswith(".tmp")}
    assert modes == {f"{key}.spectrum": 0o600, f".{key}.lock": 0o600, cache.wisdom_path.name: 0o600}
    assert cache.directory.stat().st_mode & 0o777 == 0o700


# --- entries -------------------------------------------------------------------------------------


def test_an_entry_of_another_volume_under_this_key_is_refused_and_recomputed(folder):
    """Another volume's spectrum stored under this scene's key, with a valid digest (the wrong-spectrum attack):
    its recorded key material is not this key's, so it is removed with a warning and this volume's frame renders."""
    scene, other = make_scene(), make_scene(boundary="periodic")
    cache = SpectrumCache(folder)
    key, _ = key_and_material(scene)
    _, other_material = key_and_material(other)
    assert cache.store(key, prepare(other).spectrum, other_material)
    with pytest.warns(FdrenderWarning) as record:
        prepared = prepare(scene, cache=cache)
    assert messages(record) == [f"{cache.path(key)}: made from another volume or settings (its key material is not "
                                "this key's); recomputing the spectrum"]
    assert frame_bytes(prepared, scene) == frame_bytes(prepare(scene), scene)


@pytest.mark.parametrize(("layout", "why"), [
    ({"offset": (9, 9, 9)}, "offset [9, 9, 9] + shape [12, 12, 12] outside padded_shape [16, 16, 16]"),
    ({"offset": (2, 2)}, "offset [2, 2], expected three integers"),
    ({"padded_shape": (16, 16, 20)}, "data_shape [16, 16, 9] is not the half spectrum of padded_shape [16, 16, 20]"),
])
def test_an_entry_with_an_inconsistent_layout_is_removed_with_a_warning(folder, layout, why):
    """An entry whose digest is valid but whose layout would crash or misplace the render (planted, or written by a
    bug) used to crash every later render with a traceback and stay; now it is removed with one warning naming the
    inconsistency, and the spectrum is recomputed."""
    scene = make_scene()
    cache = SpectrumCache(folder)
    key, material = key_and_material(scene)
    good = prepare(scene).spectrum
    fields = {"padded_shape": good.padded_shape, "offset": good.offset, "shape": good.shape, **layout}
    assert cache.store(key, Spectrum(data=good.data, **fields), material)
    with pytest.warns(FdrenderWarning) as record:
        prepared = prepare(scene, cache=cache)
    assert messages(record) == [f"{cache.path(key)}: inconsistent layout ({why}); recomputing the spectrum"]
    assert frame_bytes(prepared, scene) == frame_bytes(prepare(scene), scene)
    assert cache.load(key, material) is not None  # replaced by a good one


def test_a_fifo_in_place_of_an_entry_or_the_wisdom_does_not_hang(folder):
    """A FIFO where the entry and the FFTW wisdom should be used to block renders and `cache info` for ever; now
    each is refused as not a regular file (and removed), and the render goes on."""
    scene = make_scene()
    cache = SpectrumCache(folder)
    key, _ = key_and_material(scene)
    os.mkfifo(cache.path(key), 0o600)
    os.mkfifo(cache.wisdom_path, 0o600)
    entries, said = finishes(cache.entries)
    assert [e.material for e in entries] == [None] and said == []
    _, said = finishes(cache.restore_wisdom)
    assert said == [f"{cache.wisdom_path}: not a regular file (got mode prw-------; expected a regular file); "
                    "recomputing the plans"]
    prepared, said = finishes(lambda: prepare(scene, cache=cache))
    assert said == [f"{cache.path(key)}: not a regular file (got mode prw-------; expected a regular file); "
                    "recomputing the spectrum"]
    assert isinstance(prepared.spectrum.data, np.memmap) and cache.path(key).is_file()


def test_wisdom_through_a_link_or_too_large_is_refused(folder):
    """The wisdom file as a symbolic link to /dev/zero (memory ran out reading it) is refused as a link; a regular
    wisdom file of 17 MiB (a sparse file) as too large: neither is read."""
    cache = SpectrumCache(folder)
    cache.wisdom_path.symlink_to("/dev/zero")
    _, said = finishes(cache.restore_wisdom)
    assert said == [f"{cache.wisdom_path}: a symbolic link (expected a regular file); recomputing the plans"]
    with open(cache.wisdom_path, "wb") as f:
        f.truncate(17 * 2**20)
    _, said = finishes(cache.restore_wisdom)
    assert said == [f"{cache.wisdom_path}: too large for FFTW wisdom (got {17 * 2**20} bytes; expected at most "
                    f"{16 * 2**20}); recomputing the plans"]


def test_a_lock_file_that_is_a_link_is_not_followed(folder, tmp_path):
    """A lock file planted as a symbolic link to another file used to make the render create that file; now the
    link is not followed (the target is never created) and the spectrum is computed without the lock."""
    scene = make_scene()
    cache = SpectrumCache(folder)
    key, _ = key_and_material(scene)
    victim = tmp_path / "victim"
    (folder / f".{key}.lock").symlink_to(victim)
    with pytest.warns(FdrenderWarning) as record:
        prepare(scene, cache=cache)
    assert messages(record) == [f"{folder / f'.{key}.lock'}: cannot be used as a lock (a symbolic link); computing "
                                "without the lock"]
    assert not victim.exists()


def test_a_held_lock_is_waited_on_for_the_timeout_then_given_up_naming_its_holder(folder):
    """Another process holding the key's lock used to make the render wait for ever without a word; now it waits
    lock_timeout seconds, warns naming the holder the lock file records, and computes the spectrum itself."""
    scene = make_scene()
    cache = SpectrumCache(folder, lock_timeout=0.3)
    key, _ = key_and_material(scene)
    with cache.lock(key):  # this process holds it now, as the other would
        lock = folder / f".{key}.lock"
        holder = lock.read_text()
        assert holder.startswith(f"pid {os.getpid()} on ")
        with open(lock, "rb") as other:  # another open file description: flock conflicts with ours
            with pytest.raises(BlockingIOError):
                fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
        prepared, said = finishes(lambda: prepare(scene, cache=cache))
    assert said == [f"{lock}: held by {holder} for more than 0.3 s; computing the spectrum without waiting for it"]
    assert frame_bytes(prepared, scene) == frame_bytes(prepare(scene), scene)


# A legacy world-writable entry truncated after it was loaded, while the render still reads it: a mapped file
# past its end is SIGBUS; a copy is unaffected.
TRUNCATED = textwrap.dedent("""
    import os, sys
    import numpy as np
    from fdrender.io import cache as cache_module
    from fdrender.io.cache import SpectrumCache
    from fdrender.run.load import parse_scene
    from fdrender.run.prepare import prepare
    scene = parse_scene({"volume": {"phantom": "marschner-lobb", "shape": [12, 12, 12]}, "camera": {"size": [16, 16]},
                         "transfer_function": {"points": [{"value": 0.0, "opacity": 0.5}]}})
    cache = SpectrumCache(sys.argv[1])
    material = cache_module.key_material(scene)
    key = cache_module.key_of(material)
    expected = complex(prepare(scene, cache=cache).spectrum.data.sum())
    os.chmod(cache.path(key), 0o666)
    spectrum = cache.load(key, material)
    os.truncate(cache.path(key), 4096)
    print(type(spectrum.data).__name__, complex(spectrum.data.sum()) == expected)
""")


def test_an_entry_others_could_truncate_is_read_not_mapped(folder):
    """An entry other users can write (0666, as entries used to be made) is read into memory, so truncating it under
    a render changes nothing (a mapping would die of SIGBUS); the user's own 0600 entry is still mapped."""
    done = subprocess.run([sys.executable, "-c", TRUNCATED, str(folder)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, f"exit {done.returncode}: {done.stderr[-500:]}"
    assert done.stdout == "ndarray True\n"
    scene = make_scene()
    cache = SpectrumCache(folder)
    key, material = key_and_material(scene)
    with contextlib.suppress(FileNotFoundError):
        cache.path(key).unlink()
    prepare(scene, cache=cache)
    assert isinstance(cache.load(key, material).data, np.memmap)


@as_root
def test_a_shared_cache_reads_another_members_entry_into_memory(folder):
    """In a shared cache an entry owned by another member is used (its group is trusted) but copied, not mapped:
    its owner could truncate it under the render. A private cache refuses such an entry as another user's."""
    scene = make_scene()
    key, material = key_and_material(scene)
    SpectrumCache(folder, shared=True).store(key, prepare(scene).spectrum, material)
    path = SpectrumCache(folder).path(key)
    os.chown(path, OTHER_UID, -1)
    spectrum = SpectrumCache(folder, shared=True).load(key, material)
    assert spectrum is not None and not isinstance(spectrum.data, np.memmap)
    with pytest.warns(FdrenderWarning) as record:
        assert SpectrumCache(folder).load(key, material) is None
    assert messages(record) == [f"{path}: owned by another user (got uid {OTHER_UID}; expected {os.geteuid()}); "
                                "recomputing the spectrum"]


def test_an_entry_read_into_memory_is_bounded_by_the_memory_available(folder, monkeypatch):
    """An entry that is read rather than mapped (another user could write it) and is larger than the memory
    available is refused with a warning before it is read, not allocated until memory runs out."""
    scene = make_scene()
    key, material = key_and_material(scene)
    cache = SpectrumCache(folder)
    prepare(scene, cache=cache)
    cache.path(key).chmod(0o666)
    monkeypatch.setattr(cache_module, "available_memory", lambda: 1000)
    with pytest.warns(FdrenderWarning) as record:
        assert cache.load(key, material) is None
    size = 4096 + 16 * 16 * 9 * 8
    assert messages(record) == [f"{cache.path(key)}: too large to read into memory ({size} bytes; another user's "
                                "entry is read, not mapped); recomputing the spectrum"]
