"""The shading-gradient chart: mean normal error against frame cost for each render.gradients option.

Gaussian blobs (band-limited to float precision at these widths) are rendered shaded; every sample handed to the
compositing is compared with the blobs' analytic gradient at its own position (the angle between the two
gradients), weighted by the transfer function's opacity at the analytic value, so only samples that show count.
The frame cost is a separate, uninstrumented frame of each option, with its inverse 2D FFT calls counted.

    .venv/bin/python bench/gradients.py            # writes bench/results/gradients.csv and gradients.png
    .venv/bin/python bench/gradients.py --chart    # the PNG again from the CSV
    .venv/bin/python bench/gradients.py --s2       # bench/speed.py's S2 frame with each option, in one process

The chart's cost axis is the frame's inverse 2D FFT calls, a count; the CSV has the seconds beside it, which on a
shared machine are noisier than the differences between the options.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import RESULTS

from fdrender.backend import fft
from fdrender.renderer import fourier, gradients, modes, pipeline
from fdrender.run.prepare import prepare
from fdrender.scene import (
    CameraSpec,
    LightingSpec,
    RenderSpec,
    Scene,
    TFPoint,
    TransferFunction,
    VolumeSpec,
)
from fdrender.verify.reference import GaussianBlobs

# (label, render.gradients, difference half-width p)
OPTIONS = [("spectral", "spectral", None), ("slice p=4", "slice", 4), ("differences p=2", "differences", 2),
           ("differences p=4", "differences", 4), ("differences p=6", "differences", 6)]
N = 96
# two fields: blobs 1.2-1.8 voxels wide (their spectrum below 1e-3 of its peak at the voxels' Nyquist: about the
# sharpest data a volume holds without aliasing) and 4-6 wide (smooth; make bench's S2 has 10-25)
FIELDS = {"sharp (sigma 1.2-1.8)": 1.2, "soft (sigma 4-6)": 4.0}
# every EVERY-th slice's samples are compared (the analytic field at every sample would cost more than the chart)
EVERY = 3
TF = TransferFunction(points=(TFPoint(0.1, (0.2, 0.4, 1.0), 0.0), TFPoint(0.5, (1.0, 0.8, 0.5), 0.05),
                              TFPoint(0.9, (1.0, 0.3, 0.1), 0.0)))
CASES = [("zoom 2, sampling 0.5", 2.0, 0.5), ("zoom 1, sampling 0.5", 1.0, 0.5), ("zoom 2, sampling 1", 2.0, 1.0)]


def blobs(sigma: float) -> GaussianBlobs:
    rng = np.random.default_rng(3)
    return GaussianBlobs(tuple((tuple(rng.uniform(-0.3 * N, 0.3 * N, 3)), sigma * rng.uniform(1, 1.5),
                                rng.uniform(0.6, 1.0)) for _ in range(16)))


def scene_for(option: str, zoom: float, distance: float) -> tuple[Scene, CameraSpec]:
    scene = Scene(volume=VolumeSpec(shape=(N, N, N)), transfer_function=TF, lighting=LightingSpec(),
                  render=RenderSpec(sampling_distance=distance, shading=True, gradients=option))
    return scene, CameraSpec(azimuth=30, elevation=20, zoom=zoom, size=(int(N * zoom), int(N * zoom)))


@contextmanager
def half_width(p: int | None):
    saved = gradients.HALF_WIDTH
    gradients.HALF_WIDTH = saved if p is None else p
    try:
        yield
    finally:
        gradients.HALF_WIDTH = saved


def normal_error(prepared, scene: Scene, camera: CameraSpec, field: GaussianBlobs) -> float:
    """Opacity-weighted mean angle (degrees) between the composited samples' gradients and the analytic one."""
    plans, sums = [], [0.0, 0.0]
    plan_view, accumulate = pipeline.plan_view, modes.accumulate
    xs, opacity = np.array([p.value for p in TF.points]), np.array([p.opacity for p in TF.points])
    centre = (np.array([N, N, N], dtype=np.float64) - 1) / 2

    def planned(*args, **kwargs):
        plans.append(plan_view(*args, **kwargs))
        return plans[-1]

    calls = [0]

    def compared(acc, values, rows, cols, weights, gradient=None, k=0.0, largest=None, path=None):
        calls[0] += 1
        if calls[0] % EVERY:
            return accumulate(acc, values, rows, cols, weights, gradient, k, largest, path)
        plan = plans[-1]
        fact, (grid_i, grid_j) = plan.fact, plan.grids
        gi = np.arange(rows.start, rows.stop)
        gj = np.arange(cols.start, cols.stop)
        point = np.empty((len(gi), len(gj), 3))
        point[..., fact.i] = (grid_i.start + gi * grid_i.delta + fact.slope[0] * (k - plan.k_ref))[:, None]
        point[..., fact.j] = (grid_j.start + gj * grid_j.delta + fact.slope[1] * (k - plan.k_ref))[None, :]
        point[..., fact.k] = k
        world = point - centre  # spacing 1
        # the ray's share of the cell: the weights, or the path the pipeline made of them (a constant multiple)
        share = weights if path is None else path
        weight = np.interp(field.value(world), xs, opacity) * np.broadcast_to(share, values.shape)
        if weight.any():
            exact = field.gradient(world)
            got = np.moveaxis(np.asarray(gradient, dtype=np.float64), 0, -1)
            cos = np.sum(exact * got, axis=-1) / np.maximum(np.linalg.norm(exact, axis=-1) * np.linalg.norm(got, axis=-1), 1e-300)
            angle = np.degrees(np.arccos(np.clip(cos, -1, 1)))
            sums[0] += float(np.sum(weight * angle))
            sums[1] += float(np.sum(weight))
        return accumulate(acc, values, rows, cols, weights, gradient, k, largest, path)

    pipeline.plan_view, modes.accumulate = planned, compared
    try:
        pipeline.render_frame(prepared, scene, camera)
    finally:
        pipeline.plan_view, modes.accumulate = plan_view, accumulate
    return sums[0] / sums[1]


def cost(prepared, scene: Scene, camera: CameraSpec) -> tuple[float, int, int]:
    """(seconds of a frame, the fastest of three after a warm-up, inverse 2D FFT calls, resampling calls along k)."""
    counts = [0, 0]
    irfft2, resample = fft.irfft2, fourier.fourier_resample_axis

    def counted_fft(*args, **kwargs):
        counts[0] += 1
        return irfft2(*args, **kwargs)

    def counted_resample(*args, **kwargs):
        counts[1] += 1
        return resample(*args, **kwargs)

    pipeline.render_frame(prepared, scene, camera)
    fft.irfft2, fourier.fourier_resample_axis = counted_fft, counted_resample
    try:
        started = time.perf_counter()
        pipeline.render_frame(prepared, scene, camera)
        seconds = time.perf_counter() - started
    finally:
        fft.irfft2, fourier.fourier_resample_axis = irfft2, resample
    for _ in range(2):
        started = time.perf_counter()
        pipeline.render_frame(prepared, scene, camera)
        seconds = min(seconds, time.perf_counter() - started)
    return seconds, counts[0], counts[1]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--chart", action="store_true", help="only draw the PNG from the CSV")
    parser.add_argument("--s2", action="store_true", help="S2 (bench/speed.py) with each option, back to back")
    args = parser.parse_args(argv)
    if args.s2:
        s2()
        return
    if args.chart:
        with open(args.out / "gradients.csv", newline="") as table:
            chart(list(csv.DictReader(table)), args.out / "gradients.png")
        return
    rows = []
    for field_name, sigma in FIELDS.items():
        field = blobs(sigma)
        volume = field.sample((N, N, N), (1.0, 1.0, 1.0))
        for case, zoom, distance in CASES:
            for label, option, p in OPTIONS:
                scene, camera = scene_for(option, zoom, distance)
                prepared = prepare(scene, volume)
                with half_width(p):
                    error = normal_error(prepared, scene, camera, field)
                    seconds, ffts, resamples = cost(prepared, scene, camera)
                rows.append({"field": field_name, "case": case, "option": label, "normal_error_deg": f"{error:.4g}",
                             "frame_s": f"{seconds:.3f}", "irfft2_calls": ffts, "k_resample_calls": resamples})
                print(rows[-1], flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "gradients.csv", "w", newline="") as out:
        writer = csv.DictWriter(out, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    chart(rows, args.out / "gradients.png")


def s2(options=("spectral", "slice", "differences")) -> None:
    """bench/speed.py's S2, one orbit frame after the first, with each option in turn in this process: the frame,
    its inverse FFT calls and stage split (printed as JSON lines)."""
    import json
    import tempfile

    import speed

    spec, original = speed.SCENES["S2"], speed.SpeedScene.scene
    try:
        with tempfile.TemporaryDirectory(prefix="fdrender-gradients-") as work:
            for option in options:
                def scene(self, size=None, option=option):
                    base = original(self, size)
                    return replace(base, render=replace(base.render, gradients=option))

                speed.SpeedScene.scene = scene
                measured = speed.measure_fdrender(spec, 1, Path(work))
                print(json.dumps({"option": option, "first": round(measured["first"], 3),
                                  "frame": round(measured["frames"][0], 3), "fft_calls": measured["fft_calls"][0],
                                  "compositing_cpu": round(measured["compositing_cpu"][0], 3),
                                  "stages": {k: round(v, 3) for k, v in measured["stages"][0].items()}}), flush=True)
    finally:
        speed.SpeedScene.scene = original


def chart(rows, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(CASES), figsize=(5 * len(CASES), 4.2), sharey=True)
    markers = dict(zip([o[0] for o in OPTIONS], "osv^D", strict=True))
    for ax, (case, _, _) in zip(axes, CASES, strict=True):
        for field_name, color in zip(FIELDS, ("C3", "C0"), strict=True):
            for row in (r for r in rows if r["case"] == case and r["field"] == field_name):
                ax.scatter(int(row["irfft2_calls"]) * (1.03 if "p=6" in row["option"] else 1),
                           float(row["normal_error_deg"]), color=color, marker=markers[row["option"]], s=45,
                           label=f"{field_name}: {row['option']} ({row['frame_s']} s)")
        ax.set_yscale("log")
        ax.set_xscale("log")
        ax.set_xlabel("inverse 2D FFT calls per frame (batches of 8 slices)")
        ax.set_title(f"{N}³ blobs, {case}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    axes[0].set_ylabel("mean normal error (degrees, opacity-weighted)")
    fig.suptitle("Shading gradients: normal error against the frame's inverse FFTs (render.gradients; float32)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
