"""docs/ci.md works as written, on the files in examples/ci.

Its scene and test blocks are those files as they are, its `fdrender check` passes, and its pytest run
passes, fails on a missing baseline and regenerates only on --fdrender-regenerate."""

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_support import run

from fdrender.io import image

REPO = Path(__file__).parent.parent
EXAMPLE = REPO / "examples" / "ci"


def page() -> str:
    return (REPO / "docs" / "ci.md").read_text()


def blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", page(), flags=re.S)


def test_page_shows_the_example_files_as_they_are():
    """docs/ci.md's toml and python blocks are byte for byte examples/ci's scene.toml and test_scene.py, so
    what readers copy is what the next tests run."""
    assert blocks("toml") == [(EXAMPLE / "scene.toml").read_text()]
    assert blocks("python") == [(EXAMPLE / "test_scene.py").read_text()]


def test_page_check_command_passes(monkeypatch, tmp_path):
    """docs/ci.md's `fdrender check` line, run as written from the repository root (results moved to a
    temporary folder), exits 0 and ends with 'pass' against the committed golden."""
    monkeypatch.chdir(REPO)
    (command,) = [line for line in blocks("sh")[0].splitlines() if line.startswith("fdrender check")]
    args = shlex.split(command)[1:]
    args[args.index("--results") + 1] = str(tmp_path / "results")  # not into the checkout
    result = run(*args)
    assert result.exit_code == 0, result.output + result.stderr
    assert result.output.splitlines()[-1] == "pass"


def pytest_in(folder: Path, *extra: str) -> subprocess.CompletedProcess:
    # -p: the plugin that an installed fdrender registers through its pytest11 entry point
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    env.pop("FDRENDER_REGENERATE_GOLDEN", None)
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "fdrender.testing", "-p", "no:cacheprovider",
                           *extra, "test_scene.py"], cwd=folder, env=env, capture_output=True, text=True, timeout=300)


@pytest.mark.heavy
def test_page_pytest_example_passes_fails_and_regenerates(tmp_path):
    """docs/ci.md's pytest example passes on a copy of examples/ci, fails with a 'missing baseline' hint once
    the golden is deleted without writing one, and only --fdrender-regenerate writes it again, with the
    committed golden's pixels and scene hash."""
    copy = tmp_path / "ci"
    shutil.copytree(EXAMPLE, copy)
    passed = pytest_in(copy)
    assert passed.returncode == 0, passed.stdout
    (copy / "golden" / "scene.exr").unlink()
    missing = pytest_in(copy)
    assert missing.returncode == 1 and "missing baseline" in missing.stdout and "--fdrender-regenerate" in missing.stdout
    assert not (copy / "golden" / "scene.exr").exists()
    regenerated = pytest_in(copy, "--fdrender-regenerate")
    assert regenerated.returncode == 0 and (copy / "golden" / "scene.exr").exists()
    # the folder a golden is regenerated in changes no pixel (bit for bit, on one machine; the committed
    # golden may come from another CPU, which the tolerance of the first run above covers) and the scene
    # hash is the committed golden's
    elsewhere = tmp_path / "elsewhere" / "ci"
    shutil.copytree(copy, elsewhere)
    (elsewhere / "golden" / "scene.exr").unlink()
    assert pytest_in(elsewhere, "--fdrender-regenerate").returncode == 0
    new, moved, old = (image.read_image(folder / "golden" / "scene.exr") for folder in (copy, elsewhere, EXAMPLE))
    np.testing.assert_array_equal(new[0], moved[0])
    assert new[2]["fdrender:scene_hash"] == moved[2]["fdrender:scene_hash"] == old[2]["fdrender:scene_hash"]
    assert pytest_in(copy).returncode == 0
