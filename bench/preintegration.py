"""Point-sampled against pre-integrated classification: relative RMS of composite frames of band-limited
Gaussian blobs under a triangular opacity peak, against the converged per-pixel ray integral.

Two measurements per (peak half-width, sampling distance, integration):
  rays   the exact field sampled along each pixel's own ray, every sampling distance, and composited by
         fdrender.renderer.optics (point: classify + corrected_opacity at each step's midpoint;
         pre-integrated: classify_segments on each step's two ends): the classification error alone.
  frame  fdrender's frame of the sampled volume (fourier, render.warp_oversampling 1, the default, and 4):
         everything, the resampling and the final warp included.
The reference is fdrender.verify.reference.render(quadrature="converged") at fine_distance REFERENCE_FINE;
its own error is bounded by its difference from the same at twice the step (printed).

    .venv/bin/python bench/preintegration.py            # the table in docs/preintegration.md
    .venv/bin/python bench/preintegration.py --quick    # fewer pixels and a coarser reference, ~1 min
    .venv/bin/python bench/preintegration.py --costs    # ns per sample of compositing, point and segments
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from fdrender.renderer import optics, pipeline, view
from fdrender.run.prepare import prepare
from fdrender.scene import (
    CameraSpec,
    RenderSpec,
    Scene,
    TFPoint,
    TransferFunction,
    VolumeSpec,
)
from fdrender.verify import reference

SHAPE = (48, 48, 48)
# Band-limited: sigma >= 4 voxels puts the spectrum at Nyquist below exp(-(pi 4)^2 / 2) ~ 1e-34.
BLOBS = (((-6.0, 3.0, -2.0), 7.0, 0.9), ((8.0, -5.0, 4.0), 5.0, 0.7), ((0.0, 9.0, 7.0), 4.0, 0.6),
         ((-3.0, -9.0, 5.0), 6.0, 0.8))
PEAK = 0.5  # the opacity peak's value
PEAK_OPACITY = 0.5  # per voxel unit
HALF_WIDTHS = (0.02, 0.05)
DISTANCES = (1.0, 0.5, 0.25, 0.125)
CAMERA = CameraSpec(azimuth=30, elevation=20, zoom=1.5, size=(72, 72))
REFERENCE_FINE = 1 / 256


def transfer_function(half_width: float, integration: str) -> TransferFunction:
    """A triangular opacity peak of `half_width` at PEAK whose colour changes across it (red, white, blue), so
    the pre-integrated colour table matters, not only its opacity."""
    return TransferFunction(points=(
        TFPoint(0.0, (1.0, 0.2, 0.1), 0.0),
        TFPoint(PEAK - half_width, (1.0, 0.2, 0.1), 0.0),
        TFPoint(PEAK, (1.0, 1.0, 1.0), PEAK_OPACITY),
        TFPoint(PEAK + half_width, (0.1, 0.3, 1.0), 0.0),
        TFPoint(1.0, (0.1, 0.3, 1.0), 0.0)), integration=integration)


OVERSAMPLING = (1.0, 4.0)


def scene_for(half_width: float, distance: float, integration: str, oversampling: float = 1.0) -> Scene:
    return Scene(volume=VolumeSpec(shape=SHAPE),
                 render=RenderSpec(sampling_distance=distance, warp_oversampling=oversampling),
                 transfer_function=transfer_function(half_width, integration))


def relative_rms(frame: np.ndarray, ref: np.ndarray) -> float:
    """RMS over every pixel's premultiplied R, G, B, A of the difference, over the RMS of the reference's."""
    return float(np.sqrt(np.mean((frame - ref) ** 2)) / np.sqrt(np.mean(ref**2)))


def march(field, scene: Scene, camera: CameraSpec, integration: str) -> np.ndarray:
    """(H, W, 4) premultiplied RGBA of the exact field along each pixel's ray: steps of the sampling distance
    from where the ray enters the box (the last one shorter), each classified by `integration`."""
    spacing = (1.0, 1.0, 1.0)
    h = view.voxel_unit(spacing)
    forward = view.camera_frame(camera)[0]
    origins = view.pixel_origins(camera, camera.size, spacing).reshape(-1, 3)
    t_near, t_far = reference.box_interval(origins, forward, SHAPE, spacing)
    hit = t_near < t_far
    t_near, t_far = np.where(hit, t_near, 0.0), np.where(hit, t_far, 0.0)
    tf, distance = scene.transfer_function, scene.render.sampling_distance
    steps = math.ceil(float((t_far - t_near).max()) / (distance * h))
    color, transmittance = np.zeros((3, len(origins))), np.ones(len(origins))
    ends = np.minimum(t_near[:, None] + np.arange(steps + 1)[None, :] * distance * h, t_far[:, None])
    values = field.value(origins[:, None, :] + ends[..., None] * forward)
    for m in range(steps):
        path = (ends[:, m + 1] - ends[:, m]) / h
        if integration == "point":
            middle = field.value(origins + ((ends[:, m] + ends[:, m + 1]) / 2)[:, None] * forward)
            rgb, opacity = optics.classify(middle, tf)
            alpha = optics.corrected_opacity(opacity, path)
        else:
            rgb, alpha = optics.classify_segments(values[:, m], values[:, m + 1], path, tf, distance)
        color += rgb * (transmittance * alpha)
        transmittance *= 1 - alpha
    rgba = np.concatenate([color, (1 - transmittance)[None]])
    return np.moveaxis(rgba, 0, -1).reshape(camera.size[1], camera.size[0], 4)


def sample_costs(repeats: int = 20) -> None:
    """ns per sample of the composite mode's accumulate, point against pre-integrated, numpy against the
    kernels, on one 512 x 512 float32 window of blob-like values (the best of `repeats`)."""
    from fdrender.renderer import modes

    rng = np.random.default_rng(0)
    shape = (512, 512)
    slices = [np.clip(0.5 + 0.1 * rng.standard_normal(shape), 0, 1).astype(np.float32) for _ in range(2)]
    print("| integration | compositing | ns per sample |")
    print("|---|---|---|")
    for integration in ("point", "preintegrated"):
        tf = transfer_function(0.05, integration)
        for compiled in (False, True):
            best = np.inf
            for _ in range(repeats + 1):  # the first compiles and builds the table
                # a fresh image each time: rays not yet opaque, and each sample a segment from another value
                acc = modes.new_accumulator("composite", shape, np.dtype(np.float32), 0.5, tf, compiled=compiled)
                modes.accumulate(acc, slices[0], slice(None), slice(None), 1.0)
                started = time.perf_counter()
                modes.accumulate(acc, slices[1], slice(None), slice(None), 1.0)
                best = min(best, time.perf_counter() - started)
            print(f"| {integration} | {'compiled' if compiled else 'numpy'} | {best / slices[1].size * 1e9:.0f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a 36x36 image and a reference at 1/128")
    parser.add_argument("--costs", action="store_true", help="only the ns per sample of compositing")
    args = parser.parse_args()
    if args.costs:
        sample_costs()
        return
    camera, fine = CAMERA, REFERENCE_FINE
    if args.quick:
        camera, fine = CameraSpec(azimuth=30, elevation=20, zoom=0.75, size=(36, 36)), 1 / 128
    field = reference.GaussianBlobs(BLOBS)
    volume = field.sample(SHAPE, (1.0, 1.0, 1.0)).astype(np.float32)
    rows = []
    for half_width in HALF_WIDTHS:
        started = time.perf_counter()
        converged = reference.render(field, scene_for(half_width, 1.0, "point"), camera, fine_distance=fine).rgba
        coarser = reference.render(field, scene_for(half_width, 1.0, "point"), camera, fine_distance=2 * fine).rgba
        print(f"half-width {half_width}: reference at 1/{round(1 / fine)} differs from 1/{round(1 / fine / 2)} by "
              f"{relative_rms(coarser, converged):.1e} ({time.perf_counter() - started:.0f} s)", file=sys.stderr)
        for integration in ("point", "preintegrated"):
            marched = [relative_rms(march(field, scene_for(half_width, d, integration), camera, integration), converged)
                       for d in DISTANCES]
            rows.append((half_width, integration, "rays", marched))
            for oversampling in OVERSAMPLING:
                framed, seconds = [], []
                for distance in DISTANCES:
                    scene = scene_for(half_width, distance, integration, oversampling)
                    prepared = prepare(scene, volume)
                    pipeline.render_frame(prepared, scene, camera)  # the table and the kernels, once per process
                    started = time.perf_counter()
                    frame = pipeline.render_frame(prepared, scene, camera).rgba
                    seconds.append(time.perf_counter() - started)
                    framed.append(relative_rms(frame, converged))
                rows.append((half_width, integration, f"frame, warp_oversampling {oversampling:g}", framed))
                print(f"  {integration}, warp_oversampling {oversampling:g}: frame seconds "
                      + ", ".join(f"{s:.2f}" for s in seconds), file=sys.stderr)
    header = "| peak half-width | integration | measured | " + " | ".join(f"s = {d:g}" for d in DISTANCES) + " |"
    print(header)
    print("|" + "---|" * (3 + len(DISTANCES)))
    for half_width, integration, what, errors in rows:
        print(f"| {half_width:g} | {integration} | {what} | " + " | ".join(f"{e:.1e}" for e in errors) + " |")


if __name__ == "__main__":
    main()
