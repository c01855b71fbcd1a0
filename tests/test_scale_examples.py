"""docs/scaling.md works as written: the scripts of examples/scale render their frames of the orbit.

The shell loop, the Slurm array script (run as one array task with SLURM_ARRAY_TASK_ID set) and the Dask
script render their frames, and the page quotes their fdrender lines as they are."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fdrender.io import image
from fdrender.run.load import load_scene

REPO = Path(__file__).resolve().parent.parent
EXAMPLE = REPO / "examples" / "scale"
SMALL = ("--set", "camera.zoom=1")  # the example's orbit, smaller pictures


@pytest.fixture
def checkout(tmp_path):
    """The example folder where it sits in a checkout (slurm.sh finds the cache two folders up), and an
    FDRENDER that runs this worktree's fdrender."""
    shutil.copytree(EXAMPLE, tmp_path / "examples" / "scale")
    wrapper = tmp_path / "fdrender"
    wrapper.write_text(f'#!/bin/sh\nexec "{sys.executable}" -c "from fdrender.cli import cli; cli()" "$@"\n')
    wrapper.chmod(0o755)
    env = {**os.environ, "FDRENDER": str(wrapper), "PYTHONPATH": str(REPO)}
    env.pop("FDRENDER_CACHE_DIR", None)  # slurm.sh's own default, beside the checkout
    return tmp_path, env


def script(name: str, root: Path, env: dict, *args: str, **extra_env: str) -> subprocess.CompletedProcess:
    return subprocess.run(["sh", str(root / "examples" / "scale" / name), *args], env={**env, **extra_env},
                          capture_output=True, text=True, timeout=300)


def frames_in(root: Path) -> list[int]:
    out = root / "examples" / "scale" / "out"
    found = sorted(out.glob("orbit_*.png")) if out.exists() else []
    return [int(image.read_metadata(p)["frame"]) for p in found]


def page() -> str:
    return (REPO / "docs" / "scaling.md").read_text()


def test_page_quotes_the_scripts_fdrender_lines():
    """docs/scaling.md shows loop.sh's and slurm.sh's fdrender commands exactly as the scripts run them, and
    dask.sh's `--workers 2` line, so copied commands are the tested ones."""
    section = page()
    for name in ("loop.sh", "slurm.sh"):
        text = (EXAMPLE / name).read_text()
        command = re.search(r'^ *"\$FDRENDER".*?(?<!\\)$', text, flags=re.M | re.S).group(0)
        assert command in section, f"docs/scaling.md does not show {name}'s fdrender line as it is"
    assert '"$FDRENDER" scene.toml --workers 2' in (EXAMPLE / "dask.sh").read_text()
    assert "fdrender scene.toml --workers 2" in section


def test_slurm_array_covers_the_orbit_once():
    """slurm.sh's #SBATCH --array range times PER_TASK covers each frame of the example scene's orbit exactly once,
    in order."""
    text = (EXAMPLE / "slurm.sh").read_text()
    first, last = map(int, re.search(r"^#SBATCH --array=(\d+)-(\d+)$", text, flags=re.M).groups())
    per_task = int(re.search(r"^PER_TASK=(\d+)$", text, flags=re.M).group(1))
    covered = [f for task in range(first, last + 1) for f in range(task * per_task, (task + 1) * per_task)]
    assert covered == list(range(load_scene(EXAMPLE / "scene.toml").orbit.frames))


def test_slurm_task_renders_its_frames_and_a_rerun_skips_them(checkout):
    """Array task 1 renders frames 4-7 into a cache shared beside the checkout (one spectrum entry), and running the
    task again finds all four frames written for the scene."""
    root, env = checkout
    done = script("slurm.sh", root, env, *SMALL, SLURM_ARRAY_TASK_ID="1")
    assert done.returncode == 0, done.stderr
    assert frames_in(root) == [4, 5, 6, 7]
    assert len(list((root / ".fdrender-cache").glob("*.spectrum"))) == 1  # the cache the tasks share
    again = script("slurm.sh", root, env, *SMALL, SLURM_ARRAY_TASK_ID="1")
    assert again.returncode == 0, again.stderr
    assert "nothing to render: all 4 frames are written for this scene" in again.stderr


def test_shell_loop_renders_one_frame_per_call(checkout):
    """loop.sh renders each frame of a 3-frame orbit with one fdrender call per frame, and frames 0, 1 and 2 are
    written."""
    root, env = checkout
    done = script("loop.sh", root, env, *SMALL, "--set", "orbit.frames=3", FRAMES="3")
    assert done.returncode == 0, done.stderr
    assert frames_in(root) == [0, 1, 2]


@pytest.mark.cluster
def test_dask_script_renders_the_orbit_on_two_workers(checkout):
    """dask.sh renders all 12 frames of the orbit on two local workers with no failure."""
    root, env = checkout
    done = script("dask.sh", root, env, *SMALL, "--set", "orbit.frames=12", "--no-cache")
    assert done.returncode == 0, done.stderr
    assert frames_in(root) == list(range(12))
    assert "rendered 12 of 12 frames" in done.stderr and "on 2 workers, 0 failed" in done.stderr


@pytest.mark.cluster
def test_dask_script_renders_on_the_cluster_that_fdrender_scheduler_names(checkout):
    """FDRENDER_SCHEDULER picks --scheduler instead of the local --workers 2 (the two exclude each other)."""
    distributed = pytest.importorskip("distributed")
    root, env = checkout
    # one worker thread in this process: the script's fdrender is another process, its client
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp://",
                                  host="127.0.0.1", dashboard_address=":0") as ours:
        worker = next(iter(ours.scheduler.workers))
        done = script("dask.sh", root, env, *SMALL, "--set", "orbit.frames=3", "--cache-dir", str(root / "cache"),
                      "-v", FDRENDER_SCHEDULER=ours.scheduler_address)
    assert done.returncode == 0, done.stderr
    assert frames_in(root) == [0, 1, 2]
    assert f"1 worker at {ours.scheduler_address}" in done.stderr
    assert "rendered 3 of 3 frames" in done.stderr and "on 1 worker, 0 failed" in done.stderr
    assert all(f"on {worker} -> " in line for line in done.stderr.splitlines() if line.startswith("frame "))
