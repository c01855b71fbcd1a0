"""render.mode = "composite": emission-absorption front to back with the transfer function (and shading)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fdrender.errors import SceneError
from fdrender.renderer import final_rays, methods, modes, optics
from fdrender.renderer import integration as integration_rule
from fdrender.scene import Scene

# Below this transmittance (2^-24, float32's resolution next to 1) a ray is opaque.
_OPAQUE = 2.0**-24


def integration(prepared, scene: Scene) -> str:
    """The frame's transfer_function.integration, "auto" resolved (renderer/integration.py): "preintegrated" where
    it is measured to be the more accurate on the scene's data, else "point"; "point" wherever the opacity is
    gradient-weighted (no table of the scalar holds it) or the mode does not composite."""
    tf = scene.transfer_function
    if tf.integration != "auto":
        return tf.integration
    if scene.render.mode != "composite" or tf.gradient_weight is not None or len(tf.points) < 2:
        return "point"
    # classic shear-warp samples the voxel slices, a voxel apart along k, whatever render.sampling_distance says
    distance = 1.0 if methods.get(scene.render.method).voxel_slices else float(scene.render.sampling_distance)
    return integration_rule.choose(prepared, tf, distance)


def with_integration(prepared, scene: Scene) -> Scene:
    """The scene with its transfer function's integration resolved for this frame (see integration)."""
    chosen = integration(prepared, scene)
    if chosen == scene.transfer_function.integration:
        return scene
    return replace(scene, transfer_function=replace(scene.transfer_function, integration=chosen))


@modes.register
class Composite(modes.Mode):
    name = "composite"
    summary = "emission-absorption with the transfer function, shaded when render.shading; premultiplied RGBA"
    position = 1
    channels = 4
    premultiplied = True

    def needs_gradients(self, scene: Scene) -> bool:
        return scene.render.shading or scene.transfer_function.gradient_weight is not None

    def needs_lights(self, scene: Scene) -> bool:
        return scene.render.shading

    def start(self, acc, shape, dtype) -> None:
        acc.color = np.zeros((3,) + shape, dtype=dtype)
        acc.transmittance = np.ones(shape, dtype=dtype)
        if acc.tf.integration == "preintegrated":  # each ray's previous sample: the front of its next segment
            if acc.tf.gradient_weight is not None:  # as parse_scene refuses it, for scenes built in Python
                raise SceneError('transfer_function.integration: preintegrated cannot weigh opacity by the gradient '
                                 '(got "preintegrated"; expected integration = "point" with gradient_weight, or no '
                                 'gradient_weight)')
            acc.value = np.full(shape, np.nan, dtype=dtype)
            if acc.lights is not None:
                acc.gradient = np.zeros((3,) + shape, dtype=dtype)

    def bracket(self, acc, prepared, scene: Scene, plan) -> None:
        """Composite on each final pixel's own ray where the transfer function is sharp against the data and the
        image's rate (renderer/final_rays.py); else into the intermediate image, warped."""
        if final_rays.chosen(prepared, scene, plan):
            acc.bracket = final_rays.start(acc, prepared, scene, plan, self.needs_gradients(scene))

    def on_final_rays(self, intermediate, rows, cols, filter, prepared, scene: Scene, plan) -> np.ndarray:
        if final_rays.chosen(prepared, scene, plan):  # composited on the final rays already
            return intermediate
        return self.warp(intermediate, rows, cols, filter)

    def accumulate(self, acc, values, rows, cols, path, gradient, k) -> None:
        if acc.bracket is not None:
            final_rays.accumulate(acc.bracket, values, rows, cols, gradient, k)
            return
        if acc.tf.integration == "preintegrated":
            _composite_segments(acc, values, gradient, rows, cols, path)
            return
        if acc.tf.gradient_weight is None:
            _composite_table(acc, values, gradient, rows, cols, path)
            return
        if modes.kernels_pay(acc, values.size):
            _composite_compiled(acc, values, gradient, rows, cols, path)
            return
        color, opacity = optics.classify(values, acc.tf)
        if acc.tf.gradient_weight is not None:
            lo, hi = acc.tf.gradient_weight
            magnitude = np.sqrt(np.sum(gradient**2, axis=0)) * acc.voxel_unit  # value per voxel unit
            opacity = opacity * np.clip((magnitude - lo) / (hi - lo), 0, 1).astype(opacity.dtype)
        if acc.lights is not None:
            color = optics.shade(color, gradient, acc.lights)
        alpha = optics.corrected_opacity(opacity, path)
        transmittance = acc.transmittance[rows, cols]
        acc.color[:, rows, cols] += color * (transmittance * alpha)
        transmittance *= 1 - alpha
        transmittance[transmittance < optics.TRANSMITTANCE_FLOOR] = 0

    def finished(self, acc, region) -> bool:
        """Every ray is opaque: what lies behind adds less than float32 resolves."""
        if acc.bracket is not None:
            return final_rays.finished(acc.bracket, _OPAQUE)
        transmittance = acc.transmittance[region]
        return transmittance.size == 0 or float(transmittance.max()) < _OPAQUE

    def finish(self, acc) -> np.ndarray:
        """Premultiplied RGBA (4, ...); on the final rays, the final image's."""
        if acc.bracket is not None:
            return final_rays.finish(acc.bracket)
        return np.concatenate([acc.color, (1 - acc.transmittance)[None]])

    def rgba(self, channels, coverage, background) -> np.ndarray:
        """Premultiplied RGBA (alpha in [0, 1], colour in [0, alpha], as the warp filter may overshoot) over
        the premultiplied background."""
        rgba = np.zeros(channels.shape[1:] + (4,), dtype=np.float32)
        alpha = np.clip(channels[3], 0, 1)
        rgba[..., 3] = alpha
        rgba[..., :3] = np.clip(np.moveaxis(channels[:3], 0, -1), 0, alpha[..., None])
        if background is None:  # the default: transparent (a PNG writer puts its own default under it)
            return rgba
        back = np.asarray(background, dtype=np.float32)
        rgba += (1 - rgba[..., 3:4]) * np.append(back[:3] * back[3], back[3])
        return rgba


def _composite_table(acc: modes.Accumulator, values, gradient, rows: slice, cols: slice, path) -> None:
    """The point rule through the frame's classification table (optics.classify_table: colour to rounding, opacity
    within optics.CLASSIFICATION_TOLERANCE of np.interp and the opacity correction): in numpy until the kernels pay
    (modes.kernels_pay), then in one compiled pass per window (kernels.composite_table: the same bits unshaded;
    shaded, numpy's normals go through BLAS, the kernel's through scalar products, within float64 rounding)."""
    table = optics.classification_table(acc.tf, values.dtype.type(acc.sampling_distance))
    if modes.kernels_pay(acc, values.size):
        _composite_table_compiled(acc, values, gradient, rows, cols, path, table)
        return
    color, alpha = optics.classify_table(values, path, table)
    if acc.lights is not None:
        color = optics.shade(color, gradient, acc.lights)
    transmittance = acc.transmittance[rows, cols]
    acc.color[:, rows, cols] += color * (transmittance * alpha)
    transmittance *= 1 - alpha
    transmittance[transmittance < optics.TRANSMITTANCE_FLOOR] = 0


def _composite_table_compiled(acc: modes.Accumulator, values, gradient, rows: slice, cols: slice, path,
                              table: optics.ClassificationTable) -> None:
    kernels, dtype = modes.compiled_kernels(), values.dtype.type
    # the window as it comes, mostly a view of the zoomed slice: the kernels read its rows where they lie (a copy
    # cost S1's compositing thread 0.03 s a frame)
    values = values if values.strides[-1] == values.itemsize else np.ascontiguousarray(values)
    uniform = np.ndim(path) == 0
    path = np.asarray(path, dtype=values.dtype).reshape(1, 1) if uniform else np.ascontiguousarray(path)
    top, left = rows.indices(acc.transmittance.shape[0])[0], cols.indices(acc.transmittance.shape[1])[0]
    arguments = (acc.color, acc.transmittance, top, left, values, path, uniform, table.lo, table.scale, table.path,
                 table.nodes.reshape(-1), table.beta, table.log2, table.exp2, table.visible_lo,
                 table.visible_hi, dtype(optics.TRANSMITTANCE_FLOOR))
    lights = acc.lights
    pieces = modes.row_halves(values.shape[0])

    def rows_of(piece: slice, *shaded) -> tuple:  # the arguments for the window's rows `piece`
        return (*arguments[:2], top + piece.start, left, values[piece], path if uniform else path[piece],
                *arguments[6:], *shaded)

    if lights is None:
        modes.in_parts(*(lambda piece=piece: kernels.composite_table(*rows_of(piece)) for piece in pieces))
        return
    gradient = np.ascontiguousarray(gradient)
    flat_below = _flat_below(acc, gradient)
    shininess = float(lights.shininess)
    with np.errstate(divide="ignore"):
        zero_glint = np.power(0.0, shininess)  # a surface facing away from the halfway vector, as numpy has it
    lighting = (flat_below, lights.eye, lights.directions, lights.colors, lights.halfway, float(lights.ambient),
                float(lights.diffuse), float(lights.specular), shininess,
                shininess.is_integer() and 0 <= shininess <= 2**16, float(zero_glint))
    modes.in_parts(*(lambda piece=piece: kernels.composite_table_shaded(*rows_of(piece, gradient[:, piece], *lighting))
                     for piece in pieces))


def _flat_below(acc: modes.Accumulator, gradient) -> float:
    """The |gradient| below which the compiled shading takes a sample as flat, as optics.shade decides it: from the
    window's largest norm, the gradients' maker's where it had it (modes.accumulate's largest)."""
    largest = modes.compiled_kernels().largest_gradient(gradient) if acc.largest is None else acc.largest
    return 1e-12 * max(float(largest), 1e-300)


def _composite_segments(acc: modes.Accumulator, values, gradient, rows: slice, cols: slice, path) -> None:
    """Pre-integrated compositing (optics.classify_segments): each sample adds the segment from the ray's
    previous sample to it, of the length the sample stands for (`path`: the sampling distance inside the
    box, less where the ray enters or leaves it), so that the segments' lengths add up to the point rule's
    and a constant field composites exactly as it does. A ray's first sample has no previous one, nor has the
    first after a crop box's or clip plane's cut: its segment is constant.

    Shaded, the segment's colour is lit with the normal at its middle: the mean of its two ends' gradients
    (the gradient varies linearly along the segment as the scalar does).

    In one compiled pass (kernels.composite_segments) unless acc.compiled is False (numpy's formulas, its
    reference): always, not once it pays (kernels_pay), because the two agree to a tolerance, not to the bit,
    and a frame must not depend on what its process rendered before.
    """
    if acc.compiled is not False:
        _composite_segments_compiled(acc, values, gradient, rows, cols, path)
        return
    previous = acc.value[rows, cols]
    front = np.where(np.isnan(previous), values, previous)
    color, alpha = optics.classify_segments(front, values, path, acc.tf, acc.sampling_distance)
    if acc.lights is not None:
        first = np.isnan(previous)
        before = acc.gradient[:, rows, cols]
        middle = np.where(first, gradient, (before + gradient) / 2)
        color = optics.shade(color, middle, acc.lights)
        acc.gradient[:, rows, cols] = gradient
    transmittance = acc.transmittance[rows, cols]
    acc.color[:, rows, cols] += color * (transmittance * alpha)
    transmittance *= 1 - alpha
    transmittance[transmittance < optics.TRANSMITTANCE_FLOOR] = 0
    if acc.cut and np.ndim(path):  # a sample off its ray's kept segment is no front: the next one starts it
        values = np.where(path > 0, values, values.dtype.type(np.nan))
    acc.value[rows, cols] = values


def _composite_segments_compiled(acc: modes.Accumulator, values, gradient, rows: slice, cols: slice, path) -> None:
    """_composite_segments through kernels.composite_segments: classification, shading and blend in one pass."""
    tf, dtype = acc.tf, values.dtype.type
    xs, table, slopes = optics.tf_tables(tf)
    extinction = optics.extinction(tf)
    segments = optics.segment_table(tf, acc.sampling_distance)
    if segments is None:  # one value: every segment is constant
        lo, hi, runs, run_slopes, fine_step = 0.0, 1.0, np.zeros((2, 7)), np.zeros((2, 7)), 0.0
        correction = np.zeros((3, 0, 0))
    else:
        thin = segments.emission
        lo, hi, runs, run_slopes, fine_step = thin.lo, thin.hi, thin.runs, thin.slopes, thin.fine_step
        correction = segments.correction
    values = np.ascontiguousarray(values)
    uniform = np.ndim(path) == 0
    path = np.asarray(path, dtype=values.dtype).reshape(1, 1) if uniform else np.ascontiguousarray(path)
    top, left = rows.indices(acc.transmittance.shape[0])[0], cols.indices(acc.transmittance.shape[1])[0]
    visible_lo, visible_hi = final_rays.visible_range(tf)
    lights = acc.lights
    if lights is None:
        gradient, state, shininess, zero_glint = values[None], acc.value[None], 1.0, 0.0
        eye, directions, colors, halfway, ambient, diffuse, specular = (
            np.zeros(3), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), 0.0, 0.0, 0.0)
    else:
        gradient, state, shininess = np.ascontiguousarray(gradient), acc.gradient, float(lights.shininess)
        with np.errstate(divide="ignore"):
            zero_glint = float(np.power(0.0, shininess))  # a surface facing away from the halfway vector, as numpy's
        eye, directions, colors, halfway = lights.eye, lights.directions, lights.colors, lights.halfway
        ambient, diffuse, specular = float(lights.ambient), float(lights.diffuse), float(lights.specular)
    modes.compiled_kernels().composite_segments(
        acc.color, acc.transmittance, acc.value, state, top, left, values, path, uniform, bool(acc.cut), gradient,
        lights is not None, xs, table, slopes, extinction.beta, extinction.cumulative, optics.short_segment(xs), lo,
        hi, runs, run_slopes, fine_step, correction, visible_lo, visible_hi, dtype(optics.TRANSMITTANCE_FLOOR), eye,
        directions, colors, halfway, ambient, diffuse, specular, shininess,
        shininess.is_integer() and 0 <= shininess <= 2**16, zero_glint)


def _composite_compiled(acc: modes.Accumulator, values, gradient, rows: slice, cols: slice, path) -> None:
    """The composite mode with gradient-weighted opacity (no table of the value holds it), in three passes over the
    window: the opacity (compiled), its correction (numpy's SIMD log1p and expm1, ~15x faster than scalar ones)
    and the blend (compiled; shaded where lit): numpy's bits."""
    kernels, dtype = modes.compiled_kernels(), values.dtype.type
    values = np.ascontiguousarray(values)
    tables = optics.tf_tables(acc.tf)
    weighted, lights = acc.tf.gradient_weight is not None, acc.lights
    # the gradient keeps its type (float64 beside float32 values, where the spacing is a numpy float64),
    # and the weight is computed in it, as numpy's promotion has it
    gradient = np.ascontiguousarray(gradient) if weighted or lights is not None else values[None]
    lo, hi = acc.tf.gradient_weight if weighted else (0.0, 1.0)
    in_gradient = gradient.dtype.type
    opacity = np.empty_like(values)
    kernels.opacity(values, *tables, gradient, weighted, in_gradient(lo), in_gradient(hi - lo),
                    in_gradient(acc.voxel_unit), opacity)
    alpha = optics.corrected_opacity(opacity, path)
    top, left = rows.indices(acc.transmittance.shape[0])[0], cols.indices(acc.transmittance.shape[1])[0]
    if lights is None:
        kernels.blend(acc.color, acc.transmittance, top, left, values, alpha, *tables, dtype(optics.TRANSMITTANCE_FLOOR))
        return
    flat_below = _flat_below(acc, gradient)
    shininess = float(lights.shininess)
    with np.errstate(divide="ignore"):
        zero_glint = np.power(0.0, shininess)  # a surface facing away from the halfway vector, as numpy has it
    kernels.blend_shaded(acc.color, acc.transmittance, top, left, values, alpha, *tables,
                         dtype(optics.TRANSMITTANCE_FLOOR), gradient, flat_below, lights.eye, lights.directions,
                         lights.colors, lights.halfway, float(lights.ambient), float(lights.diffuse),
                         float(lights.specular), shininess, shininess.is_integer() and 0 <= shininess <= 2**16,
                         float(zero_glint))
