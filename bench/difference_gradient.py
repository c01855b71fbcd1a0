"""Replay of one S2 frame's kernels.difference_gradient calls: the shading differences' ns per sample, optionally beside another kernels.py.

    .venv/bin/python bench/difference_gradient.py --capture /tmp/dg    # one S2 frame (bench/speed.py's), 300 calls
    .venv/bin/python bench/difference_gradient.py /tmp/dg               # this tree's kernel on them
    .venv/bin/python bench/difference_gradient.py /tmp/dg --baseline /path/to/other/fdrender/renderer/kernels.py

The calls are captured by wrapping modes.compiled_kernels().difference_gradient during the frame (the slices each
call reads are stored once, ~1 MiB each); the replay times them back to back, the baseline's and this tree's
alternating per repeat in one process (the machine's load is in both), and says whether the two agree bit for
bit (else their largest difference relative to the largest gradient).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import pickle
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def capture(directory: Path, first: int, count: int) -> None:
    """Render S2's first frame, keeping calls first..first + count - 1 (of ~630) with the slices they read."""
    import speed  # noqa: PLC0415 - bench/speed.py's scene

    from fdrender.renderer import modes, pipeline  # noqa: PLC0415
    from fdrender.run.prepare import prepare  # noqa: PLC0415

    directory.mkdir(parents=True, exist_ok=True)
    spec = speed.SCENES["S2"]
    scene, volume = spec.scene(), spec.volume(directory)
    prepared = prepare(scene, volume)
    kernels = modes.compiled_kernels()
    kernel = kernels.difference_gradient
    calls, planes, stored, made = [], [], {}, [0]

    def keeping(slices, *rest):
        if first <= made[0] < first + count:
            ids = []
            for plane in slices:  # the ring's slices: each stored once, found again by address and bits
                address = plane.__array_interface__["data"][0]
                if address not in stored or not np.array_equal(planes[stored[address]], plane):
                    stored[address] = len(planes)
                    planes.append(plane.copy())
                ids.append(stored[address])
            calls.append((ids, tuple(a.copy() if isinstance(a, np.ndarray) else a for a in rest[:-1]),
                          rest[-1].shape, rest[-1].dtype.str))
        made[0] += 1
        return kernel(slices, *rest)

    kernels.difference_gradient = keeping
    try:
        pipeline.render_frame(prepared, scene, scene.camera)
    finally:
        kernels.difference_gradient = kernel
    np.save(directory / "planes.npy", np.stack(planes))
    with open(directory / "calls.pkl", "wb") as file:
        pickle.dump(calls, file)
    print(f"{len(calls)} of the frame's {made[0]} calls, {len(planes)} slices, in {directory}")


def _baseline(path: Path):
    name = "baseline_kernels"  # one name always: numba's cache finds the module by it
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def replay(directory: Path, repeats: int, baseline: Path | None) -> None:
    from fdrender.renderer import kernels  # noqa: PLC0415

    planes = np.load(directory / "planes.npy")
    with open(directory / "calls.pkl", "rb") as file:
        calls = pickle.load(file)
    samples = sum(shape[1] * shape[2] for _, _, shape, _ in calls)
    engines = ([("baseline", _baseline(baseline))] if baseline else []) + [("this tree", kernels)]

    def run(module, keep: bool = False):
        outs = []
        started = time.perf_counter()
        for ids, args, shape, dtype in calls:
            out = np.empty(shape, dtype=dtype)
            module.difference_gradient(tuple(planes[i] for i in ids), *args, out)
            if keep:
                outs.append(out)
        return time.perf_counter() - started, outs

    results = [run(module, keep=True)[1] for _, module in engines]  # compiles, and the answers
    visible = sum(int(np.any(out != 0, axis=0).sum()) for out in results[-1])
    print(f"{len(calls)} calls, {samples / 1e6:.1f} M samples, {visible / samples:.1%} with a gradient; "
          f"load average {os.getloadavg()[0]:.2f}")
    if baseline:
        same = all(np.array_equal(a, b) for a, b in zip(*results, strict=True))
        worst = max(float(np.abs(a.astype(np.float64) - b).max() / max(np.abs(a).max(), 1e-300))
                    for a, b in zip(*results, strict=True))
        print("the two agree bit for bit" if same else f"largest difference {worst:.2e} of the largest gradient")
    for _ in range(repeats):
        print("  ".join(f"{label} {run(module)[0] / samples * 1e9:.2f} ns/sample" for label, module in engines))
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("directory", type=Path, help="where the captured calls are (or go, with --capture)")
    parser.add_argument("--capture", action="store_true", help="render one S2 frame and keep its calls")
    parser.add_argument("--first", type=int, default=150, help="the first call kept (default 150)")
    parser.add_argument("--count", type=int, default=300, help="calls kept (default 300)")
    parser.add_argument("--repeats", type=int, default=3, help="timed replays (default 3)")
    parser.add_argument("--baseline", type=Path, help="another fdrender/renderer/kernels.py to time beside")
    args = parser.parse_args()
    if args.capture:
        capture(args.directory, args.first, args.count)
    else:
        replay(args.directory, args.repeats, args.baseline)
