"""The only numba importer: compiled per-sample loops of compositing (fdrender.renderer.modes: the composite
and iso modes), and the zoom's phase-ramped spectra (fdrender.renderer.fourier), once compositing has loaded them.

The kernels repeat the modes' numpy formulas (fdrender.renderer.modes.composite, .iso) sample by sample, with numpy's rounding.
The composite mode's point rule is one pass per slice window (composite_table, composite_table_shaded): each
sample is classified through the frame's table (optics.classify_table: colour and corrected opacity linear
between nodes, exact arithmetic but for numpy's own ops; no log1p or expm1 per sample), shaded where lit, blended,
rays already opaque skipped and denormals flushed; the same bits as numpy's table lookup and blend unshaded
(tests/test_classification_table.py). In float32, eight samples at a time on LLVM's vectors (_table_lanes,
_classify_lanes), each lane with one sample's operations in order. Gradient-weighted opacity, which no table of
the value holds, keeps the three passes (opacity, numpy's SIMD log1p and expm1, blend or blend_shaded): np.interp's
segment and slope in float64, cast to the precision; the weight and the blend in the precision; the shading in
float64; numpy's bits (tests/test_composite.py).

Serial on purpose (no parallel=True): numba's threading layers spin-wait like OpenMP and would fight
FFTW's threads on two cores (docs/design.md §3), so no threading layer is ever started. cache=True keeps the
compiled code on disk (see _jit), so only the first run anywhere pays the compile.
"""

from __future__ import annotations

import math
import warnings

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from fdrender.errors import FdrenderWarning

_uncached: list[str] = []  # kernels numba could not cache (warned of once)


def _jit(function):
    """numba.njit with the on-disk cache. numba writes it to $NUMBA_CACHE_DIR if set, else to __pycache__
    beside this file, else to the user's cache directory (~/.cache/numba), the first it can write; where
    it can write none it refuses cache=True, and the kernels are then compiled by every run.

    error_model="numpy": a division by zero gives inf or NaN, as in the numpy formulas, with no check."""
    try:
        return numba.njit(cache=True, nogil=True, error_model="numpy")(function)
    except RuntimeError as err:  # "cannot cache function ...: no locator available for file ..."
        if not _uncached:
            warnings.warn(f"{err}: the compositing kernels are compiled anew by every run (seconds); set "
                          "NUMBA_CACHE_DIR to a writable directory", FdrenderWarning, stacklevel=2)
        _uncached.append(function.__name__)
        return numba.njit(nogil=True, error_model="numpy")(function)


def _inline(function):
    """A helper compiled into its callers (numba inlines it before LLVM sees the loop)."""
    return numba.njit(inline="always", error_model="numpy")(function)


@_inline
def _interp(x, xs, values, slopes):
    """np.interp(x, xs, values) to the bit, without branches so that loops over pixels vectorize: the
    segment xs[j] <= x < xs[j + 1] and numpy's slope in it (its own slopes array, `slopes`), the
    end points' values beyond the ends and at them, NaN for NaN (but one point's value, as numpy has it)."""
    n = xs.shape[0]
    j = -1
    for m in range(n):
        j += x >= xs[m]
    below = j < 0
    j = 0 if below else j
    result = slopes[j] * (x - xs[j]) + values[j]
    result = values[j] if (x == xs[j]) | (j == n - 1) else result
    result = values[0] if below else result
    return x if np.isnan(x) and n > 1 else result


@_inline
def _segment(x, xs):
    """The j of np.interp's segment xs[j] <= x < xs[j + 1] for one sample: -1 below the first point, the
    last index at or beyond the last, and for NaN (whose alpha is NaN: the blend comes out NaN, as numpy's)."""
    n = xs.shape[0]
    if x < xs[0]:
        return -1
    j = n - 1
    while xs[j] > x:
        j -= 1
    return j


@_inline
def _at(x, j, xs, values, slopes):
    """np.interp's value in segment j (see _segment), as _interp computes it."""
    if j < 0:
        return values[0]
    if x == xs[j] or j == xs.shape[0] - 1:
        return values[j]
    return slopes[j] * (x - xs[j]) + values[j]


@_jit
def opacity(values, xs, table, slopes, gradient, weighted, weight_lo, weight_span, voxel_unit, out):
    """optics.classify's opacity of the samples `values` (n_i, n_j), times the gradient weight
    clip((|gradient| voxel_unit - lo) / span, 0, 1) where weighted, into `out`. The weight is computed in
    the gradient's type, as numpy does (lo, span and voxel_unit come in it), then cast to the values'."""
    zero, one = gradient.dtype.type(0), gradient.dtype.type(1)
    table_row, slope_row = table[3], slopes[3]
    for i in range(values.shape[0]):
        samples, row = values[i], out[i]
        for j in range(values.shape[1]):
            row[j] = _interp(np.float64(samples[j]), xs, table_row, slope_row)
        if weighted:
            g0, g1, g2 = gradient[0, i], gradient[1, i], gradient[2, i]
            for j in range(values.shape[1]):
                magnitude = np.sqrt(g0[j] * g0[j] + g1[j] * g1[j] + g2[j] * g2[j]) * voxel_unit
                weight = (magnitude - weight_lo) / weight_span
                weight = zero if weight < zero else weight
                weight = one if weight > one else weight
                row[j] = row[j] * values.dtype.type(weight)


@_jit
def blend(color, transmittance, top, left, values, alpha, xs, table, slopes, floor):
    """The unshaded over operator, front to back, on the window [top:, left:] of the intermediate image:
    colour += classify's colour x (T alpha); T *= 1 - alpha; T below `floor` flushed to 0 (denormals).
    The same operations as the composite mode's numpy ones, bit for bit, but only where they change
    something (alpha > 0 on a ray not yet opaque; elsewhere numpy adds colour x 0): these samples one at
    a time beat a vectorized pass over all of them (S2: 28 % of the samples)."""
    zero, one = transmittance.dtype.type(0), transmittance.dtype.type(1)
    for i in range(values.shape[0]):
        samples, alphas, through = values[i], alpha[i], transmittance[top + i]
        red, green, blue = color[0, top + i], color[1, top + i], color[2, top + i]
        for j in range(values.shape[1]):
            t, a = through[left + j], alphas[j]
            if t == 0 or a == 0:
                continue
            x = np.float64(samples[j])
            segment = _segment(x, xs)
            share = t * a
            red[left + j] += values.dtype.type(_at(x, segment, xs, table[0], slopes[0])) * share
            green[left + j] += values.dtype.type(_at(x, segment, xs, table[1], slopes[1])) * share
            blue[left + j] += values.dtype.type(_at(x, segment, xs, table[2], slopes[2])) * share
            t = t * (one - a)
            through[left + j] = zero if t < floor else t


@_inline
def _power(base, exponent, whole):
    """base ** exponent; by repeated squaring where `whole` (the exponent a whole number): a third of the
    shaded blend's time less than pow, and within a few float64 ulps of it (the colour is float32)."""
    if not whole:
        return base**exponent
    result, square, n = 1.0, base, int(exponent)
    while n:
        if n & 1:
            result *= square
        square *= square
        n >>= 1
    return result


@_inline
def _squared_norm(g0, g1, g2):
    """A gradient's squared norm in float64: every fold of the largest gradient compares these, so they agree to
    the bit."""
    d0, d1, d2 = np.float64(g0), np.float64(g1), np.float64(g2)
    return d0 * d0 + d1 * d1 + d2 * d2


@_inline
def _row_largest(g0, g1, g2, lanes):
    """Fold one row's squared gradient norms, in float64, into the eight running maxima `lanes`, one per column
    modulo 8: independent chains the compiler keeps in vector registers (one chain waits on each comparison)."""
    width = g0.shape[0]
    whole = width - width % 8
    for start in range(0, whole, 8):
        for lane in range(8):
            j = start + lane
            squared = _squared_norm(g0[j], g1[j], g2[j])
            lanes[lane] = squared if squared > lanes[lane] else lanes[lane]
    for j in range(whole, width):
        squared = _squared_norm(g0[j], g1[j], g2[j])
        lanes[0] = squared if squared > lanes[0] else lanes[0]


@_inline
def _lanes_largest(lanes):
    """The largest norm of _row_largest's maxima (the same value in any order: a maximum is exact)."""
    largest = 0.0
    for lane in range(8):
        largest = lanes[lane] if lanes[lane] > largest else largest
    return np.sqrt(largest)


@_jit
def largest_gradient(gradient):
    """max |gradient| over the window, in float64 (optics.shade's reference for a flat sample)."""
    lanes = np.zeros(8)
    for i in range(gradient.shape[1]):
        _row_largest(gradient[0, i], gradient[1, i], gradient[2, i], lanes)
    return _lanes_largest(lanes)


@_inline
def _over(color, transmittance, row, col, r, g, b, t, a, floor):
    """The over operator, front to back, at intermediate pixel (row, col), in the precision: colour += (r, g, b)
    (T alpha), T *= 1 - alpha, T below `floor` flushed to 0 (denormals); t is T there."""
    share = t * a
    color[0, row, col] += r * share
    color[1, row, col] += g * share
    color[2, row, col] += b * share
    t = t * (transmittance.dtype.type(1) - a)
    transmittance[row, col] = transmittance.dtype.type(0) if t < floor else t


@_jit
def blend_shaded(color, transmittance, top, left, values, alpha, xs, table, slopes, floor, gradient,
                 flat_below, eye, directions, light_colors, halfway, ambient, diffuse, specular, shininess,
                 whole_shininess, zero_glint):
    """blend with optics.shade's Blinn-Phong colour: normals -gradient / |gradient| turned towards
    the eye, ambient + diffuse max(0, N.L) per light times the colour, plus specular max(0, N.H)^shininess;
    samples with |gradient| <= flat_below keep their colour. In float64, cast to the precision, as shade.
    Like blend, only the samples that add something."""
    lit = np.empty(3)
    highlight = np.empty(3)
    for i in range(values.shape[0]):
        row = top + i
        for j in range(values.shape[1]):
            col = left + j
            t, a = transmittance[row, col], alpha[i, j]
            if t == 0 or a == 0:
                continue
            x = np.float64(values[i, j])
            segment = _segment(x, xs)
            r = values.dtype.type(_at(x, segment, xs, table[0], slopes[0]))
            g = values.dtype.type(_at(x, segment, xs, table[1], slopes[1]))
            b = values.dtype.type(_at(x, segment, xs, table[2], slopes[2]))
            d0, d1, d2 = np.float64(gradient[0, i, j]), np.float64(gradient[1, i, j]), np.float64(gradient[2, i, j])
            r, g, b = _lit(values.dtype.type, r, g, b, d0, d1, d2, flat_below, eye, directions, light_colors, halfway,
                           ambient, diffuse, specular, shininess, whole_shininess, zero_glint, lit, highlight)
            _over(color, transmittance, row, col, r, g, b, t, a, floor)


@_inline
def _locate(x, lo, scale, last):
    """optics.classify_table's node and fraction of one (not NaN) value."""
    u = (x - lo) * scale
    u = 0.0 if u < 0.0 else (last + 1.0 if u > last + 1.0 else u)
    node = int(u)
    node = last if node > last else node
    return node, u - node


@_jit
def _power_table(beta, exponent, log2, exp2):
    """optics.power for one value, the same operations in the same order (not inlined: the kernels call it only
    for the few samples off the table, and inlined it slows their every sample)."""
    if exponent == 0:
        return 1.0
    if not beta > 0:
        return 0.0
    size = log2.shape[0] - 1
    mantissa, e = math.frexp(beta)
    u = (mantissa - 0.5) * (2 * size)
    i = int(u)
    i = size - 1 if i > size - 1 else i
    f = u - i
    y = exponent * (e + (log2[i] * (1 - f) + log2[i + 1] * f))
    y = -2000.0 if y < -2000.0 else y
    n = np.floor(y)
    v = (y - n) * size
    k = int(v)
    k = size - 1 if k > size - 1 else k
    h = v - k
    return math.ldexp(exp2[k] * (1 - h) + exp2[k + 1] * h, int(n))


@_inline
def _table_alpha(p, on_table, nodes, beta, node, f, log2, exp2):
    """optics.classify_table's alpha at (node, f) for a path p (float64); on_table: p is the table's path.
    nodes: the table's (N + 1, 4) flat."""
    if p == 0:
        return 0.0
    alpha = nodes[4 * node + 3] * (1 - f) + nodes[4 * node + 7] * f
    if on_table and alpha == alpha:
        return alpha
    return 1 - _power_table(beta[node] * (1 - f) + beta[node + 1] * f, p, log2, exp2)


# The point rule's lookups on LLVM's vectors. numba compiles composite_table's loop to scalar code, branches and
# spills (~6.6 ns a sample on S1's windows): LLVM does not vectorize loads at computed indices on a CPU whose
# gathers it takes for slow (AMD's among them). _table_lanes does eight samples at once without gathers: the
# position on the table, the transmittance, the blend and the flush on vectors of eight, and each sample's node
# and the next as two loads of their four columns (a node's r, g, b, alpha lie side by side), lerped as one
# vector and transposed into channels. Each lane's operations and their order are composite_table's one sample's
# (no fused multiply-add: llvmlite's builder does not contract), so the bits are too; the lanes that the scalar
# loop skips (opaque, invisible, alpha 0) add colour x 0 and keep their transmittance. 2.5 ns a sample there.
_F32, _F64, _I64, _I32 = ir.FloatType(), ir.DoubleType(), ir.IntType(64), ir.IntType(32)
_LANES = 8
_MASK = ir.IntType(_LANES)


def _lanes_skipped(builder, x_at, t_at, visible_lo, visible_hi):
    """IR: eight float32 samples' transmittance (at t_at), values in float64 (at x_at), which of them composite_table
    skips (the ray opaque, T = 0, or the value where the table's alpha is 0, not NaN), and whether it skips all."""
    lanes_f32, lanes_f64 = ir.VectorType(_F32, _LANES), ir.VectorType(_F64, _LANES)
    t = builder.load(builder.inttoptr(t_at, lanes_f32.as_pointer()), align=4)
    x = builder.fpext(builder.load(builder.inttoptr(x_at, lanes_f32.as_pointer()), align=4), lanes_f64)
    below, above = (builder.fcmp_ordered(op, x, _splat(builder, bound, lanes_f64))
                    for op, bound in (("<", visible_lo), (">", visible_hi)))
    opaque = builder.fcmp_ordered("==", t, ir.Constant(lanes_f32, [0.0] * _LANES))
    skipped = builder.or_(builder.or_(below, above), opaque)
    every = builder.icmp_unsigned("==", builder.bitcast(skipped, _MASK), ir.Constant(_MASK, (1 << _LANES) - 1))
    return t, x, skipped, every


def _splat(builder, x, vector_type):
    """IR: the scalar x in every lane."""
    vector = ir.Constant(vector_type, ir.Undefined)
    for n in range(vector_type.count):
        vector = builder.insert_element(vector, x, ir.Constant(_I32, n))
    return vector


def _lanes_codegen(blend: bool):
    """LLVM IR of _table_lanes (blend) or _classify_lanes (not blend), for eight float32 samples: values at x_at,
    transmittance at t_at, their paths at path_at where not `uniform`. 1, with nothing written, where one of them
    needs composite_table's scalar rule (a NaN value, a path off the table, an opacity the table leaves to
    `power`). Else blend: the over operator on the colour planes at red_at, green_at, blue_at, T below floor
    flushed to 0, and 0 (all eight skipped included); not blend: each sample's (r, g, b, alpha) in float32 at
    out_at (eight rows of four) and 0, or 2 with nothing written where all eight are skipped."""

    def codegen(context, builder, signature, args):
        if blend:
            (nodes, x_at, t_at, red_at, green_at, blue_at, path_at, uniform, lo, scale, last, table_path,
             visible_lo, visible_hi, floor) = args
        else:
            (nodes, x_at, t_at, path_at, uniform, lo, scale, last, table_path, visible_lo, visible_hi, out_at,
             first_column, gradient_at, plane, kept_at, kept_count) = args
        lanes_f32, lanes_f64 = ir.VectorType(_F32, _LANES), ir.VectorType(_F64, _LANES)
        lanes_i32, node_f64, node_f32 = ir.VectorType(_I32, _LANES), ir.VectorType(_F64, 4), ir.VectorType(_F32, 4)

        def splat(x, vector_type):
            return _splat(builder, x, vector_type)

        def constant(x, vector_type):
            return ir.Constant(vector_type, [x] * vector_type.count)

        def load(address, vector_type, align=4):
            return builder.load(builder.inttoptr(address, vector_type.as_pointer()), align=align)

        def store(vector, address):
            builder.store(vector, builder.inttoptr(address, vector.type.as_pointer()), align=4)

        def any_lane(mask):
            return builder.icmp_unsigned("!=", builder.bitcast(mask, _MASK), ir.Constant(_MASK, 0))

        def shuffle(a, b, order):
            return builder.shuffle_vector(a, b, ir.Constant(ir.VectorType(_I32, len(order)), order))

        function = builder.function
        check, work, finish, scalar, skipped, done, end = (function.append_basic_block(f"lanes_{name}") for name in (
            "check", "work", "finish", "scalar", "skipped", "done", "end"))
        gathered = None if blend else function.append_basic_block("lanes_gathered")
        t, x, skipped_lanes, every = _lanes_skipped(builder, x_at, t_at, visible_lo, visible_hi)
        builder.cbranch(every, skipped, check)

        builder.position_at_end(check)
        off_table = builder.fcmp_unordered("!=", builder.fpext(load(path_at, lanes_f32), lanes_f64),
                                           splat(table_path, lanes_f64))
        off_table = builder.and_(builder.icmp_unsigned("==", uniform, ir.Constant(uniform.type, 0)),
                                 any_lane(off_table))
        builder.cbranch(builder.or_(any_lane(builder.fcmp_unordered("uno", x, x)), off_table), scalar, work)

        builder.position_at_end(work)  # _locate's node and fraction
        u = builder.fmul(builder.fsub(x, splat(lo, lanes_f64)), splat(scale, lanes_f64))
        top = splat(builder.fadd(builder.sitofp(last, _F64), ir.Constant(_F64, 1.0)), lanes_f64)
        u = builder.select(builder.fcmp_ordered("<", u, constant(0.0, lanes_f64)), constant(0.0, lanes_f64),
                           builder.select(builder.fcmp_ordered(">", u, top), top, u))
        node = builder.fptosi(u, lanes_i32)  # u <= last + 1 < 2^31
        last_node = splat(builder.trunc(last, _I32), lanes_i32)
        node = builder.select(builder.icmp_signed(">", node, last_node), last_node, node)
        f = builder.fsub(u, builder.sitofp(node, lanes_f64))
        g = builder.fsub(constant(1.0, lanes_f64), f)
        rows = []  # each sample's (r, g, b, alpha) in float32
        for lane in range(_LANES):
            at = builder.add(nodes, builder.mul(builder.zext(builder.extract_element(node, ir.Constant(_I32, lane)),
                                                             _I64), ir.Constant(_I64, 32)))
            front, back = load(at, node_f64, 8), load(builder.add(at, ir.Constant(_I64, 32)), node_f64, 8)
            lerped = builder.fadd(builder.fmul(front, shuffle(g, g, [lane] * 4)),
                                  builder.fmul(back, shuffle(f, f, [lane] * 4)))
            rows.append(builder.fptrunc(lerped, node_f32))
        quarters = [[], [], [], []]  # per channel, a vector of four lanes per four samples
        for first in range(0, _LANES, 4):
            r0, r1, r2, r3 = rows[first:first + 4]
            low01, low23 = shuffle(r0, r1, [0, 4, 1, 5]), shuffle(r2, r3, [0, 4, 1, 5])
            high01, high23 = shuffle(r0, r1, [2, 6, 3, 7]), shuffle(r2, r3, [2, 6, 3, 7])
            for c, (a, b, order) in enumerate(((low01, low23, [0, 1, 4, 5]), (low01, low23, [2, 3, 6, 7]),
                                               (high01, high23, [0, 1, 4, 5]), (high01, high23, [2, 3, 6, 7]))):
                quarters[c].append(shuffle(a, b, order))
        red, green, blue, alpha = (shuffle(a, b, list(range(_LANES))) for a, b in quarters)
        builder.cbranch(any_lane(builder.fcmp_unordered("uno", alpha, alpha)), scalar, finish)

        builder.position_at_end(finish)
        if blend:  # the over operator, T below floor flushed to 0
            share = builder.fmul(t, alpha)
            for channel, at in ((red, red_at), (green, green_at), (blue, blue_at)):
                store(builder.fadd(load(at, lanes_f32), builder.fmul(channel, share)), at)
            t = builder.fmul(t, builder.fsub(constant(1.0, lanes_f32), alpha))
            store(builder.select(builder.fcmp_ordered("<", t, splat(floor, lanes_f32)), constant(0.0, lanes_f32), t),
                  t_at)
            builder.branch(done)
        else:  # all eight kept (none skipped, alpha not 0): gathered whole, else their rows for the scalar loop
            gather, rows_out = (function.append_basic_block(f"lanes_{name}") for name in ("gather", "rows"))
            dropped = builder.or_(skipped_lanes, builder.fcmp_ordered("==", alpha, constant(0.0, lanes_f32)))
            builder.cbranch(any_lane(dropped), rows_out, gather)
            builder.position_at_end(gather)
            columns = builder.add(splat(first_column, ir.VectorType(_I64, _LANES)),
                                  ir.Constant(ir.VectorType(_I64, _LANES), list(range(_LANES))))
            addresses = builder.inttoptr(kept_at, _I64.as_pointer())
            kept = [builder.add(builder.load(builder.gep(addresses, [ir.Constant(_I32, n)]), align=8),
                                builder.mul(kept_count, ir.Constant(_I64, size)))
                    for n, size in enumerate((8, 4, 4, 4, 4, 8, 8, 8))]
            store(columns, kept[0])
            for channel, at in zip((alpha, red, green, blue), kept[1:5]):
                store(channel, at)
            for component in range(3):
                gradient = load(builder.add(gradient_at, builder.mul(plane, ir.Constant(_I64, component))),
                                lanes_f32)
                store(builder.fpext(gradient, lanes_f64), kept[5 + component])
            builder.branch(gathered)
            builder.position_at_end(rows_out)
            for lane, row in enumerate(rows):
                store(row, builder.add(out_at, ir.Constant(_I64, 16 * lane)))
            builder.branch(done)

        for block in (done, scalar, skipped) + (() if blend else (gathered,)):
            builder.position_at_end(block)
            builder.branch(end)
        builder.position_at_end(end)
        result = builder.phi(_I64)
        result.add_incoming(ir.Constant(_I64, 0), done)
        result.add_incoming(ir.Constant(_I64, 1), scalar)
        result.add_incoming(ir.Constant(_I64, 0 if blend else 2), skipped)
        if not blend:
            result.add_incoming(ir.Constant(_I64, 3), gathered)
        return result

    return codegen


@intrinsic
def _table_lanes(typingctx, nodes, x_at, t_at, red_at, green_at, blue_at, path_at, uniform, lo, scale, last,
                 table_path, visible_lo, visible_hi, floor):
    """composite_table's rule for eight samples (see _lanes_codegen): addresses and integers as int64, then
    float64s, floor float32."""
    signature = types.int64(*(types.int64,) * 8, types.float64, types.float64, types.int64, types.float64,
                            types.float64, types.float64, types.float32)
    return signature, _lanes_codegen(blend=True)


@intrinsic
def _classify_lanes(typingctx, nodes, x_at, t_at, path_at, uniform, lo, scale, last, table_path, visible_lo,
                    visible_hi, out_at, first_column, gradient_at, plane, kept_at, kept_count):
    """composite_table's classification of eight samples (see _lanes_codegen), for the shaded kernel: 3 where all
    eight are kept, gathered from element kept_count on of the arrays whose addresses kept_at holds (eight int64s:
    the columns (int64), alpha, r, g, b (float32), the gradient's three components (float64)): their columns
    first_column.., and their gradient (float32, at gradient_at, its components `plane` bytes apart)."""
    signature = types.int64(*(types.int64,) * 5, types.float64, types.float64, types.int64, types.float64,
                            types.float64, types.float64, types.int64, types.int64, types.int64, types.int64,
                            types.int64, types.int64)
    return signature, _lanes_codegen(blend=False)


@_jit
def _table_samples(color, transmittance, top, left, values, path, uniform, lo, scale, table_path, nodes, beta, log2,
                   exp2, visible_lo, visible_hi, floor, i, start, stop):
    """composite_table's rule, one sample at a time, for the window's row i, columns start..stop - 1 (a call, not
    inlined: the lanes' loop keeps its registers)."""
    dtype = values.dtype.type
    zero, one = transmittance.dtype.type(0), transmittance.dtype.type(1)
    nan = np.nan
    last = nodes.shape[0] // 4 - 2
    samples, through = values[i], transmittance[top + i]
    red, green, blue = color[0, top + i], color[1, top + i], color[2, top + i]
    for j in range(start, stop):
        t = through[left + j]
        if t == 0:
            continue
        x = np.float64(samples[j])
        if x < visible_lo or x > visible_hi:  # alpha 0: adds nothing
            continue
        p = np.float64(path[0, 0]) if uniform else np.float64(path[i, j])
        if np.isnan(x):
            a, r, g, b = dtype(nan), dtype(nan), dtype(nan), dtype(nan)
        else:
            node, f = _locate(x, lo, scale, last)
            a = dtype(_table_alpha(p, p == table_path, nodes, beta, node, f, log2, exp2))
            if a == 0:
                continue
            k = 4 * node
            r = dtype(nodes[k] * (1 - f) + nodes[k + 4] * f)
            g = dtype(nodes[k + 1] * (1 - f) + nodes[k + 5] * f)
            b = dtype(nodes[k + 2] * (1 - f) + nodes[k + 6] * f)
        share = t * a
        red[left + j] += r * share
        green[left + j] += g * share
        blue[left + j] += b * share
        t = t * (one - a)
        through[left + j] = zero if t < floor else t


@_jit
def composite_table(color, transmittance, top, left, values, path, uniform, lo, scale, table_path, nodes, beta,
                    log2, exp2, visible_lo, visible_hi, floor):
    """The composite mode's point rule in one pass over the window [top:, left:]: each sample classified through
    optics.classify_table's table (the same bits), then the over operator in the precision: colour += C (T alpha),
    T *= 1 - alpha, T below `floor` flushed to 0 (denormals). Rays already opaque (T = 0) are skipped before the
    lookup, and so are values the table says are invisible (visible_lo, visible_hi), samples with alpha 0 after it
    (they add colour x 0). path: (n_i, n_j), or (1, 1) where `uniform`. In float32 (the default precision),
    eight samples at a time on vectors (_table_lanes), the rest and those it hands back one at a time."""
    n_i, n_j = values.shape
    lanes = (values.strides[1] == color.strides[2] == transmittance.strides[1] == path.strides[1] == 4
             and (not uniform or np.float64(path[0, 0]) == table_path))  # float32, each row contiguous
    last = nodes.shape[0] // 4 - 2
    plane = color.strides[0]
    for i in range(n_i):
        j = 0
        if lanes:
            row = top + i
            x_at = values.ctypes.data + i * values.strides[0]
            path_at, path_step = (path.ctypes.data, 0) if uniform else (path.ctypes.data + i * path.strides[0], 4)
            t_at = transmittance.ctypes.data + row * transmittance.strides[0] + 4 * left
            red_at = color.ctypes.data + row * color.strides[1] + 4 * left
            while j + _LANES <= n_j:
                if _table_lanes(nodes.ctypes.data, x_at + 4 * j, t_at + 4 * j, red_at + 4 * j, red_at + plane + 4 * j,
                                red_at + 2 * plane + 4 * j, path_at + path_step * j, 1 if uniform else 0, lo, scale,
                                last, table_path, visible_lo, visible_hi, np.float32(floor)):
                    _table_samples(color, transmittance, top, left, values, path, uniform, lo, scale, table_path,
                                   nodes, beta, log2, exp2, visible_lo, visible_hi, floor, i, j, j + _LANES)
                j += _LANES
        if j < n_j:
            _table_samples(color, transmittance, top, left, values, path, uniform, lo, scale, table_path, nodes, beta,
                           log2, exp2, visible_lo, visible_hi, floor, i, j, n_j)


@_jit
def composite_table_shaded(color, transmittance, top, left, values, path, uniform, lo, scale, table_path, nodes,
                           beta, log2, exp2, visible_lo, visible_hi, floor, gradient,
                           flat_below, eye, directions, light_colors, halfway, ambient, diffuse, specular, shininess,
                           whole_shininess, zero_glint):
    """composite_table with blend_shaded's Blinn-Phong colour (optics.shade's formulas in float64, cast to the
    precision), a row of the window at a time in three passes: the samples that add something (ray not opaque,
    value visible, alpha not 0) classified and gathered with their gradients; their lighting, one loop per step
    and light over the gathered samples, which the compiler makes SIMD (a sample's arithmetic is the same as one
    at a time, so are its bits); the blend. Lit one at a time, a visible sample cost ~50 ns (S2)."""
    dtype = values.dtype.type
    zero, one = transmittance.dtype.type(0), transmittance.dtype.type(1)
    nan = np.nan
    uniform_path = np.float64(path[0, 0])
    on_table = uniform_path == table_path
    last = nodes.shape[0] // 4 - 2
    width = values.shape[1]
    at = np.empty(width, dtype=np.int64)  # the gathered samples' columns in the window
    alpha = np.empty(width, dtype=values.dtype)
    reds, greens, blues = (np.empty(width, dtype=values.dtype), np.empty(width, dtype=values.dtype),
                           np.empty(width, dtype=values.dtype))
    g0, g1, g2 = np.empty(width), np.empty(width), np.empty(width)  # gradient, then unit normal facing the eye
    lit0, lit1, lit2 = np.empty(width), np.empty(width), np.empty(width)
    high0, high1, high2 = np.empty(width), np.empty(width), np.empty(width)
    lit = np.empty(width, dtype=np.bool_)  # not flat (optics.shade leaves a flat sample's colour as it is)
    glint, square = np.empty(width), np.empty(width)
    whole = int(shininess) if whole_shininess else 0
    # float32 (the default precision): eight samples classified at a time on vectors (_classify_lanes)
    lanes = (values.strides[1] == transmittance.strides[1] == path.strides[1] == gradient.strides[2] == 4
             and (not uniform or on_table))
    classified = np.empty(4 * _LANES, dtype=np.float32)  # its eight samples' (r, g, b, alpha)
    kept = np.array([at.ctypes.data, alpha.ctypes.data, reds.ctypes.data, greens.ctypes.data, blues.ctypes.data,
                     g0.ctypes.data, g1.ctypes.data, g2.ctypes.data], dtype=np.int64)  # where _classify_lanes gathers
    for i in range(values.shape[0]):
        row = top + i
        through = transmittance[row]
        x_at = values.ctypes.data + i * values.strides[0]
        t_at = transmittance.ctypes.data + row * transmittance.strides[0] + 4 * left
        path_at, path_step = (path.ctypes.data, 0) if uniform else (path.ctypes.data + i * path.strides[0], 4)
        n = 0
        for first in range(0, width, _LANES):
            done = 1  # _classify_lanes's codes: 0 classified, 1 one at a time, 2 all skipped, 3 all kept
            if lanes and first + _LANES <= width:
                done = _classify_lanes(nodes.ctypes.data, x_at + 4 * first, t_at + 4 * first,
                                       path_at + path_step * first, 1 if uniform else 0, lo, scale, last, table_path,
                                       visible_lo, visible_hi, classified.ctypes.data, first,
                                       gradient.ctypes.data + i * gradient.strides[1] + 4 * first, gradient.strides[0],
                                       kept.ctypes.data, n)
            if done == 3:
                n += _LANES
                continue
            if done == 2:
                continue
            for j in range(first, min(first + _LANES, width)):
                t = through[left + j]
                if t == 0:
                    continue
                x = np.float64(values[i, j])
                if x < visible_lo or x > visible_hi:  # alpha 0: adds nothing
                    continue
                if done == 0:
                    q = 4 * (j - first)
                    r, g, b, a = classified[q], classified[q + 1], classified[q + 2], classified[q + 3]
                    if a == 0:
                        continue
                else:
                    p = uniform_path if uniform else np.float64(path[i, j])
                    if np.isnan(x):
                        a, r, g, b = dtype(nan), dtype(nan), dtype(nan), dtype(nan)
                    else:
                        node, f = _locate(x, lo, scale, last)
                        a = dtype(_table_alpha(p, on_table if uniform else p == table_path, nodes, beta, node, f,
                                               log2, exp2))
                        if a == 0:
                            continue
                        k = 4 * node
                        r = dtype(nodes[k] * (1 - f) + nodes[k + 4] * f)
                        g = dtype(nodes[k + 1] * (1 - f) + nodes[k + 5] * f)
                        b = dtype(nodes[k + 2] * (1 - f) + nodes[k + 6] * f)
                at[n], alpha[n], reds[n], greens[n], blues[n] = j, a, r, g, b
                g0[n] = np.float64(gradient[0, i, j])
                g1[n] = np.float64(gradient[1, i, j])
                g2[n] = np.float64(gradient[2, i, j])
                n += 1
        if n == 0:
            continue
        for q in range(n):
            d0, d1, d2 = g0[q], g1[q], g2[q]
            norm = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            lit[q] = not norm <= flat_below
            n0, n1, n2 = -d0 / norm, -d1 / norm, -d2 / norm
            away = eye[0] * n0 + eye[1] * n1 + eye[2] * n2 < 0
            g0[q], g1[q], g2[q] = (-n0, -n1, -n2) if away else (n0, n1, n2)
            lit0[q] = lit1[q] = lit2[q] = ambient
            high0[q] = high1[q] = high2[q] = 0.0
        for light in range(directions.shape[0]):
            l0, l1, l2 = directions[light, 0], directions[light, 1], directions[light, 2]
            h0, h1, h2 = halfway[light, 0], halfway[light, 1], halfway[light, 2]
            c0, c1, c2 = light_colors[light, 0], light_colors[light, 1], light_colors[light, 2]
            for q in range(n):
                square[q] = h0 * g0[q] + h1 * g1[q] + h2 * g2[q]
                glint[q] = 1.0
            if whole_shininess:  # _power's squarings, each a loop over the samples
                e = whole
                while e:
                    if e & 1:
                        for q in range(n):
                            glint[q] *= square[q]
                    for q in range(n):
                        square[q] *= square[q]
                    e >>= 1
            else:
                for q in range(n):
                    glint[q] = square[q] ** shininess
            for q in range(n):
                facing = l0 * g0[q] + l1 * g1[q] + l2 * g2[q]
                facing = facing if facing > 0 else 0.0
                cosine = h0 * g0[q] + h1 * g1[q] + h2 * g2[q]
                shine = glint[q] if cosine > 0 else zero_glint
                lit0[q] += diffuse * facing * c0
                lit1[q] += diffuse * facing * c1
                lit2[q] += diffuse * facing * c2
                high0[q] += specular * shine * c0
                high1[q] += specular * shine * c1
                high2[q] += specular * shine * c2
        red, green, blue = color[0, row], color[1, row], color[2, row]
        for q in range(n):
            r, g, b = reds[q], greens[q], blues[q]
            if lit[q]:
                r = dtype(np.float64(r) * lit0[q] + high0[q])
                g = dtype(np.float64(g) * lit1[q] + high1[q])
                b = dtype(np.float64(b) * lit2[q] + high2[q])
            col = left + at[q]
            t = through[col]
            share = t * alpha[q]
            red[col] += r * share
            green[col] += g * share
            blue[col] += b * share
            t = t * (one - alpha[q])
            through[col] = zero if t < floor else t


@_jit
def hermite_root(d0, d1, m0, m1):
    """modes.iso._hermite_root for one ray: the linear estimate, then six Newton steps kept in the bracket."""
    u = d0 / (1.0 if d0 == d1 else d0 - d1)
    u = min(max(u, 0.0), 1.0) if not np.isnan(u) else u
    lo, hi = 0.0, 1.0
    rising = d1 > d0
    for _ in range(6):
        u2, u3 = u * u, u * u * u
        p = (2 * u3 - 3 * u2 + 1) * d0 + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * d1 + (u3 - u2) * m1
        dp = (6 * u2 - 6 * u) * d0 + (3 * u2 - 4 * u + 1) * m0 + (-6 * u2 + 6 * u) * d1 + (3 * u2 - 2 * u) * m1
        if (p < 0) == rising:  # the root is above u
            lo = u
        else:
            hi = u
        step = u - p / (dp if abs(dp) > 1e-300 else 1e-300)
        u = step if (step >= lo and step <= hi) else (lo + hi) / 2
    return u


@_jit
def find_crossings(value, gradient_before, last_k, hit, hit_k, hit_gradient, top, left, values, gradient, k,
                   iso, iso_compared, step):
    """modes.iso._find_crossings on the window [top:, left:]: the first crossing of the iso value between
    each ray's last sample and this one, on the cubic Hermite curve (the caller then makes this sample
    the last: numpy's copies are faster than a loop's).

    iso in float64 (the differences), iso_compared in the precision (numpy compares the samples in it).
    """
    n_i, n_j = values.shape
    for i in range(n_i):
        row = top + i
        for j in range(n_j):
            col = left + j
            if hit[row, col]:
                continue
            before, now, lk = value[row, col], values[i, j], last_k[row, col]
            if np.isfinite(lk) and ((before <= iso_compared) != (now <= iso_compared)):
                span = k - lk
                a0, a1, a2 = gradient_before[0, row, col], gradient_before[1, row, col], gradient_before[2, row, col]
                b0, b1, b2 = gradient[0, i, j], gradient[1, i, j], gradient[2, i, j]
                m0 = (step[0] * a0 + step[1] * a1 + step[2] * a2) * span  # derivatives along the ray, per span
                m1 = (step[0] * b0 + step[1] * b1 + step[2] * b2) * span
                u = hermite_root(np.float64(before) - iso, np.float64(now) - iso, m0, m1)
                hit_k[row, col] = lk + u * span
                hit_gradient[0, row, col] = a0 + u * (b0 - a0)
                hit_gradient[1, row, col] = a1 + u * (b1 - a1)
                hit_gradient[2, row, col] = a2 + u * (b2 - a2)
                hit[row, col] = True


@_inline
def _lerp(x, xs, values):
    """np.interp(x, xs, values) for x within [xs[0], xs[-1]] (numba's np.interp checks its arrays per call)."""
    j = _segment(x, xs)
    if j >= xs.shape[0] - 1:
        return values[xs.shape[0] - 1]
    j = 0 if j < 0 else j
    return values[j] + (values[j + 1] - values[j]) * ((x - xs[j]) / (xs[j + 1] - xs[j]))


@_inline
def _mean_neg_log(b0, b0_log_b0, b1):
    """optics._mean_neg_log for one pair, b0 ln b0 given (b0 is a point's: one log less per sample)."""
    middle = (b0 + b1) / 2
    half = (b1 - b0) / 2
    if abs(half) <= 1e-4 * middle:
        ratio = half / middle
        return -np.log(middle) + ratio * ratio / 6
    return 1 - (b1 * np.log(b1) - b0_log_b0) / (b1 - b0)


@_inline
def _depth(x, xs, beta, beta_log_beta, sigma, cumulative):
    """optics.Extinction.depth for one value; sigma = -ln beta and beta ln beta at the points."""
    n = xs.shape[0]
    if n == 1:
        return sigma[0] * (x - xs[0])
    if x <= xs[0]:
        return sigma[0] * (x - xs[0])
    if x >= xs[n - 1]:
        return cumulative[n - 1] + sigma[n - 1] * (x - xs[n - 1])
    piece = _segment(x, xs)
    if beta[piece] == beta[piece + 1]:  # a constant piece (most of a transfer function): no log
        return cumulative[piece] + (x - xs[piece]) * sigma[piece]
    beta_x = beta[piece] + (beta[piece + 1] - beta[piece]) * ((x - xs[piece]) / (xs[piece + 1] - xs[piece]))
    return cumulative[piece] + (x - xs[piece]) * _mean_neg_log(beta[piece], beta_log_beta[piece], beta_x)


@_inline
def _runs_at(x, lo, hi, runs, run_slopes, out):
    """optics.Emission.at for one value, into out (7,)."""
    count = runs.shape[0]
    where = (x - lo) * ((count - 1) / (hi - lo))
    where = 0.0 if where < 0 else (count - 1.0 if where > count - 1 else where)
    node = int(where)
    node = count - 2 if node > count - 2 else node
    frac = where - node
    below = x - lo if x < lo else 0.0
    above = x - hi if x > hi else 0.0
    for c in range(7):
        out[c] = (runs[node, c] * (1 - frac) + runs[node + 1, c] * frac + run_slopes[0, c] * below
                  + run_slopes[1, c] * above)


@_inline
def _segment_classified(f, b, p, dtype, xs, table, slopes, beta, beta_log_beta, sigma, cumulative, short, lo, hi,
                        runs, run_slopes, fine_step, correction, at_front, at_back):
    """(alpha, red, green, blue) in the precision of the segment from f (NaN: none, a constant segment) to b,
    p voxel units long (optics.classify_segments' formulas; at_front and at_back: (7,) scratch)."""
    f = b if np.isnan(f) else f
    n = correction.shape[1]
    if f == b or n == 0:
        opacity = dtype(_interp(b, xs, table[3], slopes[3]))
        a = dtype(0) if p == 0 else dtype(-np.expm1(np.log1p(-opacity) * dtype(p)))
        return (a, dtype(_interp(b, xs, table[0], slopes[0])), dtype(_interp(b, xs, table[1], slopes[1])),
                dtype(_interp(b, xs, table[2], slopes[2])))
    if abs(b - f) <= short:
        middle = (f + b) / 2
        middle = xs[0] if middle < xs[0] else (xs[-1] if middle > xs[-1] else middle)
        mean = -np.log(_lerp(middle, xs, beta))
    else:
        mean = (_depth(b, xs, beta, beta_log_beta, sigma, cumulative)
                - _depth(f, xs, beta, beta_log_beta, sigma, cumulative)) / (b - f)
    a = dtype(-np.expm1(-p * mean))
    if abs(b - f) <= short:
        middle = (f + b) / 2
        step = fine_step
        _runs_at(middle - step / 2, lo, hi, runs, run_slopes, at_front)
        _runs_at(middle + step / 2, lo, hi, runs, run_slopes, at_back)
    else:
        step = b - f
        _runs_at(f, lo, hi, runs, run_slopes, at_front)
        _runs_at(b, lo, hi, runs, run_slopes, at_back)
    ds = at_back[0] - at_front[0]
    scale = (n - 1) / (hi - lo)
    u = (f - lo) * scale
    v = (b - lo) * scale
    u = 0.0 if u < 0 else (n - 1.0 if u > n - 1 else u)
    v = 0.0 if v < 0 else (n - 1.0 if v > n - 1 else v)
    i0 = int(u)
    j0 = int(v)
    i0 = n - 2 if i0 > n - 2 else i0
    j0 = n - 2 if j0 > n - 2 else j0
    fu, fv = u - i0, v - j0
    red = _segment_channel(0, at_front, at_back, ds, step, correction, i0, j0, fu, fv)
    green = _segment_channel(1, at_front, at_back, ds, step, correction, i0, j0, fu, fv)
    blue = _segment_channel(2, at_front, at_back, ds, step, correction, i0, j0, fu, fv)
    return a, dtype(red), dtype(green), dtype(blue)


@_inline
def _segment_channel(c, at_front, at_back, ds, step, correction, i0, j0, fu, fv):
    """A segment's colour channel c in float64: the thin colour dQ/dS (dR/dx where nothing absorbs) plus the
    bilinear correction for self-attenuation."""
    thin = (at_back[1 + c] - at_front[1 + c]) / ds if ds != 0 else (at_back[4 + c] - at_front[4 + c]) / step
    fix = ((correction[c, i0, j0] * (1 - fu) + correction[c, i0 + 1, j0] * fu) * (1 - fv)
           + (correction[c, i0, j0 + 1] * (1 - fu) + correction[c, i0 + 1, j0 + 1] * fu) * fv)
    return thin + fix


@_jit
def composite_segments(color, transmittance, value, gradient_state, top, left, values, path, uniform, cut, gradient,
                       shaded, xs, table, slopes, beta, cumulative, short, lo, hi, runs, run_slopes, fine_step,
                       correction, visible_lo, visible_hi, floor, eye, directions, light_colors, halfway, ambient,
                       diffuse, specular, shininess, whole_shininess, zero_glint):
    """The composite mode's pre-integrated rule in one pass over the window [top:, left:] (modes.composite's
    _composite_segments, compiled): each sample's segment from its ray's previous sample (`value`, NaN for none)
    classified (_segment_classified), lit where `shaded` with the normal at the segment's middle (the mean of
    its ends' gradients, `gradient_state` holding the previous ones; blend_shaded's Blinn-Phong in float64), and
    blended in the precision: colour += C (T alpha), T *= 1 - alpha, T below `floor` flushed to 0. Rays already
    opaque are skipped, and so are segments whose ends both lie where the opacity is 0 (at or below visible_lo, at
    or above visible_hi: the segment's optical depth is 0, its alpha exactly 0) and segments of alpha 0, which add
    colour x 0. Every sample becomes its ray's previous one (NaN where `cut` and its path is 0: off the ray's kept
    segment). path: (n_i, n_j), or (1, 1) where `uniform`; gradient: (3, n_i, n_j) where shaded.

    Shaded, a sample is flat (keeps its colour) where its middle gradient's norm is at most 1e-12 of the largest
    over the window, as optics.shade decides: the largest is found in a first pass."""
    dtype = values.dtype.type
    sigma = -np.log(beta)
    beta_log_beta = beta * np.log(beta)
    at_front, at_back = np.empty(7), np.empty(7)
    lit = np.empty(3)
    highlight = np.empty(3)
    uniform_path = np.float64(path[0, 0])
    flat_below = 0.0
    if shaded:
        largest = 0.0
        for i in range(values.shape[0]):
            for j in range(values.shape[1]):
                d0, d1, d2 = _middle_gradient(value, gradient_state, gradient, top + i, left + j, i, j)
                squared = d0 * d0 + d1 * d1 + d2 * d2
                largest = squared if squared > largest else largest
        flat_below = 1e-12 * max(np.sqrt(largest), 1e-300)
    for i in range(values.shape[0]):
        row = top + i
        for j in range(values.shape[1]):
            col = left + j
            b = np.float64(values[i, j])
            f = np.float64(value[row, col])
            p = uniform_path if uniform else np.float64(path[i, j])
            t = transmittance[row, col]
            invisible = (b <= visible_lo and (f <= visible_lo or np.isnan(f))) or (
                b >= visible_hi and (f >= visible_hi or np.isnan(f)))
            if t != 0 and not invisible:
                a, r, g, bl = _segment_classified(f, b, p, dtype, xs, table, slopes, beta, beta_log_beta, sigma,
                                                  cumulative, short, lo, hi, runs, run_slopes, fine_step, correction,
                                                  at_front, at_back)
                if a != 0:
                    if shaded:
                        d0, d1, d2 = _middle_gradient(value, gradient_state, gradient, row, col, i, j)
                        r, g, bl = _lit(dtype, r, g, bl, d0, d1, d2, flat_below, eye, directions, light_colors,
                                        halfway, ambient, diffuse, specular, shininess, whole_shininess, zero_glint,
                                        lit, highlight)
                    _over(color, transmittance, row, col, r, g, bl, t, a, floor)
            value[row, col] = values[i, j] if not (cut and not uniform and not p > 0) else dtype(np.nan)
            if shaded:
                for c in range(3):
                    gradient_state[c, row, col] = gradient[c, i, j]


@_inline
def _middle_gradient(value, gradient_state, gradient, row, col, i, j):
    """The segment's middle normal's gradient, float64: the mean of the previous sample's (gradient_state) and this
    one's, in the gradient's precision as numpy's (before + gradient) / 2; this one's alone on a ray's first."""
    kind = gradient.dtype.type
    if np.isnan(value[row, col]):
        return np.float64(gradient[0, i, j]), np.float64(gradient[1, i, j]), np.float64(gradient[2, i, j])
    two = kind(2)
    return (np.float64((kind(gradient_state[0, row, col]) + gradient[0, i, j]) / two),
            np.float64((kind(gradient_state[1, row, col]) + gradient[1, i, j]) / two),
            np.float64((kind(gradient_state[2, row, col]) + gradient[2, i, j]) / two))


@_inline
def _lit(dtype, r, g, b, d0, d1, d2, flat_below, eye, directions, light_colors, halfway, ambient, diffuse, specular,
         shininess, whole_shininess, zero_glint, lit, highlight):
    """One sample's colour (r, g, b in the precision `dtype`) under blend_shaded's Blinn-Phong with the gradient
    (d0, d1, d2): unchanged where the gradient's norm is at most flat_below."""
    norm = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if norm <= flat_below:
        return r, g, b
    n0, n1, n2 = -d0 / norm, -d1 / norm, -d2 / norm
    if eye[0] * n0 + eye[1] * n1 + eye[2] * n2 < 0:
        n0, n1, n2 = -n0, -n1, -n2
    for c in range(3):
        lit[c] = ambient
        highlight[c] = 0.0
    for light in range(directions.shape[0]):
        facing = directions[light, 0] * n0 + directions[light, 1] * n1 + directions[light, 2] * n2
        facing = facing if facing > 0 else 0.0
        cosine = halfway[light, 0] * n0 + halfway[light, 1] * n1 + halfway[light, 2] * n2
        glint = _power(cosine, shininess, whole_shininess) if cosine > 0 else zero_glint
        for c in range(3):
            lit[c] += diffuse * facing * light_colors[light, c]
            highlight[c] += specular * glint * light_colors[light, c]
    return (dtype(np.float64(r) * lit[0] + highlight[0]), dtype(np.float64(g) * lit[1] + highlight[1]),
            dtype(np.float64(b) * lit[2] + highlight[2]))


@_inline
def _may_cross(runs, run_count, gap, p, start, end):
    """Pixel p's ray may cross in [start, end]: extend its last run, or start a new one after a gap."""
    m = run_count[p]
    if m == 0 or (gap[p] and m < runs.shape[1]):
        runs[p, m, 0], runs[p, m, 1] = start, end
        run_count[p] = m + 1
    else:
        runs[p, m - 1, 1] = end
    gap[p] = False


@_inline
def _estimate(flat, at, n_j, u, v, iso):
    """value - iso, bilinear at (u, v) in the cell of four rays whose first corner is flat[at]."""
    a = np.float64(flat[at]) - iso
    b = np.float64(flat[at + n_j]) - iso
    c = np.float64(flat[at + 1]) - iso
    e = np.float64(flat[at + n_j + 1]) - iso
    return (1 - u) * ((1 - v) * a + v * c) + u * ((1 - v) * b + v * e)


@_inline
def _estimate_at(flat, p, t, rows, cols, tops, lefts, widths, starts, iso):
    """Pixel p's estimate (value - iso) on slice t, whose window holds its cell."""
    fr, fc = rows[p] - tops[t], cols[p] - lefts[t]
    r0, c0 = int(np.floor(fr)), int(np.floor(fc))
    return _estimate(flat, starts[t] + r0 * widths[t] + c0, widths[t], fr - r0, fc - c0, iso)


@_inline
def _refresh(begin, stop, t, rows, cols, sure, previous, before_previous, tops, lefts, widths, starts, flat, iso):
    """The estimates of pixels begin:stop on slices t - 1 and t - 2 (quiet ones, whose windows held their cell)."""
    for p in range(begin, stop):
        if np.isnan(sure[p]):
            previous[p] = _estimate_at(flat, p, t - 1, rows, cols, tops, lefts, widths, starts, iso)
            before_previous[p] = _estimate_at(flat, p, t - 2, rows, cols, tops, lefts, widths, starts, iso)


@_inline
def _quiet(lo, hi, lo1, hi1, along, width, safety, slack):
    """+1 (-1) where every estimate in the hull [lo, hi] of a cell's corners, after one in [lo1, hi1] (the slice
    before), lies above (below) iso beyond the widest margin a pixel of the cell could take (width, and the chord
    bound from `along`, the largest |second difference| along k of its corners, which bounds each pixel's: its
    estimates are the same bilinear weights of them): the interval cannot cross for any pixel of the cell; else
    0. `slack` bounds what rounding the pixels' own arithmetic can take them out of these bounds by."""
    wide = width + safety * (along + slack) / 8 + slack
    return (1 if min(lo, lo1) > wide else 0) - (1 if max(hi, hi1) < -wide else 0)


@_inline
def _cell_bounds(heights, widths, tops, lefts, starts, flat, first, last, iso, scale, safety, rounding, scratch, quiet):
    """Per slice and cell of four rays (cell (i, j) of slice t at cell_starts[t] + i (widths[t] - 1) + j), for
    slices first..last - 1: the bilinear bound from the largest second difference across the rays at its corners (at
    each corner the larger of the two axes'), and whether the cell is quiet (_quiet) where the windows of the two slices
    before held it too (0 where not; slices first - 2 and first - 1 are there for it). Once per slice: there are
    several pixels to a cell. Row by row, in straight loops (no call taking an array: numba would count
    references on it per call), into the caller's scratch (the bounds, a float a cell) and quiet (a byte a cell),
    kept from call to call: fresh arrays of this size cost more in page faults than all the loops. Slices' cells
    are their own, so calls over disjoint slices may run at once. scale: the largest |value - iso| of the batch's
    slices from first - 2 on (a pixel's bilinear weights and second difference, rounded, leave the corners'
    bounds by a few ulps of it)."""
    count = heights.shape[0]
    cell_starts = np.zeros(count + 1, dtype=np.int64)
    for t in range(count):
        cell_starts[t + 1] = cell_starts[t] + max(heights[t] - 1, 1) * max(widths[t] - 1, 1)
    cell_width = scratch[:cell_starts[count]]
    quiet[cell_starts[first]:cell_starts[last]] = 0
    widest = max(widths.max(), 1)
    slack = _HULL_SLACK * scale
    above, here, below = np.zeros(widest), np.zeros(widest), np.zeros(widest)
    curve_above, curve_here = np.zeros(widest), np.zeros(widest)
    for t in range(first, last):
        n_i, n_j, base, cells = heights[t], widths[t], starts[t], cell_starts[t]
        for j in range(n_j):
            here[j] = np.float64(flat[base + j])
        for i in range(n_i):
            # rows i - 1, i, i + 1 in above, here, below; the curvature of rows i - 1 and i in curve_above, curve_here
            if i + 1 < n_i:
                at = base + (i + 1) * n_j
                for j in range(n_j):
                    below[j] = np.float64(flat[at + j])
            if 0 < i < n_i - 1:
                for j in range(n_j):
                    curve_here[j] = abs(above[j] - 2 * here[j] + below[j])
            else:
                curve_here[:n_j] = 0.0
            for j in range(1, n_j - 1):
                curve_here[j] = max(curve_here[j], abs(here[j - 1] - 2 * here[j] + here[j + 1]))
            if i > 0:  # the cells between rows i - 1 and i
                to = cells + (i - 1) * (n_j - 1)
                for j in range(n_j - 1):
                    largest = max(max(curve_above[j], curve_here[j]), max(curve_above[j + 1], curve_here[j + 1]))
                    cell_width[to + j] = safety * 2 * largest / 8 + rounding
            above, here, below = here, below, above
            curve_above, curve_here = curve_here, curve_above
        if t < 2:
            continue
        # the same cell on the two slices before: its place in their windows
        di1, dj1 = tops[t] - tops[t - 1], lefts[t] - lefts[t - 1]
        di2, dj2 = tops[t] - tops[t - 2], lefts[t] - lefts[t - 2]
        n_j1, n_j2 = widths[t - 1], widths[t - 2]
        j_lo = max(max(0, -dj1), -dj2)
        j_hi = min(min(n_j - 1, n_j1 - 1 - dj1), n_j2 - 1 - dj2)
        for i in range(n_i - 1):
            i1, i2 = i + di1, i + di2
            if not (0 <= i1 < heights[t - 1] - 1 and 0 <= i2 < heights[t - 2] - 1):
                continue
            to, at = cells + i * (n_j - 1), base + i * n_j
            at1, at2 = starts[t - 1] + i1 * n_j1 + dj1, starts[t - 2] + i2 * n_j2 + dj2
            for j in range(j_lo, j_hi):
                # the pixels' corners, as they take them (value - iso, float64), on this slice and the two before
                a, b = np.float64(flat[at + j]) - iso, np.float64(flat[at + n_j + j]) - iso
                c, e = np.float64(flat[at + j + 1]) - iso, np.float64(flat[at + n_j + j + 1]) - iso
                a1, b1 = np.float64(flat[at1 + j]) - iso, np.float64(flat[at1 + n_j1 + j]) - iso
                c1, e1 = np.float64(flat[at1 + j + 1]) - iso, np.float64(flat[at1 + n_j1 + j + 1]) - iso
                a2, b2 = np.float64(flat[at2 + j]) - iso, np.float64(flat[at2 + n_j2 + j]) - iso
                c2, e2 = np.float64(flat[at2 + j + 1]) - iso, np.float64(flat[at2 + n_j2 + j + 1]) - iso
                along = max(max(abs(a - 2 * a1 + a2), abs(b - 2 * b1 + b2)),
                            max(abs(c - 2 * c1 + c2), abs(e - 2 * e1 + e2)))
                quiet[to + j] = _quiet(min(min(a, b), min(c, e)), max(max(a, b), max(c, e)),
                                       min(min(a1, b1), min(c1, e1)), max(max(a1, b1), max(c1, e1)), along,
                                       cell_width[to + j], safety, slack)
    return cell_starts, cell_width, quiet


# iso_bracket's cell modes: how its pixels' estimates stand after the last slice
_FRESH, _QUIET_ABOVE, _QUIET_BELOW, _OUTSIDE = 0, 1, -1, 2
# Slack on the cell test's bounds, relative to the largest |value - iso| of the slices: the pixels' bilinear
# weights and second differences, rounded, may leave the corners' hulls by a few ulps of it
_HULL_SLACK = 1e-12


@_jit
def iso_bracket_bounds(heights, widths, tops, lefts, starts, flat, first, last, iso, scale, safety, rounding, scratch,
                       quiet_cells):
    """iso_bracket's per-cell bounds and quiet tests for slices first..last - 1 of a batch (_cell_bounds):
    (cell_starts, cell_width, quiet_cells), computed once for every cell, before the cells are walked (on
    threads: iso_bracket)."""
    return _cell_bounds(heights, widths, tops, lefts, starts, flat, first, last, iso, scale, safety, rounding, scratch,
                        quiet_cells)


@_jit
def largest_offset(flat, start, iso):
    """_cell_bounds' scale, a bound on |value - iso|: the largest of |iso| and |flat[s]| + |iso|, s from start on."""
    scale = abs(iso)
    for s in range(start, flat.shape[0]):
        scale = max(scale, abs(np.float64(flat[s])) + abs(iso))
    return scale


@_jit
def open_ray(sure, rows, cols, row_above, row_below, col_left, col_right, start):
    """modes.iso's finished test: a pixel (from `start` on, then from 0) whose ray has not surely crossed (sure not
    finite) and whose intermediate coordinates lie in (row_above, row_below) x (col_left, col_right); -1 where
    there is none."""
    count = sure.shape[0]
    for n in range(count):
        p = start + n if start + n < count else start + n - count
        if not np.isfinite(sure[p]) and row_above < rows[p] < row_below and col_left < cols[p] < col_right:
            return p
    return -1


@_jit
def iso_bracket(cell_starts, cell_width, quiet_cells, cell_first, cell_last, cells, cell_row, cell_col, cell_span_lo,
                cell_span_hi, cell_mode, rows, cols, runs, run_count, gap, sure, side, bend, previous, before_previous,
                span_in, span_out, tops, lefts, heights, widths, starts, flat, ks, first, dk, iso, safety):
    """modes.iso's bracket for a batch of slices: each final pixel's ray (at intermediate-image coordinates rows,
    cols: fixed along the ray) gets the slice's value bilinearly from the four intermediate rays around it,
    within the bilinear error bound (h_i^2 |f_ii| + h_j^2 |f_jj|) / 8, the second differences of the samples
    across the rays standing for h^2 |f''| (times `safety`).

    Along its own estimates a pixel's ray may cross iso between the last slice and this one when they come
    within that bound of it, widened, where the estimates turn (a difference changes sign: an extremum
    may lie between), by the chord bound h_k^2 |f_kk| / 8 from their second difference (times `safety`);
    a turn is seen one interval late, so such a ray may cross from the slice before the last. A pixel a
    corner of which is not sampled here (the box's edge) may always cross. The intervals where a ray may
    cross are kept as runs of consecutive ones, `runs[p, m] = (start, end)` (the last run takes in every
    later one once all are used). Once its estimates have passed to the other side of iso beyond the bound
    the ray surely crossed (`sure`). `bend` keeps the largest |f_kk| (per k^2, times `safety`) where the ray
    may cross: the margin the refinement on the ray widens its chords by. Only samples in the k interval
    [span_in, span_out] that the pixel's ray keeps (a crop box, clip planes; +-inf: all) count, and an
    interval that crosses an end of it may always cross.

    Slice s is flat[starts[s]:] (heights[s] x widths[s], C order) with its window at (tops[s], lefts[s]) and
    its k ks[s]; those before `first` are the last two of the previous call's, for the hulls below only. The
    pixels come grouped by their cell of four intermediate rays: cells[g]:cells[g + 1], all at
    floor(rows) = cell_row[g], floor(cols) = cell_col[g], each cell taking the batch's slices one after
    another (its pixels' state read once a batch, not once a slice). This call walks cells cell_first..cell_last-1,
    with the batch's bounds from iso_bracket_bounds: each cell's pixels are its own, so calls over disjoint cells
    may run at once, and the bits do not depend on how the cells are split.

    Most of the work is settled a cell at a time, with the bits of each pixel's own (the tests hold them to
    it: a cell per pixel, cell_span_lo = inf, is the plain form). A pixel's estimate lies in the hull of its
    cell's four corners (min, max). Where the window holds the cell on this slice and the two before, and
    every pixel's kept span ([cell_span_lo, cell_span_hi] of them all) holds the interval, the hulls bound
    each pixel's last three estimates, so their second difference, so the widest margin any pixel can take
    here (_quiet): if they put this slice and the last beyond it on one side of iso, every pixel finds that
    its interval cannot cross (a gap), that it is on that side (side) or, started on the other, that it
    surely crossed (sure); nothing else of its state changes but its last two estimates. Such a slice
    ("quiet") costs the cell its hull; the first of a stretch of them sets gap, side and sure per pixel, and
    the pixels' last estimates are computed again from the two slices before the first that is not quiet
    (cell_mode keeps, per cell, whether they are stale after the last slice, _QUIET_ABOVE, _QUIET_BELOW;
    none, _OUTSIDE; or as the pixels left them, _FRESH). A cell wholly outside the window sets its pixels'
    estimates to none once. Every other slice takes each pixel on its own.
    """
    count = ks.shape[0]
    for g in range(cell_first, cell_last):
        begin, stop = cells[g], cells[g + 1]
        alive = False
        for p in range(begin, stop):
            alive = alive or np.isnan(sure[p])
        if not alive:
            continue
        row, col, span_lo, span_hi, mode = cell_row[g], cell_col[g], cell_span_lo[g], cell_span_hi[g], cell_mode[g]
        spans = span_lo > -np.inf or span_hi < np.inf  # some pixel's ray is cut
        held1, held2 = False, False  # the window held the cell on the slice before, and the one before that
        for t in range(max(first - 2, 0), count):
            k, n_i, n_j, base = ks[t], heights[t], widths[t], starts[t]
            i0, j0 = row - tops[t], col - lefts[t]  # the cell's first corner in the window
            kept = span_lo <= min(k - dk, k) and max(k - dk, k) <= span_hi
            held = kept and 0 <= i0 and i0 + 1 < n_i and 0 <= j0 and j0 + 1 < n_j
            quiet = 0
            if t >= first and held and held1 and held2:
                quiet = quiet_cells[cell_starts[t] + i0 * (n_j - 1) + j0]
            if quiet != 0 and quiet != mode:  # the first quiet slice of a stretch
                if mode == _QUIET_ABOVE or mode == _QUIET_BELOW:
                    _refresh(begin, stop, t, rows, cols, sure, previous, before_previous, tops, lefts, widths, starts,
                             flat, iso)
                for p in range(begin, stop):  # each pixel's two estimates before must be there
                    if np.isnan(sure[p]) and (np.isnan(previous[p]) or np.isnan(before_previous[p])):
                        quiet = 0
                mode = quiet
                if quiet != 0:
                    for p in range(begin, stop):
                        if np.isnan(sure[p]):
                            gap[p] = True
                            if side[p] == 0:
                                side[p] = quiet
                            elif side[p] == -quiet:
                                sure[p] = k
            if t >= first and quiet == 0:
                outside = kept and (i0 <= -2 or i0 >= n_i or j0 <= -2 or j0 >= n_j)  # no pixel's corner in it
                if mode == _QUIET_ABOVE or mode == _QUIET_BELOW:
                    if not outside:
                        _refresh(begin, stop, t, rows, cols, sure, previous, before_previous, tops, lefts, widths,
                                 starts, flat, iso)
                    mode = _FRESH
                if outside:
                    if mode != _OUTSIDE:
                        for p in range(begin, stop):
                            previous[p], before_previous[p] = np.nan, np.nan
                        mode = _OUTSIDE
                    held2, held1 = held1, held
                    continue
                mode = _FRESH
                # each pixel on its own (written out here, not called: an inlined function taking this many
                # arrays pays numba's reference counts on each of them per call, 7x the loop's cost)
                if held:  # the window holds the cell, every pixel's span the interval: one cell's corners, bound
                    at = base + i0 * n_j + j0
                    a, b = np.float64(flat[at]) - iso, np.float64(flat[at + n_j]) - iso
                    c, e = np.float64(flat[at + 1]) - iso, np.float64(flat[at + n_j + 1]) - iso
                    cell_bound = cell_width[cell_starts[t] + i0 * (n_j - 1) + j0]
                for p in range(begin, stop):
                    if not np.isnan(sure[p]):
                        continue
                    entering = False
                    if held:
                        # rows[p] - row is fr - r0 below (both exact): the pixel's place in the cell
                        u, v = rows[p] - row, cols[p] - col
                        estimate = (1 - u) * ((1 - v) * a + v * c) + u * ((1 - v) * b + v * e)
                        width = cell_bound
                    else:
                        if spans and (span_in[p] > -np.inf or span_out[p] < np.inf):
                            if not span_in[p] <= k <= span_out[p]:  # off the kept ray: what it may hold there is not
                                if min(k - dk, k) <= span_out[p] and max(k - dk, k) >= span_in[p]:
                                    _may_cross(runs, run_count, gap, p, k - dk, k)  # a kept end inside: may cross
                                previous[p], before_previous[p] = np.nan, np.nan
                                continue
                            entering = not span_in[p] <= k - dk <= span_out[p]
                        fr, fc = rows[p] - tops[t], cols[p] - lefts[t]
                        r0, c0 = int(np.floor(fr)), int(np.floor(fc))
                        if fr < 0 or fc < 0 or r0 + 1 >= n_i or c0 + 1 >= n_j:
                            if fr > -1 and fc > -1 and r0 < n_i and c0 < n_j:  # beside the window: the box's edge
                                _may_cross(runs, run_count, gap, p, k - dk, k)
                            previous[p], before_previous[p] = np.nan, np.nan
                            continue
                        estimate = _estimate(flat, base + r0 * n_j + c0, n_j, fr - r0, fc - c0, iso)
                        width = cell_width[cell_starts[t] + r0 * (n_j - 1) + c0]
                    p1, p2 = previous[p], before_previous[p]
                    if np.isnan(p1):  # the ray's first sample inside the window
                        if entering or abs(estimate) <= width:
                            _may_cross(runs, run_count, gap, p, k - dk, k)
                    else:
                        if np.isnan(p2) and abs(p1) <= width + abs(estimate - p1):
                            # the second sample: the ray may have crossed between the box's face and its first
                            # sample, up to a slice before it, where no sample was; its slope stands for what it
                            # did there
                            _may_cross(runs, run_count, gap, p, k - 2 * dk, k - dk)
                        turns = np.isnan(p2) or (p1 - p2) * (estimate - p1) <= 0
                        along = 0.0 if np.isnan(p2) else abs(estimate - 2 * p1 + p2)
                        wide = width + (safety * along / 8 if turns else 0.0)
                        if min(p1, estimate) - wide <= 0 and max(p1, estimate) + wide >= 0:
                            _may_cross(runs, run_count, gap, p, k - 2 * dk if turns else k - dk, k)
                            if turns:
                                bend[p] = max(bend[p], safety * along / (dk * dk))
                        else:
                            gap[p] = True
                        if side[p] > 0 and estimate < -width:
                            sure[p] = k
                        elif side[p] < 0 and estimate > width:
                            sure[p] = k
                    if side[p] == 0:
                        if estimate > width:
                            side[p] = 1
                        elif estimate < -width:
                            side[p] = -1
                    before_previous[p], previous[p] = p1, estimate
            held2, held1 = held1, held
        cell_mode[g] = mode


@_jit
def _run(row, start, count, buffer):
    """row[(start + b) mod len(row)] for b < count, as a contiguous array: a view of the row where the run does not
    wrap around the period, else the run copied into buffer (two slice copies where it wraps once)."""
    m = len(row)
    if start >= 0 and start + count <= m:
        return row[start:start + count]
    at = start % m
    if count <= m:
        first = min(count, m - at)
        buffer[:first] = row[at:at + first]
        buffer[first:count] = row[:count - first]
        return buffer[:count]
    for b in range(count):
        buffer[b] = row[at]
        at = at + 1 if at + 1 < m else 0
    return buffer[:count]


# Columns per visibility chunk: a row's differences are taken over the runs of chunks that hold a visible value
# (S2: 29 % of the samples) and the rest is zeroed; 16-64 measured alike, fewer leave the loops short
_CHUNK = 32


@_jit
def _differences_8(arrays, at_row, at_col, start, stop, k, lo, hi, along_ray, k_values, a, out_i, out_j, out_k):
    """Columns start..stop of a row at half-width 4. Stream s is arrays[s][at_row[s], at_col[s] + b] for column b:
    0 the centre row from 4 columns before (its own differences across the columns), 1-4 and 5-8 the rows t above
    and below, and where along_ray 9-12 and 13-16 the slices t ahead and behind along the ray (else d/dk is
    k_values[a], render.gradients = "slice"). Indexed in place, with unsigned indices (no negative-index
    wraparound to test), so no view is made per row and the loop is one straight loop in the planes' type, which
    LLVM vectorizes (8 float32 lanes with AVX2). Compiled once for each along_ray (numba.literally: a test of it
    in the loop measured 25 % slower)."""
    c0, c1, c2, c3, per_k, sl_i, sl_j, s_i, s_j, s_k, zero = k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8], \
        k[9], k[10]
    w_, u1_, u2_, u3_, u4_, d1_, d2_, d3_, d4_ = arrays[0], arrays[1], arrays[2], arrays[3], arrays[4], arrays[5], \
        arrays[6], arrays[7], arrays[8]
    f1_, f2_, f3_, f4_, g1_, g2_, g3_, g4_ = arrays[9], arrays[10], arrays[11], arrays[12], arrays[13], arrays[14], \
        arrays[15], arrays[16]
    rw, ru1, ru2, ru3, ru4 = np.uint64(at_row[0]), np.uint64(at_row[1]), np.uint64(at_row[2]), \
        np.uint64(at_row[3]), np.uint64(at_row[4])
    rd1, rd2, rd3, rd4 = np.uint64(at_row[5]), np.uint64(at_row[6]), np.uint64(at_row[7]), np.uint64(at_row[8])
    rf1, rf2, rf3, rf4 = np.uint64(at_row[9]), np.uint64(at_row[10]), np.uint64(at_row[11]), np.uint64(at_row[12])
    rg1, rg2, rg3, rg4 = np.uint64(at_row[13]), np.uint64(at_row[14]), np.uint64(at_row[15]), np.uint64(at_row[16])
    cw, cu1, cu2, cu3, cu4 = np.uint64(at_col[0]), np.uint64(at_col[1]), np.uint64(at_col[2]), \
        np.uint64(at_col[3]), np.uint64(at_col[4])
    cd1, cd2, cd3, cd4 = np.uint64(at_col[5]), np.uint64(at_col[6]), np.uint64(at_col[7]), np.uint64(at_col[8])
    cf1, cf2, cf3, cf4 = np.uint64(at_col[9]), np.uint64(at_col[10]), np.uint64(at_col[11]), np.uint64(at_col[12])
    cg1, cg2, cg3, cg4 = np.uint64(at_col[13]), np.uint64(at_col[14]), np.uint64(at_col[15]), np.uint64(at_col[16])
    one, two, three, four = np.uint64(1), np.uint64(2), np.uint64(3), np.uint64(4)
    row, first = np.uint64(a), np.uint64(start)
    along_ray = numba.literally(along_ray)
    for t in range(stop - start):
        b = first + np.uint64(t)
        x = cw + b + four  # the centre sample
        value = w_[rw, x]
        seen = (value >= lo) & (value <= hi)
        di = (c0 * (u1_[ru1, cu1 + b] - d1_[rd1, cd1 + b]) + c1 * (u2_[ru2, cu2 + b] - d2_[rd2, cd2 + b])
              + c2 * (u3_[ru3, cu3 + b] - d3_[rd3, cd3 + b]) + c3 * (u4_[ru4, cu4 + b] - d4_[rd4, cd4 + b]))
        dj = (c0 * (w_[rw, x + one] - w_[rw, x - one]) + c1 * (w_[rw, x + two] - w_[rw, x - two])
              + c2 * (w_[rw, x + three] - w_[rw, x - three]) + c3 * (w_[rw, x + four] - w_[rw, x - four]))
        if along_ray:
            dr = (c0 * (f1_[rf1, cf1 + b] - g1_[rg1, cg1 + b]) + c1 * (f2_[rf2, cf2 + b] - g2_[rg2, cg2 + b])
                  + c2 * (f3_[rf3, cf3 + b] - g3_[rg3, cg3 + b]) + c3 * (f4_[rf4, cf4 + b] - g4_[rg4, cg4 + b]))
            dk = dr * per_k - sl_i * di - sl_j * dj
        else:
            dk = k_values[row, b] + zero
        out_i[b] = di * s_i if seen else zero
        out_j[b] = dj * s_j if seen else zero
        out_k[b] = dk * s_k if seen else zero


@_jit
def _differences_any(wide, rows, half, along_ray, k_row, k, lo, hi, out_i, out_j, out_k):
    """One run of a row at any half-width (rows: t above, t below, t ahead, t behind for t = 1..half, the last
    two only along_ray; else k_row holds d/dk), the same arithmetic in the same order as _differences_8."""
    per_k, sl_i, sl_j, s_i, s_j, s_k, zero = k[4 * half], k[4 * half + 1], k[4 * half + 2], k[4 * half + 3], \
        k[4 * half + 4], k[4 * half + 5], k[4 * half + 6]
    for b in range(len(out_i)):
        value = wide[b + half]
        di = k[0] * (rows[0, b] - rows[half, b])
        dj = k[0] * (wide[b + half + 1] - wide[b + half - 1])
        for t in range(1, half):
            di = di + k[t] * (rows[t, b] - rows[half + t, b])
            dj = dj + k[t] * (wide[b + half + t + 1] - wide[b + half - t - 1])
        if along_ray:
            dr = k[0] * (rows[2 * half, b] - rows[3 * half, b])
            for t in range(1, half):
                dr = dr + k[t] * (rows[2 * half + t, b] - rows[3 * half + t, b])
            dk = dr * per_k - sl_i * di - sl_j * dj
        else:
            dk = k_row[b] + zero
        seen = (value >= lo) & (value <= hi)
        out_i[b] = di * s_i if seen else zero
        out_j[b] = dj * s_j if seen else zero
        out_k[b] = dk * s_k if seen else zero


@_jit
def difference_gradient(planes, whole_i, whole_j, first_i, first_j, m_i, m_j, coefficients, scale_i, scale_j,
                        along_ray, slope_i, slope_j, per_k, k_values, lo, hi, axes, inverse_spacing, start, stop, out):
    """One slice window's gradient by central differences (fdrender.renderer.gradients.difference_gradient, its
    numpy reference, says what each argument is and the arithmetic: in the planes' type, in the same order), stored
    in out's type, 0 where the value is outside [lo, hi]. A row at a time: the differences are taken over the
    runs of _CHUNK columns that hold a visible value, the rest zeroed; rows with nothing visible are zeroed whole.
    Half-width 4 (the default), along the ray or in the slice alone, reads the planes in place (_differences_8),
    each stencil row a contiguous run, copied only in a row where some window wraps around the period; other
    half-widths copy the rows into one array for a general loop (_differences_any). Only the window's rows
    start .. stop - 1 (of out, whole: a view of some of its rows would not be C-contiguous, and numba's code for
    such arrays took 3x as long). Returns largest_gradient of those rows, folded in row by row while the row is in
    cache (a pass of its own re-read the window: 11 % of S2's compositing thread)."""
    half = len(coefficients)
    mid = len(planes) // 2  # the window's slice; its neighbours along the ray around it (along_ray)
    centre = planes[mid]
    width = out.shape[2]
    axis_i, axis_j, axis_k = axes[0], axes[1], axes[2]
    fast = half == 4  # _differences_8
    streams = 17 if along_ray else 9
    wide_buffer = np.empty(width + 2 * half, dtype=centre.dtype)
    rows = np.empty((4 * half + 2, width + 2 * half), dtype=centre.dtype)  # the last: _run's buffer
    chunks = (width + _CHUNK - 1) // _CHUNK
    flags = np.empty(chunks + 1, dtype=np.int32)
    flags[chunks] = -1  # a sentinel that ends the last run
    # the constants in the planes' type: coefficients, then per_k, the slopes per zoomed sample, the scales to world
    k = np.empty(4 * half + 7, dtype=centre.dtype)
    for t in range(half):
        k[t] = coefficients[t]
    n = 4 * half
    k[n], k[n + 1], k[n + 2] = per_k, slope_i * scale_i, slope_j * scale_j
    k[n + 3], k[n + 4], k[n + 5] = scale_i * inverse_spacing[axis_i], scale_j * inverse_spacing[axis_j], \
        inverse_spacing[axis_k]
    k[n + 6] = 0
    if fast:  # _differences_8 reads them after the 4 coefficients
        k[4], k[5], k[6], k[7], k[8], k[9], k[10] = k[n], k[n + 1], k[n + 2], k[n + 3], k[n + 4], k[n + 5], k[n + 6]
    # [lo, hi] in the planes' type with the same members: value >= lo exactly where value >= lo rounded up
    bounds = np.empty(2, dtype=centre.dtype)
    bounds[0], bounds[1] = lo, hi
    if bounds[0] < lo:
        bounds[0] = np.nextafter(bounds[0], bounds[0] + np.inf)
    if bounds[1] > hi:
        bounds[1] = np.nextafter(bounds[1], bounds[1] - np.inf)
    lo_, hi_ = bounds[0], bounds[1]
    # _differences_8's streams: in the planes (where no window of the row wraps), or copied into rows
    if fast and along_ray:
        arrays = (centre, centre, centre, centre, centre, centre, centre, centre, centre, planes[mid + 1],
                  planes[mid + 2], planes[mid + 3], planes[mid + 4], planes[mid - 1], planes[mid - 2], planes[mid - 3],
                  planes[mid - 4])
    else:
        arrays = (centre, centre, centre, centre, centre, centre, centre, centre, centre, centre, centre, centre,
                  centre, centre, centre, centre, centre)
    copies = (rows, rows, rows, rows, rows, rows, rows, rows, rows, rows, rows, rows, rows, rows, rows, rows, rows)
    at_row, at_col = np.empty(17, dtype=np.int64), np.empty(17, dtype=np.int64)
    copied_row, copied_col = np.arange(17), np.zeros(17, dtype=np.int64)
    lanes = np.zeros(8)
    for a in range(start, stop):
        r = (first_i + a + whole_i[mid]) % m_i
        c = first_j + whole_j[mid]
        wide = _run(centre[r], c - half, width + 2 * half, wide_buffer)
        out_i, out_j, out_k = out[axis_i, a], out[axis_j, a], out[axis_k, a]
        seen = np.int32(0)
        for chunk in range(chunks):
            flag = np.int32(0)
            for b in range(chunk * _CHUNK, min(chunk * _CHUNK + _CHUNK, width)):
                value = wide[half + b]
                flag |= np.int32((value >= lo_) & (value <= hi_))
            flags[chunk] = flag
            seen |= flag
        if seen == 0:
            out_i[:] = 0
            out_j[:] = 0
            out_k[:] = 0
            continue
        wraps = False
        if fast:
            at_row[0], at_col[0] = r, c - half
            for t in range(half):
                at_row[1 + t], at_col[1 + t] = (r + t + 1) % m_i, c
                at_row[5 + t], at_col[5 + t] = (r - t - 1) % m_i, c
                if along_ray:
                    q, q_ = mid + t + 1, mid - t - 1
                    at_row[9 + t], at_col[9 + t] = (first_i + a + whole_i[q]) % m_i, first_j + whole_j[q]
                    at_row[13 + t], at_col[13 + t] = (first_i + a + whole_i[q_]) % m_i, first_j + whole_j[q_]
            for stream in range(streams):
                count = width + 2 * half if stream == 0 else width
                wraps |= at_col[stream] < 0 or at_col[stream] + count > m_j
            if wraps:
                for stream in range(streams):
                    count = width + 2 * half if stream == 0 else width
                    rows[stream, :count] = _run(arrays[stream][at_row[stream]], at_col[stream], count,
                                                rows[4 * half + 1])
        else:
            for t in range(half):
                rows[t, :width] = _run(centre[(r + t + 1) % m_i], c, width, rows[4 * half + 1])
                rows[half + t, :width] = _run(centre[(r - t - 1) % m_i], c, width, rows[4 * half + 1])
                if along_ray:
                    q, q_ = mid + t + 1, mid - t - 1
                    rows[2 * half + t, :width] = _run(planes[q][(first_i + a + whole_i[q]) % m_i],
                                                      first_j + whole_j[q], width, rows[4 * half + 1])
                    rows[3 * half + t, :width] = _run(planes[q_][(first_i + a + whole_i[q_]) % m_i],
                                                      first_j + whole_j[q_], width, rows[4 * half + 1])
        first = 0
        for chunk in range(1, chunks + 1):
            if flags[chunk] == flags[first]:
                continue
            s, e = first * _CHUNK, min(chunk * _CHUNK, width)
            if flags[first] == 0:
                out_i[s:e] = 0
                out_j[s:e] = 0
                out_k[s:e] = 0
            elif fast:  # along_ray as a constant: _differences_8 is compiled once with each (no test in its loop)
                streams_, rows_, cols_ = (copies, copied_row, copied_col) if wraps else (arrays, at_row, at_col)
                if along_ray:
                    _differences_8(streams_, rows_, cols_, s, e, k, lo_, hi_, True, k_values, a, out_i, out_j, out_k)
                else:
                    _differences_8(streams_, rows_, cols_, s, e, k, lo_, hi_, False, k_values, a, out_i, out_j, out_k)
            else:
                _differences_any(wide[s:e + 2 * half], rows[:4 * half, s:e], half, along_ray,
                                 k_values[0 if along_ray else a, s:e], k, lo_, hi_, out_i[s:e], out_j[s:e], out_k[s:e])
            first = chunk
        _row_largest(out[0, a], out[1, a], out[2, a], lanes)  # a zeroed row (nothing visible) adds nothing
    return _lanes_largest(lanes)


@_inline
def _lagrange(x, start, size, out):
    """Lagrange weights at x of the nodes start .. start + size - 1."""
    for a in range(size):
        weight = 1.0
        for b in range(size):
            if b != a:
                weight *= (x - (start + b)) / (a - b)
        out[a] = weight


@_jit
def lagrange_weights(positions, order, first, weights):
    """Per position: the first node of its centred stencil of `order` nodes, floor(x) - (order - 1) // 2, and
    the Lagrange weights at x of that stencil (the slices' windows move by whole samples, so these hold for
    every window whose stencil lies inside it)."""
    for p in range(positions.shape[0]):
        x = positions[p]
        first[p] = int(np.floor(x)) - (order - 1) // 2
        _lagrange(x, first[p], order, weights[p])


# Window samples per block edge of sample_on_rays' value ranges.
_RANGE_BLOCK = 8
# The largest sum of |weights| of a 4 x 4 cubic Lagrange stencil between its middle nodes: per axis 1 + t (1 - t)
# at t in [0, 1) (its two negative weights sum to -t (1 - t) / 2), at most 1.25; the margin covers rounding.
_CUBIC_REACH = 1.25**2 * (1 + 1e-9)
# A relative margin for the interpolant rounded to float32 (half a step: 2^-24) or float64, with room to spare.
_OUT_ROUNDING = 2.0**-22


@_jit
def _block_ranges(value, lo, hi):
    """lo, hi: the least and largest of the window's samples in each _RANGE_BLOCK-square block (-inf, inf where a
    block holds a NaN, which is never skipped)."""
    n_i, n_j = value.shape
    lo[:] = np.inf
    hi[:] = -np.inf
    for a in range(n_i):
        row = value[a]
        ba = a // _RANGE_BLOCK
        for bb in range(lo.shape[1]):
            least, largest = lo[ba, bb], hi[ba, bb]
            for b in range(bb * _RANGE_BLOCK, min(n_j, (bb + 1) * _RANGE_BLOCK)):
                x = np.float64(row[b])
                least = min(least, x)
                largest = max(largest, x)
                if x != x:
                    least, largest = -np.inf, np.inf
            lo[ba, bb], hi[ba, bb] = least, largest


@_jit
def _block_sides(block_lo, block_hi, visible_lo, visible_hi, sides):
    """sides[di, dj, a, b]: whether the interpolant of any stencil inside the blocks a .. a + di, b .. b + dj (of
    _block_ranges) misses [visible_lo, visible_hi]: -1 below it, 1 above it, 0 where it may not. Its reach beyond
    the blocks' samples is the cubic's largest sum of |weights|, and it is rounded to out's precision (float32:
    half a step is 2^-24 of it). A 4-sample stencil spans one block or two on each axis: made once per window,
    each ray looks its side up."""
    blocks_i, blocks_j = block_lo.shape
    for di in range(2):
        for dj in range(2):
            for a in range(blocks_i - di):
                for b in range(blocks_j - dj):
                    least = min(min(block_lo[a, b], block_lo[a, b + dj]),
                                min(block_lo[a + di, b], block_lo[a + di, b + dj]))
                    largest = max(max(block_hi[a, b], block_hi[a, b + dj]),
                                  max(block_hi[a + di, b], block_hi[a + di, b + dj]))
                    middle, half = 0.5 * (least + largest), 0.5 * (largest - least)
                    reach = _CUBIC_REACH * half
                    rounding = _OUT_ROUNDING * (abs(middle) + reach)
                    if middle + reach + rounding < visible_lo:
                        sides[di, dj, a, b] = -1
                    elif middle - reach - rounding > visible_hi:
                        sides[di, dj, a, b] = 1


@_jit
def block_sides(value, visible_lo, visible_hi):
    """_block_sides of a window's values (n_i, n_j) for sample_on_rays: (2, 2, blocks i, blocks j)."""
    n_i, n_j = value.shape
    blocks_i, blocks_j = (n_i + _RANGE_BLOCK - 1) // _RANGE_BLOCK, (n_j + _RANGE_BLOCK - 1) // _RANGE_BLOCK
    block_lo, block_hi = np.empty((blocks_i, blocks_j)), np.empty((blocks_i, blocks_j))
    sides = np.zeros((2, 2, blocks_i, blocks_j), dtype=np.int8)
    _block_ranges(value, block_lo, block_hi)
    _block_sides(block_lo, block_hi, visible_lo, visible_hi, sides)
    return sides


@_jit
def sample_on_rays(channels, top, left, rows, cols, first_i, first_j, weights_i, weights_j, k_in, k_out, c0, c1, dk,
                   transmittance, previous, visible_lo, visible_hi, bounded, sides, out, weights, width, col0, col1,
                   line0=0, line1=-1):
    """One slice window's channels (C, n_i, n_j) at each final pixel's ray (modes.composite on final rays,
    renderer/final_rays.py): the ray sits at intermediate-image coordinates (rows[p], cols[p]) (fixed along
    it), and its value there is the Lagrange interpolant through order x order window samples around it
    (first_*, weights_*: lagrange_weights of rows and cols; a stencil beside the window's edge moves inside it,
    one-sided there, and a window narrower than order uses all it has), into out[:, q] (q: below). weights[q]:
    the share of the cell [c0, c1] (k) the ray spends in its kept k interval [k_in[p], k_out[p]], per dk; 0 (and
    out 0) where it spends none or the ray is opaque (transmittance[p] == 0). Channels after the first (the
    gradient) only where the value, or the segment from previous[p] (NaN: none) to it, meets [visible_lo,
    visible_hi], where the transfer function's opacity is not 0 (elsewhere 0: nothing shows to be shaded or
    weighed). Interpolation in float64, out in its dtype.

    bounded (only where no value is kept for the next segment, the point rule): a ray whose stencil lies inside the
    window, in blocks whose samples' range, widened by the stencil's largest sum of |weights| (the interpolant's
    reach beyond them), misses [visible_lo, visible_hi], is not interpolated: its value is one well outside that range
    on the same side, invisible like the interpolant it stands for, and what is composited of it is the same
    (nothing). sides: block_sides of the window's values and that range, made once per window for every piece of
    its rows (unread where not bounded).

    The rays are image rows `width` wide (p = row * width + column); only columns col0 .. col1 - 1 are sampled,
    into out[:, q] and weights[q] at q = row * (col1 - col0) + column - col0 (the other rays keep none of the
    cell: final_rays.FinalRays.band), and only the rows line0 .. line1 - 1 (-1: to the last), the others' out and
    weights left as they are: the rows are independent, so a window's rows may be sampled in pieces, by
    different threads, with the same bits.

    Returns largest_gradient of the gradient sampled (out[1:], 0 without one), in float64, found as it is made:
    shading's reference for a flat sample, which a pass of its own would re-read."""
    n_c, n_i, n_j = channels.shape
    order = weights_i.shape[1]
    size_i, size_j = min(order, n_i), min(order, n_j)
    wr = np.empty(order)
    wc = np.empty(order)
    bounded = bounded and order == 4 and n_i > 0 and n_j > 0
    columns = col1 - col0
    largest = 0.0  # the largest squared norm of the gradient sampled
    for line in range(line0, rows.shape[0] // width if line1 < 0 else line1):  # the image rows
        for column in range(columns):
            p, q = line * width + col0 + column, line * columns + column
            w = (min(c1, k_out[p]) - max(c0, k_in[p])) / dk
            fr, fc = rows[p] - top, cols[p] - left
            if not w > 0 or transmittance[p] == 0 or n_i == 0 or n_j == 0 or fr < -1 or fc < -1 or fr > n_i or fc > n_j:
                weights[q] = 0
                for c in range(n_c):
                    out[c, q] = 0
                continue
            weights[q] = w
            si, sj = first_i[p] - top, first_j[p] - left
            inner = order == 4 and si >= 0 and si + 4 <= n_i and sj >= 0 and sj + 4 <= n_j
            if inner:  # the stencil inside the window: the weights made once, the taps unrolled (2.6x faster)
                if bounded:  # before the weights are read: most rays' bounds miss, and the reads are what they cost
                    i0, j0 = si // _RANGE_BLOCK, sj // _RANGE_BLOCK
                    side = sides[(si + 3) // _RANGE_BLOCK - i0, (sj + 3) // _RANGE_BLOCK - j0, i0, j0]
                    if side != 0:
                        out[0, q] = (visible_lo - (1 + abs(visible_lo)) if side < 0
                                     else visible_hi + (1 + abs(visible_hi)))
                        for c in range(1, n_c):
                            out[c, q] = 0
                        continue
                for a in range(4):
                    wr[a], wc[a] = weights_i[p, a], weights_j[p, a]
            else:
                si = min(max(si, 0), n_i - size_i)
                sj = min(max(sj, 0), n_j - size_j)
                _lagrange(fr, si, size_i, wr)
                _lagrange(fc, sj, size_j, wc)
            for c in range(n_c):
                if c == 1:
                    low, high = out[0, q], out[0, q]
                    if not np.isnan(previous[p]):
                        low, high = min(low, previous[p]), max(high, previous[p])
                    if high < visible_lo or low > visible_hi:
                        for d in range(1, n_c):
                            out[d, q] = 0
                        break
                total = 0.0
                if inner:
                    w0, w1, w2, w3 = wc[0], wc[1], wc[2], wc[3]
                    for a in range(4):
                        r = channels[c, si + a]
                        total += wr[a] * (w0 * np.float64(r[sj]) + w1 * np.float64(r[sj + 1])
                                          + w2 * np.float64(r[sj + 2]) + w3 * np.float64(r[sj + 3]))
                else:
                    for a in range(size_i):
                        row = 0.0
                        for b in range(size_j):
                            row += wc[b] * np.float64(channels[c, si + a, sj + b])
                        total += wr[a] * row
                out[c, q] = total
            else:  # every channel made (the loop's break leaves the gradient 0): its norm, as largest_gradient folds it
                if n_c == 4:
                    squared = _squared_norm(out[1, q], out[2, q], out[3, q])
                    largest = squared if squared > largest else largest
    return np.sqrt(largest)


@_jit
def largest_steps(samples, out):
    """out[a]: the largest |difference| of neighbouring samples along array axis a of the 3D samples (one pass,
    no temporaries; final_rays.data_gradient)."""
    n0, n1, n2 = samples.shape
    s0 = s1 = s2 = 0.0
    for a in range(n0):
        for b in range(n1):
            for c in range(n2):
                v = np.float64(samples[a, b, c])
                if a + 1 < n0:
                    s0 = max(s0, abs(np.float64(samples[a + 1, b, c]) - v))
                if b + 1 < n1:
                    s1 = max(s1, abs(np.float64(samples[a, b + 1, c]) - v))
                if c + 1 < n2:
                    s2 = max(s2, abs(np.float64(samples[a, b, c + 1]) - v))
    out[0], out[1], out[2] = s0, s1, s2


@_inline
def _series_taps(g, w, taps, weights, slopes, with_slopes):
    """The first of the w fine-grid points around grid coordinate g (not wrapped), their kernel weights and, where
    with_slopes, d/dg slopes, from the taps' polynomials (refine.KeptGrid: taps[m, a], the coefficient of tap a's
    t^(degree - m), t = 2 (g - first - w/2 + 1) - 1): Horner's steps, all w taps a step at a time."""
    first = math.ceil(g - w / 2)
    t = 2 * (g - first - (w / 2 - 1)) - 1
    degree = taps.shape[0] - 1
    for a in range(w):
        weights[a] = taps[0, a]
        slopes[a] = 0.0
    for m in range(1, degree + 1):
        if with_slopes:
            for a in range(w):
                slopes[a] = slopes[a] * t + weights[a]
        for a in range(w):
            weights[a] = weights[a] * t + taps[m, a]
    for a in range(w):
        slopes[a] = 2 * slopes[a]
    return first


@_inline
def _wrapped(first, n, w, index):
    """index[a] = (first + a) mod n for a < w: one division, the others wrap by a comparison."""
    start = first % n
    for a in range(w):
        at = start + a
        index[a] = at - n if at >= n else at


@_inline
def _plane_sums(plane, i1, l2, w, k1, d1, k2, d2, weighted, sloped, with_gradient):
    """One plane's part of series_at_points: its w rows' runs summed weighted by k1 (and by d1) into w-long
    vectors, those against k2 (and the first against d2): (s, s_slope, s_along)."""
    for c in range(w):
        weighted[c] = 0.0
        sloped[c] = 0.0
    for b in range(w):
        run = plane[i1[b], l2:l2 + w]
        weight = k1[b]
        for c in range(w):
            weighted[c] += weight * run[c]
        if with_gradient:
            slope = d1[b]
            for c in range(w):
                sloped[c] += slope * run[c]
    s, s_slope, s_along = 0.0, 0.0, 0.0
    for c in range(w):
        s += weighted[c] * k2[c]
    if with_gradient:
        for c in range(w):
            s_slope += sloped[c] * k2[c]
            s_along += weighted[c] * d2[c]
    return s, s_slope, s_along


# The series sums on LLVM's vectors. numba compiles _series_point_any's loops over the taps to scalar code (LLVM
# cannot prove the scratch arrays apart from the grid, and the runs are 8 long), which left each value at ~550 ns
# on S3's rays. _series_sums writes the same sums on vectors: a row's w grid points are loads of 4 lanes (the last
# of the rest), each tap's weight is broadcast across them, and each lane's operations and their order are
# _series_point_any's, so the bits are too (tests/test_iso_exact.py holds the two to the bit). LLVM lowers the
# vectors to whatever the machine has (AVX2: one instruction each; SSE2: two).
def _series_sums_codegen(w, with_gradient):
    """LLVM IR of _series_sums at width w: args (all scalars: a call passes nothing else) the grid's address
    (n0, n1, period + w float64, C-contiguous), its strides along 0 and 1 in bytes, n0, n1, the first grid point
    along 0 and 1 (in 0..n - 1: the others wrap by one comparison) and along 2 (its run unwrapped), t0, t1, t2,
    the taps' address ((degree + 1, w) float64, C-contiguous) and degree; returns (value, d/d0, d/d1, d/d2 before
    the scale)."""
    chunks = tuple((first, min(4, w - first)) for first in range(0, w, 4))  # each row's lanes: (first, count)

    def codegen(context, builder, signature, args):
        grid_data, stride0, stride1, n0, n1, f0, f1, l2, t0, t1, t2, taps_data, degree = args

        def constant(x):
            return ir.Constant(_I64, x)

        def wrapped(first, a, n):  # (first + a) mod n, first in 0..n - 1 and a < n
            at = builder.add(first, constant(a))
            return builder.select(builder.icmp_signed(">=", at, n), builder.sub(at, n), at)

        def lanes(vector):
            return [builder.extract_element(vector, ir.Constant(_I32, n)) for n in range(vector.type.count)]

        def broadcast(x, count):
            vector = ir.Constant(ir.VectorType(_F64, count), ir.Undefined)
            for n in range(count):
                vector = builder.insert_element(vector, x, ir.Constant(_I32, n))
            return vector

        def load(address, first, count):  # doubles first..first + count - 1 from a byte address (8-byte aligned)
            at = builder.add(address, constant(8 * first))
            return builder.load(builder.inttoptr(at, ir.VectorType(_F64, count).as_pointer()), align=8)

        def zeros():
            return [ir.Constant(ir.VectorType(_F64, count), [0.0] * count) for _, count in chunks]

        def horner(t):  # _series_taps's steps for the taps of each chunk: (weights, slopes), a vector per chunk
            starts = [constant(0)] + [load(taps_data, *c) for c in chunks] + zeros()
            entry, loop = builder.basic_block, builder.append_basic_block("horner")
            done = builder.append_basic_block("horner_done")
            builder.branch(loop)
            builder.position_at_end(loop)  # m = 1 .. degree (>= 1: KeptGrid's polynomials are of degree 10 or 17)
            phis = [builder.phi(_I64)] + [builder.phi(v.type) for v in starts[1:]]
            m, weights, slopes = phis[0], phis[1:1 + len(chunks)], phis[1 + len(chunks):]
            m_next = builder.add(m, constant(1))
            row = builder.add(taps_data, builder.mul(m_next, constant(8 * w)))
            t_all = [broadcast(t, count) for _, count in chunks]
            slopes_next = [builder.fadd(builder.fmul(slope, tc), weight) if with_gradient else slope
                           for slope, weight, tc in zip(slopes, weights, t_all)]
            weights_next = [builder.fadd(builder.fmul(weight, tc), load(row, *c))
                            for weight, tc, c in zip(weights, t_all, chunks)]
            builder.cbranch(builder.icmp_signed("<", m_next, degree), loop, done)
            for phi, start, following in zip(phis, starts, [m_next] + weights_next + slopes_next):
                phi.add_incoming(start, entry)
                phi.add_incoming(following, loop)
            builder.position_at_end(done)
            slopes_next = [builder.fmul(broadcast(ir.Constant(_F64, 2.0), count), slope)
                           for slope, (_, count) in zip(slopes_next, chunks)]
            return weights_next, slopes_next

        def dot(vectors, weights):  # sum over c of lane c times weight c, from 0.0 in order of c
            total = ir.Constant(_F64, 0.0)
            for vector, weight in zip(vectors, weights):
                for product in lanes(builder.fmul(vector, weight)):
                    total = builder.fadd(total, product)
            return total

        k0, d0 = horner(t0)
        k1, d1 = horner(t1)
        k2, d2 = horner(t2)
        k0 = [x for vector in k0 for x in lanes(vector)]
        d0 = [x for vector in d0 for x in lanes(vector)]
        k1 = [[broadcast(x, count) for _, count in chunks] for vector in k1 for x in lanes(vector)]
        d1 = [[broadcast(x, count) for _, count in chunks] for vector in d1 for x in lanes(vector)]
        rows = [builder.mul(wrapped(f1, b, n1), stride1) for b in range(w)]
        column = builder.mul(l2, constant(8))
        total = g0 = g1 = g2 = ir.Constant(_F64, 0.0)
        for a in range(w):
            plane = builder.add(grid_data, builder.add(builder.mul(wrapped(f0, a, n0), stride0), column))
            weighted, sloped = zeros(), zeros()
            for b in range(w):
                run = [load(builder.add(plane, rows[b]), *c) for c in chunks]
                weighted = [builder.fadd(x, builder.fmul(k, r)) for x, k, r in zip(weighted, k1[b], run)]
                if with_gradient:
                    sloped = [builder.fadd(x, builder.fmul(d, r)) for x, d, r in zip(sloped, d1[b], run)]
            s = dot(weighted, k2)
            total = builder.fadd(total, builder.fmul(k0[a], s))
            if with_gradient:
                g0 = builder.fadd(g0, builder.fmul(d0[a], s))
                g1 = builder.fadd(g1, builder.fmul(k0[a], dot(sloped, k2)))
                g2 = builder.fadd(g2, builder.fmul(k0[a], dot(weighted, d2)))
        return context.make_tuple(builder, signature.return_type, [total, g0, g1, g2])

    return codegen


def _series_sums(w, with_gradient):
    """The intrinsic: the value and, where with_gradient, the gradient (before the scale; else zeros) at width w."""

    def typer(typingctx, grid_data, stride0, stride1, n0, n1, f0, f1, l2, t0, t1, t2, taps_data, degree):
        integers = (grid_data, stride0, stride1, n0, n1, f0, f1, l2, taps_data, degree)
        if not (all(isinstance(a, types.Integer) for a in integers)
                and all(isinstance(a, types.Float) for a in (t0, t1, t2))):
            return None  # numba then refuses the call
        signature = types.UniTuple(types.float64, 4)(*(types.int64,) * 8, *(types.float64,) * 3, types.int64,
                                                      types.int64)
        return signature, _series_sums_codegen(w, with_gradient)

    typer.__name__ = f"_series_sums_{w}{'_gradient' if with_gradient else ''}"
    return intrinsic(typer)


_series_sums_8, _series_sums_8_gradient = _series_sums(8, False), _series_sums(8, True)
_series_sums_14, _series_sums_14_gradient = _series_sums(14, False), _series_sums(14, True)


@_inline
def _series_point(grid, period, x0, x1, x2, w, taps, scale, value, gradient, p, with_gradient):
    """series_at_points at its point p, (x0, x1, x2): value[p] and, where with_gradient, gradient[:, p] (NaN for a
    point not finite). Inlined where it is called; _series_point_vector takes scalars (the arrays' addresses,
    strides and sizes): a call's arrays are passed field by field and their references counted, which cost a
    point as much as its sums."""
    if np.isfinite(x0) and np.isfinite(x1) and np.isfinite(x2):
        total, g0, g1, g2 = _series_point_vector(grid.ctypes.data, grid.strides[0], grid.strides[1], grid.shape[0],
                                                 grid.shape[1], period, x0, x1, x2, w, taps.ctypes.data,
                                                 taps.shape[0] - 1, with_gradient)
        value[p] = total
        if with_gradient:
            gradient[0, p] = g0 * scale[0]
            gradient[1, p] = g1 * scale[1]
            gradient[2, p] = g2 * scale[2]
    else:
        value[p] = np.nan
        if with_gradient:
            gradient[0, p] = gradient[1, p] = gradient[2, p] = np.nan


@_jit
def _series_point_vector(grid_data, stride0, stride1, n0, n1, period, x0, x1, x2, w, taps_data, degree,
                         with_gradient):
    """_series_point_any's sums, a finite point, on vectors (_series_sums; KeptGrid's widths, 8 and 14): (value,
    and its gradient before the scale, or zeros)."""
    half = w // 2
    f0, f1, f2 = math.ceil(x0 - half), math.ceil(x1 - half), math.ceil(x2 - half)  # _series_taps's first
    inner = half - 1.0
    t0, t1, t2 = 2 * (x0 - f0 - inner) - 1, 2 * (x1 - f1 - inner) - 1, 2 * (x2 - f2 - inner) - 1  # and its t
    f0, f1, f2 = _wrap(f0, n0), _wrap(f1, n1), _wrap(f2, period)
    if w == 8:
        if with_gradient:
            return _series_sums_8_gradient(grid_data, stride0, stride1, n0, n1, f0, f1, f2, t0, t1, t2, taps_data,
                                           degree)
        return _series_sums_8(grid_data, stride0, stride1, n0, n1, f0, f1, f2, t0, t1, t2, taps_data, degree)
    if w != 14:
        raise ValueError("the kept grid's kernel width has no vector sums")
    if with_gradient:
        return _series_sums_14_gradient(grid_data, stride0, stride1, n0, n1, f0, f1, f2, t0, t1, t2, taps_data,
                                        degree)
    return _series_sums_14(grid_data, stride0, stride1, n0, n1, f0, f1, f2, t0, t1, t2, taps_data, degree)


@_inline
def _wrap(first, n):
    """first mod n: a comparison for a point within a period of the grid, the division only beyond."""
    if 0 <= first < n:
        return first
    if -n <= first < 0:
        return first + n
    return first - n if n <= first < 2 * n else first % n


@_jit
def _series_point_any(grid, period, x0, x1, x2, w, taps, scale, scratch, value, gradient, p, with_gradient):
    """_series_point in loops over the taps, any width: the reference the vector sums are held to, bit for bit
    (tests/test_iso_exact.py); no frame calls it. scratch: the weights and slopes per axis, the two running
    vectors (float64, w each), the wrapped indices (int64, w each)."""
    k0, k1, k2, d0, d1, d2, weighted, sloped, i0, i1 = scratch
    if not (np.isfinite(x0) and np.isfinite(x1) and np.isfinite(x2)):
        value[p] = np.nan
        if with_gradient:
            gradient[0, p] = gradient[1, p] = gradient[2, p] = np.nan
        return
    _wrapped(_series_taps(x0, w, taps, k0, d0, with_gradient), grid.shape[0], w, i0)
    _wrapped(_series_taps(x1, w, taps, k1, d1, with_gradient), grid.shape[1], w, i1)
    l2 = _series_taps(x2, w, taps, k2, d2, with_gradient) % period  # a run of the padded row
    total, g0, g1, g2 = 0.0, 0.0, 0.0, 0.0
    for a in range(w):
        plane = grid[i0[a]]
        s, s_slope, s_along = _plane_sums(plane, i1, l2, w, k1, d1, k2, d2, weighted, sloped, with_gradient)
        total += k0[a] * s
        if with_gradient:
            g0 += d0[a] * s
            g1 += k0[a] * s_slope
            g2 += k0[a] * s_along
    value[p] = total
    if with_gradient:
        gradient[0, p] = g0 * scale[0]
        gradient[1, p] = g1 * scale[1]
        gradient[2, p] = g2 * scale[2]


@_jit
def series_at_points(grid, period, points, w, taps, scale, value, gradient, with_gradient):
    """refine.KeptGrid's interpolation: at each of the points (M, 3), in fine-grid units (any real: the grid is
    periodic), sum_l grid[l] phi(g - l) over the w^3 grid points around it (value), and where with_gradient
    the same with one factor's slope, times scale[axis] (gradient (3, M)). NaN points give NaN.

    grid: (n0, n1, period + w), its last axis's first w points repeated after its period, so that the w points
    of every row a point takes are one contiguous run. Those runs are summed weighted into w-long vectors, then
    those against the last axis's weights (_series_sums, on vectors)."""
    for p in range(points.shape[0]):
        _series_point(grid, period, points[p, 0], points[p, 1], points[p, 2], w, taps, scale, value, gradient, p,
                      with_gradient)


@_inline
def _ray_point(r, s, origins, steps, k_axis, sign, offset, scale):
    """Ray r's point at s in fine-grid units: refine.Rays.points (preprocessed (z, y, x) indices), times
    scale (refine.KeptGrid.evaluate's), the same sums."""
    step = steps[r if steps.shape[0] > 1 else 0]
    along = sign * s - origins[r, k_axis]
    return (((along * step[2] + origins[r, 2]) + offset[0]) * scale[0],
            ((along * step[1] + origins[r, 1]) + offset[1]) * scale[1],
            ((along * step[0] + origins[r, 0]) + offset[2]) * scale[2])


@_inline
def _near_chord(v0, v1, length, bend, rounding):
    """refine._near: the chord from v0 to v1 (value - iso, `length` apart) comes within the margin of 0."""
    wide = bend * length * length / 8 + rounding
    return min(v0, v1) - wide <= 0 and max(v0, v1) + wide >= 0


@_inline
def _crosses(v0, v1):
    return (v0 <= 0) != (v1 <= 0)


@_inline
def _start_in_bracket(v0, v1, v2):
    """refine._cubic_root with no sample after the bracket: u in [0, 1] where the parabola through (-1, v0),
    (0, v1), (1, v2) crosses zero (v1, v2 of opposite signs; the chord's root where v0 is NaN)."""
    u = v1 / (v1 - v2)
    u = 0.5 if np.isnan(u) else min(max(u, 0.0), 1.0)
    if np.isnan(v0):
        return u
    c1, c2 = (v2 - v0) / 2, (v0 - 2 * v1 + v2) / 2
    if not np.isfinite(c1 + c2):
        return u
    for _ in range(4):
        value = v1 + u * (c1 + u * c2)
        slope = c1 + u * 2 * c2
        step = u - value / slope
        if np.isfinite(step):
            u = min(max(step, 0.0), 1.0)
    return u


@_jit
def iso_rays(grid, period, w, taps, scale, origins, steps, k_axis, sign, offset, k_lo, k_hi, h, bend, rounding, iso,
             safety, pieces, depth, newton_steps, tolerance, first, last, out):
    """refine.iso_channels on the kept grid (refine.KeptGrid), one ray at a time, for rays first..last-1: each ray's
    march, cuts and Newton steps in order along it, so that it stops at its crossing and its samples share the
    grid's cache lines, with no pass over all rays per step (what refine.first_crossings and refine.newton make,
    numpy's way, for the other interpolants).

    A ray's runs (k_lo, k_hi (R, M), in s; NaN: none) are sampled every h from their start, their last sample at
    their end. An interval whose values change sign holds the crossing; one that does not, but whose chord comes
    within the margin (bend[r] or its own samples' second differences, times safety / h^2: refine._near) of iso
    and next to which the differences turn, is cut in `pieces`, depth levels down, in order (refine._resolve),
    before the next interval counts. In the bracket: from the parabola's root through the samples around it,
    Newton steps on the value and the full gradient (its slope along the ray), bisection where a step leaves the
    shrinking bracket, until a step moves the hit by at most tolerance (at most newton_steps: then the chord's
    root), that last gradient the normal's: refine.newton's steps and its final ones in one. out (5, R): 1 where
    found, s of the hit, the gradient (z, y, x) in index units at it."""
    value, gradient = np.empty(1), np.empty((3, 1))
    stack = np.empty((depth * (pieces - 1) + 2, 5))  # intervals to look into: a, b, value at a, at b, level
    cut_values = np.empty(pieces + 1)
    runs = k_lo.shape[1]
    for r in range(first, last):
        step = steps[r if steps.shape[0] > 1 else 0]
        f0, f1, f2 = sign * step[2], sign * step[1], sign * step[0]  # d point / d s, (z, y, x)
        found = False
        a = b = va = vb = 0.0
        before_a = np.nan  # the sample h before a, where the bracket is a march interval with one before it
        ray_bend = 0.0  # the largest margin any near interval of this ray had
        for m in range(runs):
            lo, hi = k_lo[r, m], k_hi[r, m]
            if not lo < hi:
                continue
            # the run's last three samples, value - iso: c_a at x_a, c_b at x_b, c_c at x_c (NaN: none yet);
            # d_before the difference before c_a
            x_b = lo
            x0, x1, x2 = _ray_point(r, lo, origins, steps, k_axis, sign, offset, scale)
            _series_point(grid, period, x0, x1, x2, w, taps, scale, value, gradient, 0, False)
            c_b = value[0] - iso
            x_a = c_a = d_before = np.nan
            j = 0
            done = False
            while not done:
                j += 1
                x_c = min(lo + h * j, hi)
                done = x_c >= hi
                x0, x1, x2 = _ray_point(r, x_c, origins, steps, k_axis, sign, offset, scale)
                _series_point(grid, period, x0, x1, x2, w, taps, scale, value, gradient, 0, False)
                c_c = value[0] - iso
                # the interval before the last one, now that the difference after it is known; then the last one
                # (once more at the run's end, with no difference after it)
                for last_one in range(2 if done else 1):
                    if last_one == 0:
                        ia, ib, fa, fb, d_prev, d_mid, d_next = x_a, x_b, c_a, c_b, d_before, c_b - c_a, c_c - c_b
                    else:
                        ia, ib, fa, fb, d_prev, d_mid, d_next = x_b, x_c, c_b, c_c, c_b - c_a, c_c - c_b, np.nan
                    if np.isnan(ia) or _crosses(fa, fb):
                        continue
                    turns = not (d_prev * d_mid > 0 and d_mid * d_next > 0)
                    curve = _fmax(abs(d_mid - d_prev), abs(d_next - d_mid))
                    local = max(bend[r], 0.0 if np.isnan(curve) else safety * curve / (h * h))
                    if not (turns and _near_chord(fa, fb, ib - ia, local, rounding)):
                        continue
                    ray_bend = max(ray_bend, local)
                    # look into it (refine._resolve): its pieces in order, depth first
                    top = 0
                    stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3], stack[0, 4] = ia, ib, fa, fb, 0
                    while top >= 0 and not found:
                        pa, pb, pva, pvb, level = stack[top]
                        top -= 1
                        if _crosses(pva, pvb):
                            found, a, b, va, vb, before_a = True, pa, pb, pva, pvb, np.nan
                            break
                        if level >= depth:
                            continue
                        cut_values[0], cut_values[pieces] = pva, pvb
                        for q in range(1, pieces):
                            x0, x1, x2 = _ray_point(r, pa + (pb - pa) * (q / pieces), origins, steps, k_axis, sign,
                                                    offset, scale)
                            _series_point(grid, period, x0, x1, x2, w, taps, scale, value, gradient, 0, False)
                            cut_values[q] = value[0] - iso
                        length = (pb - pa) / pieces
                        for q in range(pieces - 1, -1, -1):  # pushed last first: popped in order along the ray
                            v0, v1 = cut_values[q], cut_values[q + 1]
                            if _crosses(v0, v1) or _near_chord(v0, v1, length, ray_bend, rounding):
                                top += 1
                                stack[top, 0] = pa + (pb - pa) * (q / pieces)
                                stack[top, 1] = pa + (pb - pa) * ((q + 1) / pieces)
                                stack[top, 2], stack[top, 3], stack[top, 4] = v0, v1, level + 1
                    if found:
                        break
                if found:
                    break
                if _crosses(c_b, c_c):
                    found, a, b, va, vb = True, x_b, x_c, c_b, c_c
                    before_a = c_a if abs((x_c - x_b) - h) <= 1e-9 * h else np.nan
                    break
                x_a, c_a, d_before = x_b, c_b, c_b - c_a
                x_b, c_b = x_c, c_c
            if found:
                break
        if not found:
            out[0, r] = 0.0
            continue
        # Newton in [a, b] from the parabola's root on the value and the full gradient, bisection where a step
        # leaves the shrinking bracket, until a step moves the hit by at most tolerance: the gradient, taken
        # that near the hit, is the normal's
        lo, hi, v_lo, v_hi = a, b, va, vb
        k = a + (b - a) * _start_in_bracket(before_a, va, vb) if np.isfinite(va + vb) else (a + b) / 2
        rising = va <= 0
        settled = False
        for _ in range(newton_steps):
            x0, x1, x2 = _ray_point(r, k, origins, steps, k_axis, sign, offset, scale)
            _series_point(grid, period, x0, x1, x2, w, taps, scale, value, gradient, 0, True)
            out[2, r], out[3, r], out[4, r] = gradient[0, 0], gradient[1, 0], gradient[2, 0]
            v = value[0] - iso
            if v == 0:
                settled = True
                break
            if (v <= 0) == rising:
                lo, v_lo = k, v
            else:
                hi, v_hi = k, v
            slope = (f0 * gradient[0, 0] + f1 * gradient[1, 0]) + f2 * gradient[2, 0]
            step_to = k - v / slope
            inside = np.isfinite(step_to) and lo < step_to < hi
            if inside and abs(step_to - k) <= tolerance:
                k, settled = step_to, True
                break
            k = step_to if inside else (lo + hi) / 2
        if not settled:  # the chord's root in what is left of the bracket, its gradient there
            chord = lo + (hi - lo) * v_lo / (v_lo - v_hi)
            k = min(max(chord, lo), hi) if np.isfinite(chord) else (lo + hi) / 2
            x0, x1, x2 = _ray_point(r, k, origins, steps, k_axis, sign, offset, scale)
            _series_point(grid, period, x0, x1, x2, w, taps, scale, value, gradient, 0, True)
            out[2, r], out[3, r], out[4, r] = gradient[0, 0], gradient[1, 0], gradient[2, 0]
        out[0, r], out[1, r] = 1.0, k


@_inline
def _fmax(x, y):
    """np.fmax: the larger, the other where one is NaN."""
    if np.isnan(x):
        return y
    if np.isnan(y):
        return x
    return max(x, y)


@intrinsic
def _fma(typingctx, x, y, z):
    """x * y + z rounded once (LLVM's fma), for three floats of one type."""
    if not (isinstance(x, types.Float) and x == y == z):
        return None  # numba then refuses the call

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return x(x, y, z), codegen


@_inline
def _complex_product(a_re, a_im, b_re, b_im):
    """(a_re + i a_im)(b_re + i b_im) with numpy's bits, as (real, imaginary): its SIMD loops form the real part as
    fma(a_re, b_re, -(a_im b_im)) and the imaginary part as fma(a_re, b_im, a_im b_re) (measured identical,
    complex64 and complex128; the textbook form, two roundings a part, differs in a quarter of them)."""
    return _fma(a_re, b_re, -(a_im * b_im)), _fma(a_re, b_im, a_im * b_re)


@_jit
def zoomed_spectra(spectra, start, src, dst, first, rest, ramp_i, ramp_j, padded):
    """fourier._zoomed_spectra's batch in one pass, with its numpy formulas' bits (fourier._ramped): padded[s, dst[t],
    :C] = spectra[start + s, src[t], :C] ramp_i[start + s, t] ramp_j[start + s, :C] for the terms t of `first` (one
    per output row), those of `rest` then added (C: ramp_j's columns); every other element of `padded` (one batch,
    written whole) 0, as are its slices from spectra's end on. Each complex array comes as its real view (real
    and imaginary parts interleaved along the last axis)."""
    unit = padded.shape[0]
    cols = ramp_j.shape[1] // 2
    count = min(unit, spectra.shape[0] - start)
    padded[...] = 0
    for s in range(count):
        for terms, add in ((first, False), (rest, True)):
            for q in range(terms.shape[0]):
                t = terms[q]
                ramp_re, ramp_im = ramp_i[start + s, 2 * t], ramp_i[start + s, 2 * t + 1]
                line, out, along_j = spectra[start + s, src[t]], padded[s, dst[t]], ramp_j[start + s]
                for c in range(cols):
                    # as numpy: the gathered row times ramp_i, then times ramp_j, each product rounded to the type
                    re, im = _complex_product(line[2 * c], line[2 * c + 1], ramp_re, ramp_im)
                    re, im = _complex_product(re, im, along_j[2 * c], along_j[2 * c + 1])
                    if add:
                        out[2 * c] += re
                        out[2 * c + 1] += im
                    else:
                        out[2 * c] = re
                        out[2 * c + 1] = im


# The final warp's B-splines (renderer/warp.py): scipy.ndimage.map_coordinates(order=1, 3 or 5, mode="constant",
# cval=0) on coefficients scipy's own spline_filter made, to the bit (tests/test_warp.py). scipy samples each channel
# on its own through a general n-dimensional loop, ~5 ns a tap; here the channels of a point share its weights and
# indices, and a stencil inside the image reads its rows straight: S1's four channels 54 -> 4.6 ms.


@_inline
def _spline_weights(x, order, w):
    """scipy's get_spline_interpolation_weights (ni_splines.c) for the odd orders 1, 3, 5, in its operations' order:
    the weights of the order + 1 taps from floor(x) - order // 2, the last one minus the sum of the others."""
    x = x - np.floor(x)
    y = x
    z = 1.0 - x
    if order == 5:
        t = y * y
        w[2] = t * (t * (0.25 - y / 12.0) - 0.5) + 0.55
        t = z * z
        w[3] = t * (t * (0.25 - z / 12.0) - 0.5) + 0.55
        y += 1.0
        w[1] = y * (y * (y * (y * (y / 24.0 - 0.375) + 1.25) - 1.75) + 0.625) + 0.425
        z += 1.0
        w[4] = z * (z * (z * (z * (z / 24.0 - 0.375) + 1.25) - 1.75) + 0.625) + 0.425
        y = 1.0 - x
        t = y * y
        w[0] = y * t * t / 120.0
    elif order == 3:
        w[1] = (y * y * (y - 2.0) * 3.0 + 4.0) / 6.0
        w[2] = (z * z * (z - 2.0) * 3.0 + 4.0) / 6.0
        w[0] = z * z * z / 6.0
    else:
        w[0] = 1.0 - x
    last = 1.0
    for i in range(order):
        last -= w[i]
    w[order] = last


@_inline
def _mirrored(index, n):
    """scipy's map_coordinate for a tap outside 0 .. n - 1 under its spline boundary mode, mirror (ni_interpolation.c)."""
    if n <= 1:
        return 0
    period = 2 * n - 2
    if index < 0:
        index = period * (-index // period) + index
        return index + period if index <= 1 - n else -index
    if index > n - 1:
        index -= period * (index // period)
        return period - index if index >= n else index
    return index


@_jit
def spline_sample(coefficients, rows, cols, order, out, line0, line1):
    """out[c, line, q] = the order-`order` B-spline (1, 3 or 5) with coefficients[c] at (rows, cols)[line, q], for the
    lines line0 .. line1 - 1 (independent: any split of them gives the same bits); 0 where a position lies outside
    0 .. n - 1 on either axis (or is NaN), as scipy's mode "constant" has it. Each point's sum is scipy's: the taps
    row by row, each coefficient times the row's weight, then the column's, added in turn."""
    n_c, n_i, n_j = coefficients.shape
    taps = order + 1
    wr, wc = np.empty(taps), np.empty(taps)
    at_i, at_j = np.empty(taps, dtype=np.int64), np.empty(taps, dtype=np.int64)
    for line in range(line0, line1):
        for q in range(rows.shape[1]):
            r, c = rows[line, q], cols[line, q]
            if not (r >= 0 and r <= n_i - 1 and c >= 0 and c <= n_j - 1):
                for ch in range(n_c):
                    out[ch, line, q] = 0
                continue
            si = np.int64(np.floor(r)) - order // 2
            sj = np.int64(np.floor(c)) - order // 2
            _spline_weights(r, order, wr)
            _spline_weights(c, order, wc)
            if si >= 0 and si + taps <= n_i and sj >= 0 and sj + taps <= n_j:
                if n_c == 4:  # RGBA: four independent sums a tap at a time (one sum waits on each addition)
                    t0 = t1 = t2 = t3 = 0.0
                    for a in range(taps):
                        w_a = wr[a]
                        p0, p1 = coefficients[0, si + a], coefficients[1, si + a]
                        p2, p3 = coefficients[2, si + a], coefficients[3, si + a]
                        for b in range(taps):
                            w_b, j = wc[b], sj + b
                            t0 += p0[j] * w_a * w_b
                            t1 += p1[j] * w_a * w_b
                            t2 += p2[j] * w_a * w_b
                            t3 += p3[j] * w_a * w_b
                    out[0, line, q], out[1, line, q], out[2, line, q], out[3, line, q] = t0, t1, t2, t3
                    continue
                for a in range(taps):
                    at_i[a], at_j[a] = si + a, sj + a
            else:
                for a in range(taps):
                    at_i[a], at_j[a] = _mirrored(si + a, n_i), _mirrored(sj + a, n_j)
            for ch in range(n_c):
                total = 0.0
                for a in range(taps):
                    w_a, row = wr[a], coefficients[ch, at_i[a]]
                    for b in range(taps):
                        total += row[at_j[b]] * w_a * wc[b]
                out[ch, line, q] = total


@_jit
def cuts_cell(inside_i, inside_j, c0, c1):
    """Whether some ray's k interval (its row's inside_i or its column's inside_j) cuts the cell [c0, c1]
    (view.cell_weights' test)."""
    for inside in (inside_i, inside_j):
        for a in range(inside.shape[0]):
            if inside[a, 0] > c0 or inside[a, 1] < c1:
                return True
    return False


@_jit
def cell_paths(inside_i, inside_j, c0, c1, dk, distance, out):
    """out[a, b] = view.cell_weights' weight of the ray (a, b) (its share of the cell [c0, c1] inside the box, per dk,
    from its row's and column's k intervals inside_i[a], inside_j[b]) in out's type, times the sampling distance in
    out's type: modes.accumulate's path, numpy's bits (view.cell_path), in one pass, without the float64 weights
    array. The weight's formula holds for every ray (where neither interval cuts the cell it is (c1 - c0) / dk), and
    a row whose interval does not cut the cell is the same row of column weights: made once, copied."""
    rows, cols = out.shape
    uncut = np.empty(cols, dtype=out.dtype)
    for b in range(cols):
        uncut[b] = max(min(c1, inside_j[b, 1]) - max(c0, inside_j[b, 0]), 0.0) / dk  # rounded to out's type
        uncut[b] = uncut[b] * distance  # multiplied in it (distance is of it)
    for a in range(rows):
        if inside_i[a, 0] <= c0 and inside_i[a, 1] >= c1:
            out[a] = uncut
            continue
        lo_a, hi_a = max(inside_i[a, 0], c0), min(inside_i[a, 1], c1)
        for b in range(cols):
            out[a, b] = max(min(hi_a, inside_j[b, 1]) - max(lo_a, inside_j[b, 0]), 0.0) / dk
            out[a, b] = out[a, b] * distance
