"""Orbits on a dask cluster of two worker processes: the plain loop's frames, resumable, robust to failures.

The same bits as the plain loop, the spectrum computed once, a killed worker costing only its frames,
--skip-existing by scene hash, --scheduler, the messages.

Every cluster is closed by a context manager (workers and nannies end with it) and every test that waits
on one runs under an alarm, so a failing test neither hangs nor leaves processes behind.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cli_support import run

from fdrender.io import image, provenance
from fdrender.io.cache import SpectrumCache
from fdrender.renderer import spectrum
from fdrender.run import cluster, frames
from fdrender.run.frames import Summary
from fdrender.run.load import load_scene
from fdrender.run.prepare import prepare

distributed = pytest.importorskip("distributed")  # the test extra installs it; a bare checkout says why it skips

pytestmark = pytest.mark.cluster

SCENE = """\
[volume]
phantom = "marschner-lobb"
shape = [{n}, {n}, {n}]

[camera]
size = [{size}, {size}]
elevation = 25

[render]
sampling_distance = {sampling}

[[transfer_function.points]]
value = 0.0
opacity = 0.0
color = [0.2, 0.4, 1.0]
[[transfer_function.points]]
value = 1.0
opacity = 0.5
color = [1.0, 0.7, 0.3]

[output]
path = "{folder}/f_{{frame:02d}}.exr"

[orbit]
frames = {frames}
"""


def write_scene(folder: Path, *, frames_count: int = 8, n: int = 16, size: int = 24, sampling: float = 1.0,
                out: str = "out") -> Path:
    path = folder / "scene.toml"
    path.write_text(SCENE.format(n=n, size=size, sampling=sampling, folder=out, frames=frames_count))
    return path


@pytest.fixture
def alarm():
    """Fail (not hang) a test whose cluster stops answering."""
    def expired(signum, frame):
        raise TimeoutError("the cluster test ran over its 120 s alarm")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(120)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


@pytest.fixture(scope="module")
def two_workers():
    """One local cluster of two worker processes (fdrender's own), shared by the tests that leave it whole."""
    with cluster.local_client(2, threads=1) as client:
        yield client


def pixels(path: Path) -> np.ndarray:
    return image.read_image(path)[0]


def test_threads_are_shared_out_between_the_workers(two_workers):
    """threads_per_worker divides the cores among the workers (at least one each), and each of the two worker
    processes, separate from this one, runs its FFTs and BLAS on one thread, so workers do not oversubscribe the
    machine."""
    assert cluster.threads_per_worker(1, cores=2) == 2
    assert cluster.threads_per_worker(2, cores=2) == 1
    assert cluster.threads_per_worker(3, cores=2) == 1
    assert cluster.threads_per_worker(2, cores=16) == 8

    def settings():
        from fdrender.backend import fft
        return fft.THREADS, os.environ["OPENBLAS_NUM_THREADS"], os.environ["OMP_NUM_THREADS"], os.getpid()

    seen = two_workers.run(settings)
    assert len(seen) == 2
    assert {s[:3] for s in seen.values()} == {(1, "1", "1")}
    assert len({s[3] for s in seen.values()}) == 2 and os.getpid() not in {s[3] for s in seen.values()}


def test_scheduler_orbit_equals_the_plain_loop_bit_for_bit_and_computes_the_spectrum_once(
        tmp_path, monkeypatch, two_workers, alarm):
    """An 8-frame orbit through --scheduler on two workers computes the spectrum once (the workers map the cached
    entry) and writes frames bit-identical to the plain loop's, with the same frame numbers and scene hashes; both
    workers take part."""
    monkeypatch.chdir(tmp_path)
    write_scene(tmp_path, frames_count=8)
    computed = []
    real_compute = spectrum.compute_spectrum
    monkeypatch.setattr(spectrum, "compute_spectrum", lambda *a, **k: computed.append(1) or real_compute(*a, **k))

    address = two_workers.scheduler.address
    result = run("scene.toml", "--scheduler", address, "--deterministic", "--cache-dir", "cache", "-v")
    assert result.exit_code == 0, result.stderr
    assert "rendered 8 of 8 frames" in result.stderr and "on 2 workers, 0 failed" in result.stderr
    assert len(computed) == 1  # by the client; the workers only map the entry
    assert len(list(Path("cache").glob("*.spectrum"))) == 1
    on = {line.split(" on ")[1].split(" -> ")[0] for line in result.stderr.splitlines() if line.startswith("frame ")}
    assert len(on) == 2  # both workers rendered frames

    plain = run("scene.toml", "--deterministic", "--cache-dir", "cache", "-o", "loop/f_{frame:02d}.exr")
    assert plain.exit_code == 0, plain.stderr
    assert len(computed) == 1  # the loop found the same entry
    for f in range(8):
        a, b = Path(f"out/f_{f:02d}.exr"), Path(f"loop/f_{f:02d}.exr")
        assert np.array_equal(pixels(a), pixels(b)), f"frame {f} differs between the cluster and the loop"
        assert pixels(a)[..., 3].max() > 0.5  # not an empty picture
        recorded = image.read_metadata(a)
        assert recorded["frame"] == str(f) and recorded["deterministic"] == "true"
        assert recorded["scene_hash"] == image.read_metadata(b)["scene_hash"]
    assert not list(Path("out").glob(".*"))  # no temporary left


def test_each_worker_maps_the_spectrum_once_not_per_frame(tmp_path, two_workers, alarm):
    """Over a 10-frame orbit each worker that rendered frames maps the scene's cached spectrum exactly once, at its
    first frame of the scene, not once per frame."""
    scene = frames.with_absolute_output(load_scene(write_scene(tmp_path, frames_count=10, out=str(tmp_path / "o"))))
    summary = Summary(requested=10, workers="2 workers")
    cluster.render_orbit(two_workers, scene, list(range(10)), cache=SpectrumCache(tmp_path / "cache"),
                         deterministic=False, memory_limit=None, summary=summary)
    assert sorted(w.frame for w in summary.written) == list(range(10)) and not summary.failed
    workers = {w.worker for w in summary.written}
    mapped = [w.worker for w in summary.written if w.mapped_spectrum]
    # the module's cluster rendered other scenes before: a worker maps this one at its first frame of it
    assert sorted(mapped) == sorted(workers)


def test_workers_option_starts_and_stops_a_local_cluster(tmp_path, monkeypatch, alarm):
    """--workers 2 renders the whole orbit on a local cluster of two workers and, when done, leaves no child process
    of this one behind."""
    monkeypatch.chdir(tmp_path)
    write_scene(tmp_path, frames_count=4)
    before = set(_children())
    result = run("scene.toml", "--workers", "2", "--no-cache")  # --no-cache: a cache for this run only
    assert result.exit_code == 0, result.stderr
    assert "rendered 4 of 4 frames" in result.stderr and "on 2 workers, 0 failed" in result.stderr
    assert sorted(p.name for p in Path("out").iterdir()) == [f"f_{f:02d}.exr" for f in range(4)]
    assert set(_children()) <= before  # the workers and nannies are gone


def _children() -> list[int]:
    """This process's child processes (Linux /proc)."""
    me = str(os.getpid())
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[1] == me and fields[0] != "Z":
            found.append(int(stat.parent.name))
    return found


def test_a_killed_worker_costs_only_its_frames(tmp_path, monkeypatch, alarm):
    """SIGKILL of a busy worker mid-orbit loses no frame: every frame is written once, the rerun is counted and
    reported, no temporary is left, and the frames equal the plain loop's bit for bit."""
    # frames of ~0.1-0.3 s, so a worker is surely busy when the first frame comes back
    scene_path = write_scene(tmp_path, frames_count=12, n=32, size=96, sampling=0.5, out=str(tmp_path / "out"))
    scene = load_scene(scene_path)
    cache = SpectrumCache(tmp_path / "cache")
    killed = []
    with cluster.local_client(2, threads=1) as client:
        pids = client.run(os.getpid)

        def kill_a_busy_worker(frame, written, error):
            if killed:
                return
            busy = [address for address, keys in client.processing().items() if keys]
            os.kill(pids[busy[0]], signal.SIGKILL)
            killed.append(busy[0])

        summary = Summary(requested=12, workers="2 workers")
        cluster.render_orbit(client, scene, list(range(12)), cache=cache, deterministic=True, memory_limit=None,
                             summary=summary, on_done=kill_a_busy_worker)
    assert killed
    assert not summary.failed
    assert sorted(w.frame for w in summary.written) == list(range(12))  # each frame once
    assert summary.rerun, "the killed worker's frame was not counted as rendered again"
    assert "rendered again after a lost worker" in summary.line()
    out = tmp_path / "out"
    assert sorted(p.name for p in out.iterdir()) == [f"f_{f:02d}.exr" for f in range(12)]  # no temporaries

    # the frames are whole and right: the plain loop's bits
    with pytest.MonkeyPatch.context() as m:
        m.chdir(tmp_path)
        plain = run(str(scene_path), "--deterministic", "--cache-dir", str(tmp_path / "cache"),
                    "-o", str(tmp_path / "loop" / "f_{frame:02d}.exr"))
    assert plain.exit_code == 0, plain.stderr
    for f in range(12):
        assert np.array_equal(pixels(out / f"f_{f:02d}.exr"), pixels(tmp_path / "loop" / f"f_{f:02d}.exr")), f


def test_skip_existing_resumes_an_interrupted_orbit_by_scene_hash(tmp_path, monkeypatch, two_workers, alarm):
    """--skip-existing keeps a frame recorded with this scene's hash untouched, renders again one of another scene
    and one without metadata, saying why, and a second run finds nothing to render; every frame ends with its
    camera's scene hash."""
    monkeypatch.chdir(tmp_path)
    write_scene(tmp_path, frames_count=6)
    first = run("scene.toml", "--frames", "0:3")  # the orbit was interrupted after three frames
    assert first.exit_code == 0, first.stderr
    # frame 1: another scene's; frame 2: no metadata at all
    other = run("scene.toml", "--frames", "1:2", "--set", "camera.elevation=40")
    assert other.exit_code == 0, other.stderr
    rgba, _, _ = image.read_image(Path("out/f_02.exr"))
    from fdrender.renderer.pipeline import Frame
    image.write_frame(Path("out/f_02.exr"), Frame(rgba=rgba, mode="composite"))
    kept = Path("out/f_00.exr").stat().st_mtime_ns

    result = run("scene.toml", "--skip-existing", "--scheduler", two_workers.scheduler.address,
                 "--cache-dir", "cache", "-v")
    assert result.exit_code == 0, result.stderr
    assert "out/f_01.exr records another scene (hash" in result.stderr
    assert "out/f_02.exr records no scene hash, rendering it again" in result.stderr
    assert "rendered 5 of 6 frames" in result.stderr and "1 skipped (already written for this scene)" in result.stderr
    assert Path("out/f_00.exr").stat().st_mtime_ns == kept
    scene = load_scene(Path("scene.toml"))
    for f in range(6):
        recorded = image.read_metadata(Path(f"out/f_{f:02d}.exr"))["scene_hash"]
        assert recorded == provenance.scene_hash(scene, scene.frame_camera(f))

    again = run("scene.toml", "--skip-existing", "--workers", "2")
    assert again.exit_code == 0, again.stderr
    assert "nothing to render: all 6 frames are written for this scene" in again.stderr


def test_skip_existing_in_the_plain_loop(tmp_path, monkeypatch):
    """Without a cluster, --skip-existing skips the two frames already written for the scene and renders only frames
    0 and 3."""
    monkeypatch.chdir(tmp_path)
    write_scene(tmp_path, frames_count=4)
    assert run("scene.toml", "--frames", "1:3").exit_code == 0
    result = run("scene.toml", "--skip-existing", "-v")
    assert result.exit_code == 0, result.stderr
    assert "skipping 2 frames already written for this scene" in result.stderr
    assert [line.split(":")[0] for line in result.stderr.splitlines() if line.startswith("frame ")] == \
        ["frame 0", "frame 3"]


def test_a_worker_without_the_shared_cache_says_what_is_wrong(tmp_path):
    """A worker whose cache folder lacks the client's entry raises a ClusterError naming the folder and the key, and
    asking for a --cache-dir every worker shares."""
    scene = load_scene(write_scene(tmp_path))
    job = cluster._Job(scene=scene, frame=0, cache_dir=str(tmp_path / "elsewhere"), cache_key="0" * 32,
                       deterministic=False, memory_limit=None)
    with pytest.raises(cluster.ClusterError) as err:
        cluster.render_job(job)
    assert str(err.value).startswith(f"{tmp_path / 'elsewhere'}: the spectrum the client computed is not in this "
                                     "worker's cache (got no entry 0000")
    assert "expected --cache-dir on a filesystem every worker shares)" in str(err.value)


def test_cluster_command_line_errors(tmp_path, monkeypatch):
    """--workers with --scheduler, --scheduler with --no-cache and --workers 0 are usage errors (exit 2); an
    unreachable scheduler and a missing dask are exit 1 with the expected remedy, and nothing is written."""
    monkeypatch.chdir(tmp_path)
    write_scene(tmp_path)
    both = run("scene.toml", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1")
    assert both.exit_code == 2 and "--workers and --scheduler exclude each other" in both.stderr
    nocache = run("scene.toml", "--scheduler", "tcp://127.0.0.1:1", "--no-cache")
    assert nocache.exit_code == 2 and "--scheduler needs the spectrum cache" in nocache.stderr
    zero = run("scene.toml", "--workers", "0")
    assert zero.exit_code == 2 and "--workers" in zero.stderr

    monkeypatch.setattr(cluster, "CONNECT_SECONDS", 1.0)
    unreachable = run("scene.toml", "--scheduler", "tcp://127.0.0.1:1")
    assert unreachable.exit_code == 1
    assert "fdrender: error: --scheduler: cannot connect to tcp://127.0.0.1:1 (got " in unreachable.stderr
    assert "expected the address of a running dask scheduler" in unreachable.stderr
    assert not Path("out").exists()

    monkeypatch.setitem(sys.modules, "distributed", None)  # as if dask were not installed
    missing = run("scene.toml", "--workers", "2")
    assert missing.exit_code == 1
    assert "fdrender: error: --workers: dask.distributed is not installed (got " in missing.stderr
    assert "expected pip install 'fdrender[cluster]'" in missing.stderr


def test_a_failing_frame_does_not_stop_the_others_and_the_run_lists_it(tmp_path, monkeypatch, two_workers, alarm):
    """One frame that cannot be written (a folder in its place) is reported with its path, the other five are
    written, and the run ends exit 1 with '5 of 6 frames, 1 failed'."""
    monkeypatch.chdir(tmp_path)
    write_scene(tmp_path, frames_count=6)
    Path("out/f_02.exr").mkdir(parents=True)  # frame 2 cannot be written there
    result = run("scene.toml", "--scheduler", two_workers.scheduler.address, "--cache-dir", "cache")
    assert result.exit_code == 1
    assert f"fdrender: error: {tmp_path / 'out' / 'f_02.exr'}: cannot write: it is a folder" in result.stderr
    assert "fdrender: error: rendered 5 of 6 frames in " in result.stderr and ", 1 failed" in result.stderr
    assert sorted(p.name for p in Path("out").iterdir()) == ["f_00.exr", "f_01.exr", "f_02.exr", "f_03.exr",
                                                            "f_04.exr", "f_05.exr"]
    assert Path("out/f_02.exr").is_dir()


def test_a_cluster_started_as_the_docs_say_renders_through_scheduler(tmp_path, monkeypatch, alarm):
    """`dask scheduler` and `FDRENDER_FFT_THREADS=... dask worker ... --nworkers 2 --nthreads 1`, as
    docs/scaling.md starts them (on this machine: a scheduler file instead of a host name)."""
    dask = Path(sys.executable).with_name("dask")
    if not dask.exists():
        pytest.skip(f"no dask command beside {sys.executable}")
    monkeypatch.chdir(tmp_path)
    write_scene(tmp_path, frames_count=4)
    repo = str(Path(__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": repo, "FDRENDER_FFT_THREADS": "1"}
    started = []
    try:
        for command in ([str(dask), "scheduler", "--port", "0", "--no-dashboard", "--scheduler-file", "s.json"],
                        [str(dask), "worker", "--scheduler-file", "s.json", "--nworkers", "2", "--nthreads", "1",
                         "--no-dashboard"]):
            started.append(subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                            start_new_session=True))
            while command[1] == "scheduler" and not Path("s.json").exists():
                time.sleep(0.1)
        with distributed.Client(scheduler_file="s.json", timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
            address = client.scheduler.address
            assert set(client.run(lambda: __import__("fdrender.backend.fft").backend.fft.THREADS).values()) == {1}
        result = run("scene.toml", "--scheduler", address, "--cache-dir", "cache")
        assert result.exit_code == 0, result.stderr
        assert "rendered 4 of 4 frames" in result.stderr and "on 2 workers, 0 failed" in result.stderr
        assert sorted(p.name for p in Path("out").iterdir()) == [f"f_{f:02d}.exr" for f in range(4)]
    finally:
        for proc in reversed(started):  # each in its own session: its nannies and workers end with it
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in reversed(started):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


def test_a_scheduler_without_workers_is_an_error_not_a_wait(tmp_path, monkeypatch, alarm):
    """A scheduler with no workers is exit 1 within the connect timeout, saying it has none and how to start one,
    instead of waiting forever; nothing is written."""
    monkeypatch.chdir(tmp_path)
    write_scene(tmp_path)
    monkeypatch.setattr(cluster, "CONNECT_SECONDS", 1.0)
    with distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=":0") as empty:
        result = run("scene.toml", "--scheduler", empty.scheduler_address, "--cache-dir", "cache")
    assert result.exit_code == 1
    assert (f"fdrender: error: --scheduler: the scheduler at {empty.scheduler_address} has no workers "
            "(got none within 1 s; expected at least one `dask worker") in result.stderr
    assert not Path("out").exists()


def _with_method(scene, method: str):
    import dataclasses
    return dataclasses.replace(scene, render=dataclasses.replace(scene.render, method=method))


def test_a_worker_prepares_again_for_an_orbit_of_another_spatial_method(tmp_path, monkeypatch):
    """Spatial methods share no cache entry, and the cache key does not name the method; 'cubic' prefilters
    its coefficients, 'linear' samples the voxels: the second orbit on a worker must not get the first's."""
    monkeypatch.setattr(cluster, "_worker_prepared", {})  # this process as a fresh worker
    scene = load_scene(write_scene(tmp_path))
    for first, second in (("cubic", "linear"), ("linear", "cubic")):
        for method in (first, second):
            job = cluster._Job(scene=_with_method(scene, method), frame=0, cache_dir=None, cache_key="k" * 32,
                               deterministic=False, memory_limit=None)
            prepared, _ = cluster._prepared_for(job)
            expected = prepare(job.scene).spectrum.data
            assert np.array_equal(prepared.spectrum.data, expected), f"{method} after {first}: another's coefficients"
    cubic = prepare(_with_method(scene, "cubic")).spectrum.data
    linear = prepare(_with_method(scene, "linear")).spectrum.data
    assert np.abs(cubic - linear).max() > 0.05  # the two differ, so the test can tell them apart


def test_workers_divide_the_memory_limit_for_their_frames_not_for_the_spectrum(tmp_path, monkeypatch, two_workers,
                                                                              alarm):
    """--workers N shares this machine's limit out among the workers' frames; the spectrum is computed before
    any worker runs, alone, under the whole limit (as the plain loop computes it)."""
    from fdrender.io import cache as cache_module
    monkeypatch.chdir(tmp_path)
    write_scene(tmp_path, frames_count=4, n=32)
    # the spectrum needs ~1.6 MiB: it fits the whole, not half of it; a frame needs ~0.6 MiB: it fits half
    monkeypatch.setenv("FDRENDER_MEMORY_LIMIT", "2MiB")
    plain = run("scene.toml", "--no-cache", "-o", "loop/f_{frame:02d}.exr")
    assert plain.exit_code == 0, plain.stderr
    monkeypatch.setattr(cluster, "local_client", lambda workers, threads=None: contextlib.nullcontext(two_workers))
    result = run("scene.toml", "--workers", "2", "--no-cache")
    assert result.exit_code == 0, result.stderr
    assert "rendered 4 of 4 frames" in result.stderr
    key = cache_module.key_of(cache_module.key_material(load_scene(Path("scene.toml"))))

    def limits():
        return [p.memory_limit for k, p in cluster._worker_prepared.items() if k[1] == key]

    held = [limit for found in two_workers.run(limits).values() for limit in found]
    assert held and set(held) == {2**20}  # the frames kept to half of it


def test_a_scheduler_that_cannot_count_the_reruns_still_gives_the_summary(tmp_path, monkeypatch, two_workers, alarm):
    """Counting the frames rendered again runs fdrender's function on the scheduler; one that cannot import
    fdrender raises there. The frames are written all the same: the run says the count is unknown."""
    monkeypatch.chdir(tmp_path)
    write_scene(tmp_path, frames_count=3)

    def cannot_import(self, function, *args, **kwargs):
        raise ModuleNotFoundError("No module named 'fdrender'")

    monkeypatch.setattr(distributed.Client, "run_on_scheduler", cannot_import)
    result = run("scene.toml", "--scheduler", two_workers.scheduler.address, "--cache-dir", "cache")
    assert result.exit_code == 0, result.stderr
    assert "rendered 3 of 3 frames" in result.stderr and ", 0 failed, rendered again after a lost worker: unknown " \
        "(got ModuleNotFoundError: No module named 'fdrender' from the scheduler; expected fdrender importable " \
        "there)" in result.stderr
    assert sorted(p.name for p in Path("out").iterdir()) == [f"f_{f:02d}.exr" for f in range(3)]


def test_a_connection_lost_mid_orbit_lists_the_frames_not_back_and_the_summary(tmp_path, monkeypatch, two_workers,
                                                                              alarm):
    """A scheduler stream closed after two frames lists each of the four missing frames, one message naming the
    address, the error and --skip-existing as the way to resume, and a summary line of 2 of 6 with the rerun count
    unknown; exit 1, no traceback."""
    monkeypatch.chdir(tmp_path)
    write_scene(tmp_path, frames_count=6)
    real = distributed.as_completed

    def dropping(futures):  # two frames come back, then the scheduler's stream closes
        for i, future in enumerate(real(futures)):
            if i == 2:
                raise distributed.comm.CommClosedError("in <TCP (closed) ConnectionPool.gather>: Stream is closed")
            yield future

    monkeypatch.setattr(distributed, "as_completed", dropping)
    address = two_workers.scheduler.address
    result = run("scene.toml", "--scheduler", address, "--cache-dir", "cache")
    assert result.exit_code == 1  # a message, not a traceback (run() lets exceptions through)
    lines = result.stderr.splitlines()
    lost = [line for line in lines if line.endswith("not written: the connection to the cluster was lost before it "
                                                    "came back")]
    assert len(lost) == 4 and all(line.startswith("fdrender: error: frame ") for line in lost)
    assert (f"fdrender: error: {address}: lost the connection to the scheduler with 4 of 6 frames not back (got "
            "CommClosedError: in <TCP (closed) ConnectionPool.gather>: Stream is closed; expected it to answer until "
            "every frame is back; run again with --skip-existing to render only what is missing)") in lines
    assert lines[-1].startswith("fdrender: error: rendered 2 of 6 frames in ")
    assert ", 4 failed, rendered again after a lost worker: unknown (the connection to the cluster was lost)" in lines[-1]


def test_skip_existing_renders_again_the_frames_of_another_fdrender_version(tmp_path, monkeypatch):
    """The scene hash does not cover the code: after an upgrade, a resumed orbit would mix two versions."""
    from fdrender import version
    monkeypatch.chdir(tmp_path)
    write_scene(tmp_path, frames_count=3)
    assert run("scene.toml", "--frames", "0:2").exit_code == 0
    made_by = version.__version__
    monkeypatch.setattr(version, "__version__", made_by + ".post1")  # the upgrade
    result = run("scene.toml", "--skip-existing", "-v")
    assert result.exit_code == 0, result.stderr
    for f in (0, 1):
        assert (f"frame {f}: out/f_{f:02d}.exr was made by another fdrender (version {made_by}; this is "
                f"{made_by}.post1), rendering it again") in result.stderr
    assert [line.split(":")[0] for line in result.stderr.splitlines() if line.startswith("frame ") and " s -> " in line] \
        == ["frame 0", "frame 1", "frame 2"]


def test_the_run_removes_its_own_leftover_temporaries_of_every_frame_and_no_others(tmp_path, monkeypatch, alarm):
    """A writer killed mid-write leaves its hidden temporary; the run removes its own once the frames are
    back, for failed frames too, and leaves another run's (which may be writing that frame now) alone."""
    out = tmp_path / "out"
    out.mkdir()
    others = [out / ".f_00.exr.0badc0de-0123456789ab.tmp.exr", out / ".f_01.exr.0123456789ab.tmp.exr"]
    for other in others:  # another run's, and one of fdrender before temporaries were tagged
        other.write_bytes(b"")
    real = image.write_frame
    left = []

    def killed_at_frame_1(path, frame, **kwargs):
        if path.name != "f_01.exr":
            return real(path, frame, **kwargs)
        tag = kwargs.get("temporary_tag") or "untagged"  # no tag: an fdrender that did not tag them
        left.append(path.parent / f".{path.name}.{tag}-00000000beef.tmp.exr")
        left[-1].write_bytes(b"half a frame")  # as a writer killed before its own cleanup leaves it
        raise frames.OutputError(f"{path}: cannot write: the writer was killed")

    monkeypatch.setattr(image, "write_frame", killed_at_frame_1)  # the workers are threads of this process
    scene = load_scene(write_scene(tmp_path, frames_count=3, out=str(out)))
    summary = Summary(requested=3, workers="1 worker")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as one, \
            distributed.Client(one) as client:
        cluster.render_orbit(client, scene, [0, 1, 2], cache=SpectrumCache(tmp_path / "cache"), deterministic=False,
                             memory_limit=None, summary=summary)
    assert list(summary.failed) == [1] and "the writer was killed" in summary.failed[1]
    assert left and not any(p.exists() for p in left)  # this run's, of a failed frame
    assert all(p.exists() for p in others)
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["f_00.exr", "f_02.exr"]


def test_a_worker_of_several_threads_says_once_that_its_frames_are_serialised(tmp_path, monkeypatch):
    """A worker of 4 threads logs one WARNING, on its first frame and not per frame (none for a one-thread worker),
    that its frames are serialised and workers should run --nthreads 1."""
    import logging
    import types

    records = []
    handler = logging.Handler()
    handler.emit = records.append
    log = logging.getLogger("distributed.worker.fdrender")
    log.addHandler(handler)
    monkeypatch.setattr(cluster, "_warned_threads", False)  # this process as a fresh worker
    monkeypatch.setattr(cluster, "_worker_prepared", {})
    scene = frames.with_absolute_output(load_scene(write_scene(tmp_path, frames_count=3, out=str(tmp_path / "o"))))
    try:
        for nthreads, frame in ((1, 0), (4, 1), (4, 2)):
            fake = types.SimpleNamespace(address="tcp://10.0.0.7:40000", state=types.SimpleNamespace(nthreads=nthreads))
            monkeypatch.setattr(distributed, "get_worker", lambda fake=fake: fake)
            written = cluster.render_job(cluster._Job(scene=scene, frame=frame, cache_dir=None, cache_key="k" * 32,
                                                      deterministic=False, memory_limit=None))
            assert written.worker == "tcp://10.0.0.7:40000" and written.path.exists()
            assert len(records) == (0 if nthreads == 1 else 1)  # none for one thread, then once, not per frame
    finally:
        log.removeHandler(handler)
    message = records[0].getMessage()
    assert records[0].levelno == logging.WARNING
    assert message.startswith("fdrender: tcp://10.0.0.7:40000 runs 4 threads, but its frames are serialised: ")
    assert "start workers with `dask worker --nthreads 1`" in message


def test_a_real_worker_of_two_threads_logs_it(tmp_path, monkeypatch, alarm):
    """The installed distributed's worker: its thread count is found, and the warning is in the worker's log."""
    monkeypatch.setattr(cluster, "_warned_threads", False)  # the worker is a thread of this process
    scene = load_scene(write_scene(tmp_path, frames_count=1, out=str(tmp_path / "o")))
    summary = Summary(requested=1, workers="1 worker")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=":0") as one, \
            distributed.Client(one) as client:
        cluster.render_orbit(client, scene, [0], cache=SpectrumCache(tmp_path / "cache"), deterministic=False,
                             memory_limit=None, summary=summary)  # one frame: nothing renders at once
        logs = [message for found in client.get_worker_logs().values() for _, message in found]
    assert [w.frame for w in summary.written] == [0]
    assert [m for m in logs if "runs 2 threads, but its frames are serialised" in m]


def test_frames_cancelled_by_a_client_that_lost_its_scheduler_are_a_lost_connection(tmp_path, monkeypatch):
    """A client that cannot reconnect closes itself and cancels its futures (as a killed `dask scheduler`
    showed): that is the lost connection, said once, not a cancellation of each frame."""
    import types

    class Gone:
        status = "closed"
        scheduler = types.SimpleNamespace(address="tcp://head:8786")

        def submit(self, function, job, **kwargs):
            future = Future()
            future.status, future.key = ("finished" if job.frame == 0 else "cancelled"), kwargs["key"]
            future.result = lambda: frames.Written(frame=0, path=Path("f_00.exr"), seconds=0.1)
            return future

    class Future:  # hashable, as distributed's
        pass

    monkeypatch.setattr(distributed, "as_completed", lambda futures: iter(list(futures)))
    scene = load_scene(write_scene(tmp_path, frames_count=3, out=str(tmp_path / "o")))
    summary = Summary(requested=3, workers="1 worker")
    with pytest.raises(cluster.ClusterError) as err:
        cluster.render_orbit(Gone(), scene, [0, 1, 2], cache=SpectrumCache(tmp_path / "cache"), deterministic=False,
                             memory_limit=None, summary=summary)
    assert str(err.value) == summary.stopped
    assert summary.stopped.startswith("tcp://head:8786: lost the connection to the scheduler with 2 of 3 frames not "
                                      "back (got the client closed itself after 2 frames were out, cancelling them;")
    assert summary.failed == {f: f"frame {f}: not written: the connection to the cluster was lost before it came back"
                              for f in (1, 2)}
    assert [w.frame for w in summary.written] == [0]
