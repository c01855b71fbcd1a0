"""The optical model every mode shares: transfer functions, opacity correction, Blinn-Phong lighting."""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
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


# --- classification through a table (the composite mode's point rule) ------------------------------------
#
# The point rule's colour is np.interp over the points and its opacity 1 - (1 - alpha_tf)^s. A sample looks both
# up in a table instead, built per transfer function and path length s (the frame's sampling distance): N equal
# pieces over the points' span, linear in each. The resolution rule:
# - N is at least CLASSIFICATION_PIECES, and at least what keeps the opacity's interpolation error below
#   CLASSIFICATION_TOLERANCE (up to _MOST_PIECES): in a piece of width h where beta = 1 - alpha_tf is linear with
#   slope m, 1 - beta^s errs by at most h^2/8 s|s - 1| m^2 max beta^(s-2);
# - N is a multiple of the points' common denominator (their offsets from the first as fractions of the span),
#   so that every point is a node (up to _MOST_PIECES; the points of nearly every transfer function are short
#   decimals). Colour and beta, linear between the points, are then linear between the nodes: reproduced to
#   rounding.
# What the rule cannot meet is bounded per piece and stated by ClassificationTable.error: a point between two nodes
# (|slope change| h / 4), a step (two points at one value) smeared over one piece.
# A piece whose opacity bound stays above the tolerance (beta -> 0 with s < 2: towards an opaque point; its ends'
# alpha are NaN in the table) and a sample whose path is not s (where its ray enters or leaves the box) take
# 1 - beta^path from `power` instead. Everything is sums and products of table entries (frexp, ldexp and floor are
# exact), so numpy (classify_table) and the compiled kernels (fdrender.renderer.kernels) make the same bits.

CLASSIFICATION_PIECES = 4096
CLASSIFICATION_TOLERANCE = 1e-7  # of the table's opacity against 1 - (1 - alpha_tf)^s in float64
_MOST_PIECES = 1 << 16
POWER_SIZE = 4096  # pieces of the log2 and exp2 tables of `power`


@dataclass(frozen=True)
class ClassificationTable:
    """A transfer function as the point rule classifies with it, for samples `path` voxel units long (see above):
    nodes (N + 1, 4) at lo + n / scale, columns r, g, b, alpha = 1 - beta^path (NaN: take `power`), and beta =
    1 - alpha_tf (N + 1,) there (a node's four in one cache line or two: the kernels read them flat). error: the largest difference from the points' np.interp and 1 - beta^path in float64 that the rule
    allows (colour and opacity alike)."""

    lo: float
    hi: float
    path: float
    scale: float
    nodes: np.ndarray  # (N + 1, 4) float64
    beta: np.ndarray  # (N + 1,) float64
    columns: np.ndarray  # (4, N + 1): nodes' columns, contiguous (numpy's lookups)
    error: float
    # values below visible_lo or above visible_hi classify to alpha 0 for every path (two pieces beyond the first
    # and last node whose alpha is not 0): the kernels skip them before the lookup
    visible_lo: float
    visible_hi: float
    log2: np.ndarray  # (POWER_SIZE + 1,) log2 m at m = 0.5 ... 1
    exp2: np.ndarray  # (POWER_SIZE + 1,) 2^g at g = 0 ... 1


def classification_table(tf: TransferFunction, path: float) -> ClassificationTable:
    """The table of `tf` for samples `path` voxel units long (cached: an orbit builds it once)."""
    xs, table, _ = tf_tables(tf)
    return _classification_table(xs.tobytes(), table.tobytes(), float(path))


def _opacity_pieces(xs: np.ndarray, beta: np.ndarray, s: float) -> float:
    """The pieces over the span that keep the opacity's interpolation below the tolerance (inf where an opaque
    point leaves no number enough)."""
    span = xs[-1] - xs[0]
    most = 0.0
    for m in range(len(xs) - 1):
        if not xs[m + 1] > xs[m] or beta[m + 1] == beta[m] or s == 1.0:
            continue
        least = min(beta[m], beta[m + 1]) if s < 2 else max(beta[m], beta[m + 1])
        if least <= 0:
            continue  # the pieces near the opaque end take `power`
        slope = (beta[m + 1] - beta[m]) / (xs[m + 1] - xs[m])
        most = max(most, span * np.sqrt(s * abs(s - 1) * slope**2 * least ** (s - 2) / (8 * CLASSIFICATION_TOLERANCE)))
    return most


def _denominator(xs: np.ndarray) -> int | None:
    """The least N that puts every point on a node of N equal pieces over their span (None: above _MOST_PIECES)."""
    span = xs[-1] - xs[0]
    common = 1
    for x in xs[1:-1]:
        share = (x - xs[0]) / span
        fraction = Fraction(share).limit_denominator(_MOST_PIECES)
        if abs(float(fraction) - share) > 1e-12:
            return None
        common = common * fraction.denominator // np.gcd(common, fraction.denominator)
        if common > _MOST_PIECES:
            return None
    return common


@lru_cache(maxsize=16)
def _classification_table(xs_bytes: bytes, table_bytes: bytes, path: float) -> ClassificationTable:
    xs = np.frombuffer(xs_bytes)
    table = np.frombuffer(table_bytes).reshape(4, len(xs))
    lo, hi = float(xs[0]), float(xs[-1])
    span = hi - lo if hi > lo else 1.0
    beta_points = 1 - table[3]
    wanted = max(CLASSIFICATION_PIECES, min(_opacity_pieces(xs, beta_points, path), _MOST_PIECES)) if hi > lo else 1
    common = _denominator(xs) if hi > lo else 1
    pieces = int(np.ceil(wanted))
    if common is not None:
        pieces = common * max(1, min(int(np.ceil(wanted / common)), _MOST_PIECES // common))
    scale = pieces / span
    grid = lo + np.arange(pieces + 1) / scale
    rows = np.stack([np.interp(grid, xs, table[c]) for c in range(3)] + [np.interp(grid, xs, beta_points)])
    beta = rows[3]
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha = np.where(beta > 0, -np.expm1(path * np.log(beta)), 1.0)
        # each piece's opacity bound (see above), from its ends' beta and its slope
        slope = np.diff(beta) * scale
        least = np.minimum(beta[:-1], beta[1:]) if path < 2 else np.maximum(beta[:-1], beta[1:])
        bound = (1 / scale) ** 2 / 8 * path * abs(path - 1) * slope**2 * least ** (path - 2)
    loose = ~(bound <= CLASSIFICATION_TOLERANCE) & (slope != 0) & (path != 1)
    alpha[np.append(loose, False) | np.append(False, loose)] = np.nan
    # points off the nodes: the largest slope change at one, over 4 pieces; a step: its jump
    error = CLASSIFICATION_TOLERANCE
    where = (xs - lo) * scale
    off = np.abs(where - np.round(where)) > 1e-6
    if hi > lo and off.any():
        rows_points = np.concatenate([table[:3], beta_points[None]])
        with np.errstate(divide="ignore", invalid="ignore"):
            slopes = np.diff(rows_points, axis=1) / np.diff(xs)
        slopes = np.where(np.isfinite(slopes), slopes, 0.0)
        change = np.abs(np.diff(slopes, axis=1, prepend=0.0, append=0.0))  # at each point
        beta_scale = max(path, 1.0)  # alpha changes by at most this much per unit of beta (beta^s' <= s for s >= 1)
        change[3] *= beta_scale
        error = max(error, float(np.max(change[:, off])) / (4 * scale))
    jumps = np.flatnonzero(np.diff(xs) == 0)
    if hi > lo and len(jumps):
        jump = np.abs(np.concatenate([table[:3], beta_points[None]])[:, jumps + 1] - np.concatenate(
            [table[:3], beta_points[None]])[:, jumps])
        error = max(error, float(jump.max()) * max(path, 1.0))
    seen = np.flatnonzero(alpha != 0)  # NaN included
    visible_lo, visible_hi = np.inf, -np.inf
    if len(seen):
        # beyond the ends a value takes the end node's alpha (0 where the first or last node is not seen)
        visible_lo = lo + (seen[0] - 2) / scale if seen[0] >= 1 else -np.inf
        visible_hi = lo + (seen[-1] + 2) / scale if seen[-1] <= pieces - 1 else np.inf
    return ClassificationTable(
        lo=lo, hi=hi, path=path, scale=scale, visible_lo=float(visible_lo), visible_hi=float(visible_hi), nodes=np.ascontiguousarray(np.concatenate([rows[:3], alpha[None]]).T),
        beta=np.ascontiguousarray(beta), columns=np.concatenate([rows[:3], alpha[None]]), error=error, log2=np.log2(np.linspace(0.5, 1.0, POWER_SIZE + 1)),
        exp2=np.exp2(np.linspace(0.0, 1.0, POWER_SIZE + 1)))


def power(beta: np.ndarray, exponent: np.ndarray, log2: np.ndarray, exp2: np.ndarray) -> np.ndarray:
    """beta^exponent (beta in [0, 1], exponent >= 0; 0^0 = 1) as 2^(exponent log2 beta) from two tables: frexp splits
    beta into m 2^e (m in [0.5, 1)), log2 m and 2^g (g in [0, 1)) are linear in POWER_SIZE pieces. Relative error
    below 1.1e-8 exponent + 7e-9 (the pieces' h^2/8 max|f''|); the same bits as kernels._power_table."""
    beta, exponent = np.broadcast_arrays(np.asarray(beta, np.float64), np.asarray(exponent, np.float64))
    size = log2.shape[0] - 1
    mantissa, e = np.frexp(np.where(beta > 0, beta, 1.0))
    u = (mantissa - 0.5) * (2 * size)
    i = np.minimum(u.astype(np.intp), size - 1)
    f = u - i
    y = np.maximum(exponent * (e + (log2[i] * (1 - f) + log2[i + 1] * f)), -2000.0)  # beyond: 2^y is 0
    n = np.floor(y)
    v = (y - n) * size
    k = np.minimum(v.astype(np.intp), size - 1)
    h = v - k
    result = np.ldexp(exp2[k] * (1 - h) + exp2[k + 1] * h, n.astype(np.int64))
    return np.where(exponent == 0, 1.0, np.where(beta > 0, result, 0.0))


def classify_table(values: np.ndarray, path, table: ClassificationTable) -> tuple[np.ndarray, np.ndarray]:
    """(colour (3, ...), alpha (...)) of the samples `values`, each `path` voxel units long (scalar or array), in the
    values' type: the point rule through `table` (see above); the compiled kernels repeat it bit for bit. NaN gives
    NaN, as np.interp does."""
    x = values.astype(np.float64)
    nan = np.isnan(x)
    has_nan = bool(nan.any())
    if has_nan:
        x[nan] = table.lo
    last = table.nodes.shape[0] - 2
    u = np.clip((x - table.lo) * table.scale, 0.0, last + 1.0, out=x)
    node = np.minimum(u.astype(np.intp), last)
    f = u - node
    g = 1 - f

    def at(column: np.ndarray) -> np.ndarray:
        return column.take(node) * g + column.take(node + 1) * f

    columns = table.columns
    alpha = at(columns[3])
    if np.ndim(path) == 0:
        path64 = float(np.asarray(path, dtype=values.dtype))
        slow = np.isnan(alpha) if path64 == table.path else np.ones(alpha.shape, dtype=bool)
    else:
        path64 = np.asarray(path, dtype=values.dtype).astype(np.float64)
        slow = (path64 != table.path) | np.isnan(alpha)
    if slow.any():
        beta = at(table.beta)
        alpha = np.where(slow, 1 - power(beta, path64, table.log2, table.exp2), alpha)
    if np.ndim(path) == 0:
        if path64 == 0:
            alpha = np.zeros_like(alpha)
    else:
        alpha = np.where(path64 == 0, 0.0, alpha)
    color = np.empty((3,) + values.shape, dtype=values.dtype)
    for c in range(3):
        color[c] = at(columns[c])
    alpha = alpha.astype(values.dtype)
    if has_nan:
        color[:, nan], alpha[nan] = np.nan, np.nan
    return color, alpha
