"""The optical model every mode shares: transfer functions, opacity correction, Blinn-Phong lighting."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from fdrender.scene import LightingSpec, TransferFunction

# Transmittance below this is flushed to zero: float32 denormals make compositing ~10x slower.
TRANSMITTANCE_FLOOR = 1e-30


@dataclass(frozen=True)
class Lights:
    """Blinn-Phong lighting of one frame: unit directions towards the lights, their colours, halfway
    vectors with the view direction, and the material's coefficients."""

    eye: np.ndarray  # (3,) world, towards the eye
    directions: np.ndarray  # (L, 3) world
    colors: np.ndarray  # (L, 3) colour times intensity
    halfway: np.ndarray  # (L, 3)
    ambient: float
    diffuse: float
    specular: float
    shininess: float


def frame_lights(lighting: LightingSpec, forward: np.ndarray) -> Lights:
    """The lights of a frame looking along `forward`; no lights means one white headlight."""
    eye = -np.asarray(forward, dtype=np.float64)
    if lighting.lights:
        directions = np.array([light.direction for light in lighting.lights], dtype=np.float64)
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        colors = np.array([np.multiply(light.color, light.intensity) for light in lighting.lights])
    else:
        directions, colors = eye[None, :], np.ones((1, 3))
    halfway = directions + eye
    norms = np.linalg.norm(halfway, axis=1, keepdims=True)
    halfway = np.where(norms > 1e-12, halfway / np.maximum(norms, 1e-12), eye)
    return Lights(eye=eye, directions=directions, colors=colors, halfway=halfway, ambient=lighting.ambient,
                  diffuse=lighting.diffuse, specular=lighting.specular, shininess=lighting.shininess)


def shade(color: np.ndarray, gradient: np.ndarray, lights: Lights) -> np.ndarray:
    """Blinn-Phong shading of colours (3, ...) with normals -gradient/|gradient| (3, ...).

    A volume's surfaces have no outside, so each normal is first turned towards the eye: the side we
    see is lit by the lights on its side (max(0, N.L)), not by those behind it. Where the gradient
    vanishes there is no surface to light; those samples keep their colour.
    """
    norm = np.sqrt(np.sum(gradient.astype(np.float64) ** 2, axis=0))
    flat = norm <= 1e-12 * max(float(norm.max(initial=0.0)), 1e-300)
    normal = -gradient / np.where(flat, 1.0, norm)
    normal = normal * np.where(np.tensordot(lights.eye, normal, axes=1) < 0, -1.0, 1.0)
    lit = np.full(color.shape, lights.ambient, dtype=np.float64)
    highlight = np.zeros(color.shape, dtype=np.float64)
    for direction, light, half in zip(lights.directions, lights.colors, lights.halfway, strict=True):
        facing = np.maximum(np.tensordot(direction, normal, axes=1), 0)
        lit += lights.diffuse * facing * light.reshape((3,) + (1,) * facing.ndim)
        glint = np.maximum(np.tensordot(half, normal, axes=1), 0) ** lights.shininess
        highlight += lights.specular * glint * light.reshape((3,) + (1,) * glint.ndim)
    shaded = color * lit + highlight
    return np.where(flat, color, shaded).astype(color.dtype)


def classify(values: np.ndarray, tf: TransferFunction) -> tuple[np.ndarray, np.ndarray]:
    """(colour (3, ...), opacity per voxel unit (...)) of the piecewise-linear transfer function.

    Values beyond the first or last point take that point's colour and opacity.
    """
    xs, table, _ = tf_tables(tf)
    color = np.stack([np.interp(values, xs, table[c]) for c in range(3)]).astype(values.dtype)
    return color, np.interp(values, xs, table[3]).astype(values.dtype)


def corrected_opacity(opacity: np.ndarray, path_length: float) -> np.ndarray:
    """alpha = 1 - (1 - alpha_tf)^s for a sample covering s voxel units (opacity correction); 0 where s = 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha = -np.expm1(np.log1p(-opacity) * path_length)
    # an opaque sample (alpha_tf = 1) on no path, outside the box: log1p gives -inf and -inf x 0 is NaN,
    # which the warp's prefilter would spread over the whole image; no path covers nothing
    if np.ndim(path_length) == 0:
        return np.zeros_like(alpha) if path_length == 0 else alpha
    alpha[np.broadcast_to(path_length == 0, alpha.shape)] = 0
    return alpha


def tf_tables(tf: TransferFunction) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The transfer function as np.interp sees it: values, (r, g, b, opacity) rows, and numpy's slopes
    (a last zero slope keeps the kernels' lookups in bounds)."""
    colors = [tuple(map(float, p.color)) for p in tf.points]
    if tf.colormap is not None:  # each point's colour is the map's at its place in the range, in linear light
        from fdrender.renderer import colormap  # noqa: PLC0415 - cmap: only for such transfer functions

        values = np.array([p.value for p in tf.points], dtype=np.float64)
        span = values[-1] - values[0]
        t = (values - values[0]) / span if span > 0 else np.zeros_like(values)
        colors = [tuple(map(float, c)) for c in colormap.srgb_decode(colormap.lookup(tf.colormap, t))]
    return _tables(tuple((float(p.value), *c, float(p.opacity)) for p, c in zip(tf.points, colors, strict=True)))


@lru_cache(maxsize=16)
def _tables(points: tuple[tuple[float, float, float, float, float], ...]):
    xs = np.array([p[0] for p in points])
    table = np.array([p[1:] for p in points]).T.copy()
    slopes = np.zeros_like(table)
    slopes[:, :-1] = (table[:, 1:] - table[:, :-1]) / (xs[1:] - xs[:-1])
    return xs, table, slopes


def fill_from_nearest(channels: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Channels (C, ...) with the unknown pixels taken from the nearest known one (zeros if none).

    Where no ray had a sample (mip) or a surface (iso) the value is undefined; the nearest defined one
    keeps the warp filter from blending a made-up value into the edge.
    """
    if not known.any():
        return np.zeros_like(channels)
    if known.all():
        return channels
    from scipy import ndimage  # noqa: PLC0415 - only frames with rays that saw nothing need it

    nearest = ndimage.distance_transform_edt(~known, return_distances=False, return_indices=True)
    return channels[(slice(None),) + tuple(nearest)]


# --- pre-integrated classification --------------------------------------------------------------
#
# A segment is the ray between two samples, front s_f and back s_b, the scalar linear between them, `length`
# voxel units long. With extinction sigma(x) = -ln(1 - alpha_tf(x)) per voxel unit (so that a constant
# segment's opacity is the point rule's 1 - (1 - alpha_tf)^length, docs/design.md §1), the segment's
#   opacity  alpha = 1 - exp(-length * mean sigma),  mean sigma = (S(s_b) - S(s_f)) / (s_b - s_f),
#   colour   C = length * integral_0^1 c(x(u)) sigma(x(u)) exp(-length * integral_0^u sigma(x(v)) dv) du,
# S the antiderivative of sigma, exact in closed form for the piecewise-linear alpha_tf (no table). The modes
# composite K * alpha with the transmittance, as they composite a point sample's colour; K = C / alpha is the
# mean colour of what the segment emits, weighted by what of it leaves through its front. K is not separable
# in (s_f, s_b): it is the optically thin colour dQ / dS (Q the running integral of c sigma; exact for any
# values, from 1-D integrals) plus a table, for the frame's sampling distance d, of what the segment's
# self-attenuation changes. That correction is smooth and vanishes for short segments and one colour, so a
# coarse table serves (measured on a peak of half-width 0.02: 128 nodes as good as 512).

# Table nodes per axis over the transfer function's values (the correction is bilinear between them).
PREINTEGRATION_SIZE = 128
# Each table entry composites its segment in this many equal sub-segments: each with its exact optical depth
# (from S) and its colour weighted by extinction (Emission.thin), so the only error is a sub-segment's
# self-attenuation, O(tau_sub * the colour's change across it).
_SUBSEGMENTS = 32
_FINE_STEP = 2.0**-14  # of the transfer function's span: the running integrals' grid
_TABLE_ROWS = 16  # front nodes per pass (bounds the memory: rows x N x sub-segments)
# Segments shorter than this share of the transfer function's span take sigma at their midpoint: the
# difference quotient of S loses digits there, the midpoint rule errs by (share)^2 at most.
_SHORT_SEGMENT = 1e-7
# Where alpha_tf = 1 the extinction is infinite; this bound (exp(-690) ~ 1e-300) keeps S finite and such a
# segment opaque to float64 (a constant one takes the point rule, exactly 1).
_LEAST_BETA = 1e-300


@dataclass(frozen=True)
class Extinction:
    """sigma = -ln(1 - alpha_tf) of a piecewise-linear transfer function and its antiderivative S (S = 0 at the
    first point; beyond the ends the transfer function, and so sigma, is constant)."""

    xs: np.ndarray  # the points' values
    beta: np.ndarray  # 1 - alpha_tf at the points (>= _LEAST_BETA)
    cumulative: np.ndarray  # S at the points

    def sigma(self, x: np.ndarray) -> np.ndarray:
        return -np.log(np.interp(x, self.xs, self.beta))

    def depth(self, x: np.ndarray) -> np.ndarray:
        """S(x) = the integral of sigma from the first point to x, exact."""
        x = np.asarray(x, dtype=np.float64)
        xs, beta, cumulative = self.xs, self.beta, self.cumulative
        if len(xs) == 1:
            return -np.log(beta[0]) * (x - xs[0])
        piece = np.clip(np.searchsorted(xs, x, side="right") - 1, 0, len(xs) - 2)
        x0 = xs[piece]
        inside = np.clip(x, xs[0], xs[-1])
        beta_x = np.interp(inside, xs, beta)
        within = cumulative[piece] + (inside - x0) * _mean_neg_log(beta[piece], beta_x)
        # constant beyond the ends
        return within - np.log(beta[0]) * np.minimum(x - xs[0], 0) - np.log(beta[-1]) * np.maximum(x - xs[-1], 0)

    def mean(self, front: np.ndarray, back: np.ndarray) -> np.ndarray:
        """The mean of sigma along the linear segment front..back (sigma at the value where they are equal)."""
        front, back = np.asarray(front, dtype=np.float64), np.asarray(back, dtype=np.float64)
        difference = back - front
        short = np.abs(difference) <= short_segment(self.xs)
        with np.errstate(divide="ignore", invalid="ignore"):
            quotient = (self.depth(back) - self.depth(front)) / difference
        return np.where(short, self.sigma((front + back) / 2), quotient)


def short_segment(xs: np.ndarray) -> float:
    """The value difference below which a segment is short (see _SHORT_SEGMENT)."""
    span = float(xs[-1] - xs[0])
    return _SHORT_SEGMENT * (span if span > 0 else 1.0)


def _mean_neg_log(b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """The mean of -ln(beta) for beta linear from b0 to b1: 1 - (b1 ln b1 - b0 ln b0) / (b1 - b0)."""
    b0, b1 = np.broadcast_arrays(np.asarray(b0, dtype=np.float64), np.asarray(b1, dtype=np.float64))
    middle = (b0 + b1) / 2
    half = (b1 - b0) / 2
    close = np.abs(half) <= 1e-4 * middle
    with np.errstate(divide="ignore", invalid="ignore"):
        exact = 1 - (b1 * np.log(b1) - b0 * np.log(b0)) / (b1 - b0)
        # Taylor about the middle: -ln m + h^2 / (6 m^2), the next term (h/m)^4 / 20 below 1e-17 here
        series = -np.log(middle) + (half / middle) ** 2 / 6
    return np.where(close, series, exact)


def extinction(tf: TransferFunction) -> Extinction:
    xs, table, _ = tf_tables(tf)
    return _extinction(xs.tobytes(), table[3].tobytes())


@lru_cache(maxsize=16)
def _extinction(xs_bytes: bytes, opacity_bytes: bytes) -> Extinction:
    xs, opacity = np.frombuffer(xs_bytes), np.frombuffer(opacity_bytes)
    beta = np.maximum(1 - opacity, _LEAST_BETA)
    pieces = np.diff(xs) * _mean_neg_log(beta[:-1], beta[1:])
    return Extinction(xs=xs, beta=beta, cumulative=np.concatenate([[0.0], np.cumsum(pieces)]))


@dataclass(frozen=True)
class Emission:
    """Running integrals over x of sigma (S), c sigma (Q, 3 channels) and c (R, 3), 0 at the first point, on a
    uniform grid over the points and continued linearly beyond them (the transfer function is constant there).

    thin(front, back) = dQ / dS is the colour a segment emits weighted by extinction: exact where it absorbs
    little of itself (the optically thin limit, Engel et al.'s fast pre-integration), for any segment."""

    lo: float
    hi: float
    runs: np.ndarray  # (F, 7): S, Q r g b, R r g b at the grid's nodes
    slopes: np.ndarray  # (2, 7) per unit of x below lo and above hi

    @property
    def fine_step(self) -> float:
        """The grid's step in x: a short segment's colour is that of this much around its middle."""
        return _FINE_STEP * (self.hi - self.lo)

    def at(self, x: np.ndarray) -> np.ndarray:
        """(7, ...) the running integrals at x, linear between the grid's nodes."""
        x = np.asarray(x, dtype=np.float64)
        count = self.runs.shape[0]
        where = np.clip((x - self.lo) * ((count - 1) / (self.hi - self.lo)), 0, count - 1)
        node = np.minimum(where.astype(np.intp), count - 2)
        frac = (where - node)[..., None]
        inside = self.runs[node] * (1 - frac) + self.runs[node + 1] * frac
        below, above = np.minimum(x - self.lo, 0)[..., None], np.maximum(x - self.hi, 0)[..., None]
        return np.moveaxis(inside + self.slopes[0] * below + self.slopes[1] * above, -1, 0)

    def thin(self, front: np.ndarray, back: np.ndarray) -> np.ndarray:
        """(3, ...) dQ / dS from front to back; the mean colour dR / dx where nothing absorbs, the colour at the
        value where the ends (nearly) meet."""
        front, back = np.asarray(front, dtype=np.float64), np.asarray(back, dtype=np.float64)
        colour = _thin(self.at(back) - self.at(front), back - front)
        short = np.abs(back - front) <= _SHORT_SEGMENT * (self.hi - self.lo)
        if short.any():
            step = self.fine_step
            middle = (front + back) / 2
            colour = np.where(short, _thin(self.at(middle + step / 2) - self.at(middle - step / 2), step), colour)
        return colour


def _thin(d: np.ndarray, dx) -> np.ndarray:
    """dQ / dS from the running integrals' differences d (7, ...) over dx; dR / dx where dS = 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(d[0] != 0, d[1:4] / d[0], d[4:7] / dx)


@dataclass(frozen=True)
class SegmentTable:
    """The colour K(s_f, s_b) = C / alpha of segments `distance` voxel units long: Emission.thin, exact for any
    values, plus a table of what self-attenuation changes (`correction`), on `nodes` values per axis over the
    transfer function's points, bilinear between them (values beyond the points are clamped for it alone)."""

    distance: float
    emission: Emission
    correction: np.ndarray  # (3, N, N): [channel, front node, back node]


def emission(tf: TransferFunction) -> Emission | None:
    """None for a transfer function of one point (or all at one value): every segment is constant."""
    xs, table, _ = tf_tables(tf)
    return _emission(xs.tobytes(), table.tobytes())


@lru_cache(maxsize=16)
def _emission(xs_bytes: bytes, table_bytes: bytes) -> Emission | None:
    xs = np.frombuffer(xs_bytes)
    table = np.frombuffer(table_bytes).reshape(4, len(xs))
    lo, hi = float(xs[0]), float(xs[-1])
    if len(xs) == 1 or not hi > lo:
        return None
    ext = _extinction(xs_bytes, table[3].tobytes())
    fine = np.linspace(lo, hi, round(1 / _FINE_STEP) + 1)
    sigma = np.minimum(ext.sigma(fine), -np.log(_LEAST_BETA))
    colors = np.stack([np.interp(fine, xs, table[c]) for c in range(3)])
    integrands = np.concatenate([sigma[None], colors * sigma, colors])  # (7, F)
    steps = np.diff(fine)
    # S itself is exact (Extinction.depth); the trapezoid's S keeps dQ / dS = c exactly where c is constant
    runs = np.concatenate([np.zeros((7, 1)), np.cumsum((integrands[:, 1:] + integrands[:, :-1]) / 2 * steps, axis=1)],
                          axis=1)
    return Emission(lo=lo, hi=hi, runs=np.ascontiguousarray(runs.T), slopes=np.stack([integrands[:, 0], integrands[:, -1]]))


def segment_table(tf: TransferFunction, distance: float, nodes: int = PREINTEGRATION_SIZE) -> SegmentTable | None:
    """The frame's table (cached per transfer function and distance: an orbit builds it once); None where
    every segment is constant (see emission)."""
    xs, table, _ = tf_tables(tf)
    return _segment_table(xs.tobytes(), table.tobytes(), float(distance), int(nodes))


@lru_cache(maxsize=16)
def _segment_table(xs_bytes: bytes, table_bytes: bytes, distance: float, nodes: int) -> SegmentTable | None:
    xs = np.frombuffer(xs_bytes)
    table = np.frombuffer(table_bytes).reshape(4, len(xs))
    thin = _emission(xs_bytes, table_bytes)
    if thin is None:
        return None
    ext = _extinction(xs_bytes, table[3].tobytes())
    grid = np.linspace(thin.lo, thin.hi, nodes)
    u = np.linspace(0.0, 1.0, _SUBSEGMENTS + 1)
    correction = np.zeros((3, nodes, nodes))
    for first in range(0, nodes, _TABLE_ROWS):
        a = grid[first:first + _TABLE_ROWS, None, None]
        b = grid[None, :, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = a + u * (b - a)  # (rows, N, M + 1): the sub-segments' ends, front to back
            tau = distance * np.diff(ext.depth(x), axis=-1) / (b - a)  # exact optical depth of each sub-segment
            through = np.exp(-np.concatenate([np.zeros(tau.shape[:2] + (1,)), np.cumsum(tau, axis=-1)[..., :-1]],
                                             axis=-1))
            share = -np.expm1(-tau) * through  # of the segment's emission that leaves through its front
            alpha = -np.expm1(-np.sum(tau, axis=-1))
            runs = thin.at(x)
            sub = _thin(np.diff(runs, axis=-1), np.diff(x, axis=-1))  # (3, rows, N, M) each sub-segment's colour
            whole = _thin(runs[..., -1] - runs[..., 0], x[..., -1] - x[..., 0])
            k = np.where(alpha > 0, np.sum(sub * share, axis=-1) / alpha, whole)
            correction[:, first:first + _TABLE_ROWS] = np.where(a[..., 0] == b[..., 0], 0.0, k - whole)
    return SegmentTable(distance, thin, correction)


def segment_color(table: SegmentTable, front: np.ndarray, back: np.ndarray) -> np.ndarray:
    """K at (front, back) (3, ...), float64: Emission.thin plus the correction, bilinear in its table."""
    thin = table.emission
    correction = table.correction
    n = correction.shape[1]
    scale = (n - 1) / (thin.hi - thin.lo)
    u = np.clip((np.asarray(front, dtype=np.float64) - thin.lo) * scale, 0, n - 1)
    v = np.clip((np.asarray(back, dtype=np.float64) - thin.lo) * scale, 0, n - 1)
    i0, j0 = np.minimum(u.astype(np.intp), n - 2), np.minimum(v.astype(np.intp), n - 2)
    fu, fv = u - i0, v - j0
    c00, c01 = correction[:, i0, j0], correction[:, i0, j0 + 1]
    c10, c11 = correction[:, i0 + 1, j0], correction[:, i0 + 1, j0 + 1]
    return thin.thin(front, back) + (c00 * (1 - fu) + c10 * fu) * (1 - fv) + (c01 * (1 - fu) + c11 * fu) * fv


def classify_segments(front: np.ndarray, back: np.ndarray, path, tf: TransferFunction,
                      distance: float) -> tuple[np.ndarray, np.ndarray]:
    """(colour K (3, ...), opacity alpha (...)) of the segments front..back, each `path` voxel units long
    (scalar or array), for the frame's sampling distance `distance`, in the values' type.

    alpha is exact for any length; K is the table's, for segments `distance` long (a shorter one at the box's
    edge keeps that mean colour). Where front == back it is the point rule's, bit for bit: classify and
    corrected_opacity.
    """
    dtype = back.dtype
    point_color, point_opacity = classify(back, tf)
    point_alpha = corrected_opacity(point_opacity, path)
    equal = front == back
    if equal.all():
        return point_color, point_alpha
    path64 = np.asarray(path, dtype=np.float64)
    alpha = -np.expm1(-path64 * extinction(tf).mean(front, back))
    table = segment_table(tf, distance)
    color = point_color if table is None else segment_color(table, front, back)
    return (np.where(equal, point_color, color.astype(dtype)),
            np.where(equal, point_alpha, alpha.astype(dtype)))
