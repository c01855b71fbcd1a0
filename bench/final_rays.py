"""Warp against final rays: relative RMS of composite frames of band-limited Gaussian blobs under a triangular opacity
peak, against the converged per-pixel ray integral, with the frame composited into a warped intermediate image
(final_rays.SHARP = inf) or on each final pixel's ray (SHARP = 0), point-sampled and pre-integrated; and the rule's
measure kappa (docs/accuracy.md, "Sharp transfer functions").

    .venv/bin/python bench/final_rays.py                 # half-widths 0.02, 0.05, 0.1, 0.25 (about 3 min)
    .venv/bin/python bench/final_rays.py --half-widths 0.02
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from preintegration import BLOBS, CAMERA, SHAPE, relative_rms, scene_for

from fdrender.renderer import final_rays, pipeline
from fdrender.run.prepare import prepare
from fdrender.verify import reference

DISTANCES = (1.0, 0.5, 0.25)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--half-widths", default="0.02,0.05,0.1,0.25")
    args = parser.parse_args()
    field = reference.GaussianBlobs(BLOBS)
    volume = field.sample(SHAPE, (1.0, 1.0, 1.0)).astype(np.float32)
    print("| peak half-width | kappa | integration | on | " + " | ".join(f"sd {d:g}" for d in DISTANCES) + " | seconds |")
    print("|" + "---|" * (5 + len(DISTANCES)))
    saved = final_rays.SHARP
    try:
        for half_width in (float(h) for h in args.half_widths.split(",")):
            ref = reference.render(field, scene_for(half_width, 1.0, "point"), CAMERA, fine_distance=1 / 128).rgba
            kappa = None
            for integration in ("point", "preintegrated"):
                for sharp, label in ((math.inf, "warp"), (0.0, "final rays")):
                    final_rays.SHARP = sharp
                    errors, seconds = [], []
                    for distance in DISTANCES:
                        scene = scene_for(half_width, distance, integration)
                        prepared = prepare(scene, volume)
                        kappa = final_rays.change_per_sample(prepared, scene, pipeline.plan_view(prepared, scene, CAMERA))
                        pipeline.render_frame(prepared, scene, CAMERA)  # the tables and kernels, once
                        started = time.perf_counter()
                        frame = pipeline.render_frame(prepared, scene, CAMERA).rgba
                        seconds.append(time.perf_counter() - started)
                        errors.append(relative_rms(frame, ref))
                    print(f"| {half_width:g} | {kappa:.2f} | {integration} | {label} | "
                          + " | ".join(f"{e:.1e}" for e in errors) + " | " + ", ".join(f"{s:.2f}" for s in seconds)
                          + " |", flush=True)
    finally:
        final_rays.SHARP = saved


if __name__ == "__main__":
    main()
