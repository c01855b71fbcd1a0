"""fdrender.io.provenance: what the scene hash covers and what it leaves out."""

import shutil

import numpy as np
from cli_support import scene_text

from fdrender.io import provenance
from fdrender.run.load import load_scene


def hash_of(path, *overrides, frame=0):
    scene = load_scene(path, overrides)
    return provenance.scene_hash(scene, scene.frame_camera(frame))


def npy_scene(folder, data):
    folder.mkdir(parents=True, exist_ok=True)
    np.save(folder / "v.npy", data)
    (folder / "scene.toml").write_text(scene_text('path = "v.npy"'))
    return folder / "scene.toml"


def test_hash_is_of_the_scene_as_rendered(tmp_path):
    """The scene hash is a stable 64-digit SHA-256 that ignores defaults spelled out and the output path, but changes
    with any rendered key, down to a float's last bit."""
    path = npy_scene(tmp_path / "a", np.arange(64, dtype=np.float32).reshape(4, 4, 4))
    base = hash_of(path)
    assert len(base) == 64 and base == hash_of(path)
    # defaults spelled out, and what the picture does not depend on, hash alike
    assert hash_of(path, "render.sampling_distance=0.5", "camera.azimuth=30.0", 'render.warp="bspline5"') == base
    assert hash_of(path, 'output.path="elsewhere/x.exr"') == base
    # every rendered key counts, down to the last bit of a float
    assert hash_of(path, "camera.azimuth=30.000000000000004") != base
    changed = {hash_of(path, item) for item in ("camera.zoom=2", 'render.mode="mip"', "render.shading=true",
                                                "lighting.ambient=0.3", "output.bit_depth=16", 'volume.boundary="mirror"')}
    assert len(changed) == 6 and base not in changed


def test_orbit_frame_hashes_as_its_camera(tmp_path):
    """An orbit frame hashes as the single-frame scene with that frame's camera (frame 1 of 4 from azimuth 30 is
    azimuth 120), so --skip-existing can match frames either way."""
    path = npy_scene(tmp_path, np.zeros((4, 4, 4), np.float32))
    assert hash_of(path, "orbit.frames=4", 'output.path="o{frame}.exr"', frame=1) == hash_of(path, "camera.azimuth=120")


def test_volume_counts_by_content_and_relative_path(tmp_path):
    """A volume file counts in the hash by its bytes and its path relative to the scene: a copy of the folder
    elsewhere hashes alike, other bytes under the same name do not."""
    data = np.arange(64, dtype=np.float32).reshape(4, 4, 4)
    here = npy_scene(tmp_path / "a", data)
    base = hash_of(here)
    shutil.copytree(tmp_path / "a", tmp_path / "elsewhere" / "b")  # another checkout: same hash
    assert hash_of(tmp_path / "elsewhere" / "b" / "scene.toml") == base
    np.save(tmp_path / "a" / "v.npy", data + 1)  # same name, other bytes
    assert hash_of(here) != base
    canonical = provenance.canonical_scene(load_scene(here), load_scene(here).camera)
    assert canonical["volume"]["source"]["file"] == "v.npy" and len(canonical["volume"]["source"]["sha256"]) == 64
