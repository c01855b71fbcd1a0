"""transfer_function.integration = "auto": whether a scene's composite frames classify by points or by pre-integrated
segments, decided by compositing both on sample rays through the scene's own data, against a finer reference.

Pre-integration composites each segment exactly for a scalar that is linear between two samples. Its error is then
what the scalar's curvature leaves, where the point rule's is mostly what a sharp transfer function does between
samples. Which is the larger depends on the data and not only on the transfer function. On band-limited blobs
under a narrow peak, pre-integration was 15-40x more accurate at every sampling distance. On rho_ml at 41^3 and on
the CT head, whose values change on the scale of a voxel, it was no more accurate, at up to 1.7x the frame's time
(docs/preintegration.md). So "auto" measures it on the scene. It takes rays along the three axes through a grid
of the data's voxels. On those rays the frame's band-limited interpolant is exact: the 1-D trigonometric
interpolant of the padded data's line. Each ray is composited three ways: point-sampled and pre-integrated at the
frame's sampling distance, and point-sampled REFINE times finer as the reference.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fdrender.renderer import final_rays, fourier, modes, spectrum, view
from fdrender.scene import TransferFunction

# Before any measuring: the point rule is kept where the transfer function's steepest slope (per unit value) times
# the data's steepest gradient (value per voxel unit) times the sampling distance, the change of classified
# opacity or colour per sample where the data is steepest, is at most this. On the blobs the point rule's
# classification error was measured 0.034 kappa^2 (relative RMS), 1.4e-3 here.
SHARP_ABOVE = 0.2
# Sample rays per axis: LINES x LINES through an even grid of the data's voxels.
LINES = 24
# The reference's samples per frame sample. The point rule's error falls as the step squared: the reference is
# REFINE^2 = 16 times closer than the point rule at the frame's step, enough to see a gain of GAIN.
REFINE = 4
# Pre-integrate where it is at least GAIN times more accurate on the sample rays than the point rule, and the point
# rule's own error (relative RMS over premultiplied RGBA) is above FLOOR: pre-integration costs ~10x a visible
# sample's compositing.
GAIN = 2.0
FLOOR = 1e-3


def choose(prepared, tf: TransferFunction, distance: float) -> str:
    """"point" or "preintegrated" for frames of `tf` at sampling distance `distance` (voxel units) through the
    prepared data (see the module); kept while the data lives."""
    if final_rays.sharpness(tf) * final_rays.data_gradient(prepared) * distance <= SHARP_ABOVE:
        return "point"
    point, segments = sample_ray_errors(prepared, tf, distance)
    return "preintegrated" if point > FLOOR and segments * GAIN < point else "point"


def sample_ray_errors(prepared, tf: TransferFunction, distance: float) -> tuple[float, float]:
    """(point rule's, pre-integration's) relative RMS error over the sample rays' premultiplied RGBA, against the
    point rule REFINE times finer (0 where no ray shows anything)."""
    key = (tf.points, tf.colormap, float(distance), prepared.spacing)
    return spectrum.kept(prepared.spectrum, "integration errors", key,
                         lambda: _sample_ray_errors(prepared, tf, distance))


def _sample_ray_errors(prepared, tf: TransferFunction, distance: float) -> tuple[float, float]:
    data = prepared.spectrum
    unit = view.voxel_unit(prepared.spacing)
    lines = axis_rays(final_rays.sample_runs(prepared), data.padded_shape, data.offset, data.shape)
    steps = [distance * unit / float(prepared.spacing[2 - axis]) for axis in range(3)]  # a sampling distance
    firsts = list(data.offset)
    counts = [n - 1 for n in data.shape]  # each ray's extent in voxels
    rgba = {}
    for name, integration, refine in (("point", "point", 1), ("preintegrated", "preintegrated", 1),
                                      ("reference", "point", REFINE)):
        # all three axes' rays in one window, step by step; a ray past its axis's end repeats its last value on no
        # path (alpha 0 by either rule)
        columns = []
        for line, step, first, count in zip(lines, steps, firsts, counts, strict=True):
            positions = first + np.arange(int(count / (step / refine)) + 1) * (step / refine)
            columns.append(fourier.sinc_matrix(line.shape[0], positions, np.float64) @ line)
        length = max(c.shape[0] for c in columns)
        values = np.concatenate([np.pad(c, ((0, length - c.shape[0]), (0, 0)), mode="edge") for c in columns], axis=1)
        weights = np.concatenate([np.broadcast_to(np.arange(length)[:, None] < c.shape[0], (length, c.shape[1]))
                                  for c in columns], axis=1).astype(np.float64)
        rgba[name] = _composited(values, weights, replace(tf, integration=integration), distance / refine)
    reference = rgba["reference"]
    scale = float(np.sqrt(np.mean(reference**2)))
    if scale == 0:
        return 0.0, 0.0
    return (float(np.sqrt(np.mean((rgba["point"] - reference) ** 2))) / scale,
            float(np.sqrt(np.mean((rgba["preintegrated"] - reference) ** 2))) / scale)


def axis_rays(runs, padded_shape, offset, shape) -> list[np.ndarray]:
    """Per array axis (z, y, x), the padded samples' whole lines along it through LINES x LINES voxels evenly
    spread over the original voxels (`offset`, `shape` of them in the padded grid): (padded length along the axis,
    rays), gathered from `runs` of z planes ((start, values) in order, final_rays.sample_runs) as they come."""
    picks = [np.unique(np.linspace(offset[a], offset[a] + shape[a] - 1, LINES).round().astype(int)) for a in range(3)]
    along_z = np.empty((padded_shape[0], len(picks[1]), len(picks[2])))
    along_y = np.empty((len(picks[0]), padded_shape[1], len(picks[2])))
    along_x = np.empty((len(picks[0]), len(picks[1]), padded_shape[2]))
    for start, values in runs:
        along_z[start:start + values.shape[0]] = values[:, picks[1]][:, :, picks[2]]
        here = (picks[0] >= start) & (picks[0] < start + values.shape[0])  # the picked z planes in this run
        planes = values[picks[0][here] - start]
        along_y[here] = planes[:, :, picks[2]]
        along_x[here] = planes[:, picks[1], :]
    # the rays in the order of the two other axes' picks, the first's outer
    return [along_z.reshape(padded_shape[0], -1), np.moveaxis(along_y, 1, 0).reshape(padded_shape[1], -1),
            np.moveaxis(along_x, 2, 0).reshape(padded_shape[2], -1)]


def _composited(values: np.ndarray, weights: np.ndarray, tf: TransferFunction, distance: float) -> np.ndarray:
    """(4, rays) premultiplied RGBA of rays whose samples, `distance` voxel units apart, are values (steps, rays),
    each standing for `weights` of its distance: the composite mode's own compositing (compiled kernels), a step
    a window."""
    acc = modes.new_accumulator("composite", (1, values.shape[1]), np.dtype(np.float64), distance, tf, compiled=True)
    for row, weight in zip(values, weights, strict=True):
        modes.accumulate(acc, row[None], slice(None), slice(None), weight[None])
    return modes.finish(acc)[:, 0]
