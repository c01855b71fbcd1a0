"""The composite mode's classification table (optics.classify_table) against the point rule it stands for
(np.interp over the points and the opacity correction), and the compiled one-pass kernels against it."""

import numpy as np
import pytest

from fdrender.renderer import modes, optics
from fdrender.scene import LightingSpec, LightSpec, TFPoint, TransferFunction

# every branch of the rule: short decimals (points on nodes), an opaque point (pieces that take `power`), a step
# (two points at one value: scenes refuse it, Python may build it), points no grid of at most 2^16 pieces holds (a bounded error), a single point
TFS = {
    "decimals": (TFPoint(0.1, (0.2, 0.4, 1.0), 0.0), TFPoint(0.5, (1.0, 0.8, 0.5), 0.3),
                 TFPoint(0.8, (0.9, 0.1, 0.0), 0.9), TFPoint(1.5, (1.0, 0.3, 0.1), 0.05)),
    "opaque": (TFPoint(0.0, (1.0, 1.0, 1.0), 0.0), TFPoint(0.5, (1.0, 0.2, 0.1), 1.0)),
    "step": (TFPoint(0.0, (1.0, 0.0, 0.0), 0.0), TFPoint(0.4, (1.0, 0.0, 0.0), 0.2),
             TFPoint(0.4, (0.0, 0.0, 1.0), 0.6), TFPoint(1.0, (0.0, 1.0, 0.0), 0.1)),
    "irrational": (TFPoint(0.0, (0.1, 0.2, 0.3), 0.0), TFPoint(1 / np.pi, (0.9, 0.5, 0.1), 0.4),
                   TFPoint(1.0, (0.3, 0.3, 0.3), 0.02)),
    "single": (TFPoint(0.5, (0.3, 0.6, 0.9), 0.25),),
    # transparent below 0.3 and above 0.6: values there are skipped before the lookup (visible_lo, visible_hi)
    "window": (TFPoint(0.0, (1.0, 1.0, 1.0), 0.0), TFPoint(0.3, (1.0, 1.0, 1.0), 0.0),
               TFPoint(0.45, (1.0, 0.5, 0.2), 0.4), TFPoint(0.6, (0.2, 0.5, 1.0), 0.0), TFPoint(1.0, (0.0, 0.0, 0.0), 0.0)),
}


def exact(values, path, tf):
    """The point rule in float64: np.interp and 1 - (1 - alpha_tf)^path."""
    color, opacity = optics.classify(values, tf)
    with np.errstate(divide="ignore", invalid="ignore"):  # opacity 1 on no path: set to 0 below
        alpha = -np.expm1(np.log1p(-opacity) * path)
    return color, np.where(np.asarray(path) == 0, 0.0, alpha)


def probes(tf, rng):
    xs = np.array([p.value for p in tf.points])
    return np.concatenate([xs, np.nextafter(xs, -np.inf), np.nextafter(xs, np.inf), [-1e30, 1e30],
                           rng.uniform(xs[0] - 0.3, xs[-1] + 0.3, 100_000)])


@pytest.mark.filterwarnings("ignore:.*encountered in divide:RuntimeWarning")  # tf_tables' slope of the step
@pytest.mark.parametrize("name", TFS)
@pytest.mark.parametrize("sd", [0.25, 0.5, 0.8, 2.0, 3.0])
def test_the_table_is_the_point_rule_within_its_stated_error(name, sd):
    """Colour and opacity from the table are within table.error of the exact point rule (float64, 10^5 values and
    at, just below and above every point), for the table's path and for other paths (where the ray leaves the
    box: `power`). Where every point is a node the error is CLASSIFICATION_TOLERANCE (1e-7); a point off the nodes
    and a step widen it, and the table says by how much."""
    tf = TransferFunction(points=TFS[name])
    table = optics.classification_table(tf, sd)
    values = probes(tf, np.random.default_rng(3))
    allowed = table.error + 1e-12
    if name in ("decimals", "opaque", "single", "window"):
        assert table.error == optics.CLASSIFICATION_TOLERANCE
        where = (np.array([p.value for p in tf.points]) - table.lo) * table.scale
        np.testing.assert_allclose(where, np.round(where), atol=1e-9)  # every point is a node
    if name == "opaque":
        assert np.isnan(table.nodes[:, 3]).any() == (sd < 2)  # the pieces towards alpha_tf = 1 take `power`
    color, alpha = optics.classify_table(values, sd, table)
    ref_color, ref_alpha = exact(values, sd, tf)
    if name != "step":
        assert np.abs(color - ref_color).max() <= allowed
        assert np.abs(alpha - ref_alpha).max() <= allowed
    else:  # the step is smeared over the one piece below it: elsewhere the tolerance holds
        near = (values > 0.4 - 1.01 / table.scale) & (values < 0.4)
        assert np.abs(color - ref_color)[:, ~near].max() <= 1e-12
        assert np.abs(alpha - ref_alpha)[~near].max() <= optics.CLASSIFICATION_TOLERANCE
        assert np.abs(alpha - ref_alpha).max() <= allowed
    partial = np.random.default_rng(4).uniform(0, 1, values.shape) * sd
    partial[:10] = 0
    _, alpha = optics.classify_table(values, partial, table)
    _, ref_alpha = exact(values, partial, tf)
    off_step = ~near if name == "step" else slice(None)
    # power's bound (see below), and the table's own beta where a point is off the nodes
    off_nodes = table.error if table.error > optics.CLASSIFICATION_TOLERANCE and name != "step" else 0.0
    assert np.abs(alpha - ref_alpha)[off_step].max() <= 2e-8 * max(sd, 1) + off_nodes
    assert np.all(alpha[:10] == 0)


def test_power_is_within_its_bound():
    """optics.power's beta^p from two tables of 4096 pieces: relative error below 1.1e-8 p + 7e-9 on beta from 1e-300
    to 1 and p from 0 to 4 (where the result is a normal float64); 0^p = 0 and beta^0 = 1."""
    rng = np.random.default_rng(5)
    beta = np.concatenate([10.0 ** rng.uniform(-300, 0, 200_000), [1.0, 0.5, 0.25]])
    exponent = rng.uniform(0, 4, beta.shape)
    table = optics.classification_table(TransferFunction(points=TFS["decimals"]), 0.5)
    got = optics.power(beta, exponent, table.log2, table.exp2)
    expected = beta**exponent
    normal = expected >= np.finfo(np.float64).tiny  # subnormal results keep fewer digits: within 1e-307 there
    assert np.all((np.abs(got - expected) <= (1.1e-8 * exponent + 7e-9) * expected)[normal])
    assert np.all(np.abs(got - expected)[~normal] <= 1e-307)
    np.testing.assert_array_equal(optics.power(np.array([0.0, 0.0, 0.3]), np.array([0.5, 0.0, 0.0]), table.log2,
                                               table.exp2), [0.0, 1.0, 1.0])


def test_nan_samples_classify_as_nan():
    """np.interp gives NaN for NaN; so does the table (numpy and kernel), so such a frame is not silently finite."""
    tf = TransferFunction(points=TFS["decimals"])
    color, alpha = optics.classify_table(np.array([np.nan, 0.5], np.float32), 0.5, optics.classification_table(tf, 0.5))
    assert np.isnan(alpha[0]) and np.all(np.isnan(color[:, 0])) and alpha[1] > 0
    for compiled in (False, True):
        acc = modes.new_accumulator("composite", (1, 2), np.float32, 0.5, tf, compiled)
        modes.accumulate(acc, np.array([[np.nan, 0.5]], np.float32), slice(0, 1), slice(0, 2), 1.0)
        assert np.isnan(acc.transmittance[0, 0]) and 0 < acc.transmittance[0, 1] < 1


def slices(dtype, tf, count=10, seed=11):
    """Slices over the transfer function's range and beyond, some with partial paths (rays entering the box)."""
    rng = np.random.default_rng(seed)
    xs = np.array([p.value for p in tf.points])
    shape = (21, 27)
    out = []
    for s in range(count):
        values = rng.uniform(xs[0] - 0.2, xs[-1] + 0.2, shape)
        values.flat[rng.integers(0, values.size, 30)] = rng.choice(xs, 30)
        gradient = rng.normal(0, 0.5, (3,) + shape)
        gradient[:, rng.uniform(size=shape) < 0.05] = 0
        weights = 1.0 if s % 3 else rng.uniform(0, 1, shape)
        out.append((values.astype(dtype), gradient.astype(dtype), weights))
    return out


def composite(tf, dtype, compiled, lights, sd=0.4):
    acc = modes.new_accumulator("composite", (25, 30), dtype, sd, tf, compiled, lights=lights)
    for values, gradient, weights in slices(dtype, tf):
        modes.accumulate(acc, values, slice(2, 23), slice(1, 28), weights, gradient)
    return acc


@pytest.mark.parametrize("name", ["decimals", "opaque", "step", "irrational", "window"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_the_one_pass_kernel_is_the_numpy_table_to_the_bit(name, dtype):
    """Unshaded, kernels.composite_table makes classify_table's operations and numpy's blend in the same order:
    the same colour and transmittance bits, on the table's path and off it, opaque rays and empty space included,
    so a process that switches to the kernels (modes.kernels_pay) renders what it rendered before."""
    tf = TransferFunction(points=TFS[name])
    table = optics.classification_table(tf, dtype(0.4))
    if name == "window":
        assert 0.29 < table.visible_lo < 0.3 and 0.6 < table.visible_hi < 0.61
    if name == "decimals":  # transparent at its first point only: values below it are skipped
        assert 0.09 < table.visible_lo < 0.1 and table.visible_hi == np.inf
    reference, compiled = composite(tf, dtype, False, None), composite(tf, dtype, True, None)
    inside = reference.transmittance[2:23, 1:28]
    assert 0 < inside.max() and inside.min() < 1
    np.testing.assert_array_equal(compiled.color, reference.color)
    np.testing.assert_array_equal(compiled.transmittance, reference.transmittance)


# a headlight with a whole shininess (the kernel's repeated squaring), and two coloured lights with a fractional one
# (its pow), one of them behind the samples' normals as often as in front
LIGHTINGS = {"headlight": LightingSpec(ambient=0.15, diffuse=0.6, specular=0.4, shininess=20.0),
             "two lights": LightingSpec(ambient=0.1, diffuse=0.5, specular=0.5, shininess=7.5, lights=(
                 LightSpec(direction=(0.3, -0.2, 0.9), color=(1.0, 0.8, 0.6), intensity=0.9),
                 LightSpec(direction=(-0.5, 0.6, -0.4), color=(0.4, 0.6, 1.0), intensity=0.5)))}


@pytest.mark.parametrize("lighting", list(LIGHTINGS))
@pytest.mark.parametrize("name", ["decimals", "opaque", "window"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_the_shaded_one_pass_kernel_agrees_with_numpy(name, dtype, lighting):
    """Shaded, numpy's normals go through BLAS (tensordot), the kernel's through scalar products: both within float64
    rounding, so the colours agree to 4 ulp of the precision and the transmittance to the bit."""
    tf = TransferFunction(points=TFS[name])
    lighting = LIGHTINGS[lighting]
    lights = optics.frame_lights(lighting, np.array([0.2, 0.3, -0.93]) / np.linalg.norm([0.2, 0.3, -0.93]))
    reference, compiled = composite(tf, dtype, False, lights), composite(tf, dtype, True, lights)
    tolerance = 4 * np.finfo(dtype).eps
    np.testing.assert_allclose(compiled.color, reference.color, rtol=tolerance, atol=tolerance)
    np.testing.assert_array_equal(compiled.transmittance, reference.transmittance)


def test_the_table_composites_as_the_point_rule():
    """Composited over 10 slices, the table's frame is within 1e-6 of the exact point rule's (np.interp and numpy's
    opacity correction, as the modes did before the table), float64."""
    tf = TransferFunction(points=TFS["decimals"])
    acc = composite(tf, np.float64, False, None)
    color = np.zeros_like(acc.color)
    transmittance = np.ones_like(acc.transmittance)
    for values, _, weights in slices(np.float64, tf):
        c, alpha = exact(values, np.asarray(weights) * 0.4, tf)
        through = transmittance[2:23, 1:28]
        color[:, 2:23, 1:28] += c * (through * alpha)
        through *= 1 - alpha
    np.testing.assert_allclose(acc.color, color, rtol=0, atol=1e-6)
    np.testing.assert_allclose(acc.transmittance, transmittance, rtol=0, atol=1e-6)


def test_the_largest_gradient_is_numpys():
    """kernels.largest_gradient (eight running maxima) is the largest |gradient| of the window in float64, as one
    maximum over every sample: widths that are and are not multiples of 8, the largest in the last columns, NaN
    samples passed over."""
    rng = np.random.default_rng(4)
    kernels = modes.compiled_kernels()
    for width in (8, 13, 1, 30):
        gradient = rng.normal(0, 1, (3, 5, width)).astype(np.float32)
        gradient[:, 2, -1] = 9.0
        expected = np.sqrt(np.max(np.sum(gradient.astype(np.float64) ** 2, axis=0)))
        gradient[1, 0, 0] = np.nan
        assert kernels.largest_gradient(gradient) == expected


def _lanes_case(kind, seed=5):
    """A window of one row of eight float32 samples under the "decimals" table at path 0.4: visible values, then
    as `kind` makes them."""
    tf = TransferFunction(points=TFS["decimals"])
    table = optics.classification_table(tf, np.float32(0.4))
    rng = np.random.default_rng(seed)
    values = rng.uniform(0.2, 1.4, (1, 8)).astype(np.float32)
    path = np.full((1, 8), 0.4, np.float32)
    transmittance = rng.uniform(0.2, 1.0, (1, 8)).astype(np.float32)
    if kind == "nan":
        values[0, 3] = np.nan
    elif kind == "off table":
        path[0, 5] = 0.3
    elif kind == "skipped":
        transmittance[0, ::2] = 0
        values[0, 1::2] = 0.05  # below the first point: the table's alpha is 0 there
    elif kind == "alpha 0":
        values[0, 6] = 0.05
    color = rng.uniform(0, 0.5, (3, 1, 8)).astype(np.float32)
    return table, values, path, transmittance, color


@pytest.mark.parametrize("kind", ["visible", "nan", "off table", "skipped", "alpha 0"])
def test_eight_lanes_are_the_one_pass_kernel_or_hand_back(kind):
    """kernels._table_lanes blends eight samples with composite_table's bits (the rule one sample at a time,
    kernels._table_samples), or hands back (1, nothing written) those it cannot: a NaN value, a path off the table."""
    import numba  # noqa: PLC0415 - the kernels' own dependency

    from fdrender.renderer import kernels  # noqa: PLC0415

    @numba.njit
    def lanes(table_nodes, values, transmittance, color, path, uniform, lo, scale, last, table_path, vlo, vhi,
              floor):
        return kernels._table_lanes(table_nodes.ctypes.data, values.ctypes.data, transmittance.ctypes.data,
                                    color.ctypes.data, color.ctypes.data + color.strides[0],
                                    color.ctypes.data + 2 * color.strides[0], path.ctypes.data, uniform, lo, scale,
                                    last, table_path, vlo, vhi, floor)

    table, values, path, transmittance, color = _lanes_case(kind)
    nodes = table.nodes.reshape(-1)
    floor = np.float32(optics.TRANSMITTANCE_FLOOR)
    constants = (table.lo, table.scale, table.path, nodes, table.beta, table.log2, table.exp2, table.visible_lo,
                 table.visible_hi, floor)
    before_color, before_t = color.copy(), transmittance.copy()
    expected_color, expected_t = color.copy(), transmittance.copy()
    kernels._table_samples(expected_color, expected_t, 0, 0, values, path, False, *constants, 0, 0, 8)
    handed_back = lanes(nodes, values, transmittance, color, path, 0, table.lo, table.scale, nodes.shape[0] // 4 - 2,
                        table.path, table.visible_lo, table.visible_hi, floor)
    assert handed_back == (1 if kind in ("nan", "off table") else 0)
    if handed_back:
        expected_color, expected_t = before_color, before_t
    np.testing.assert_array_equal(color, expected_color)
    np.testing.assert_array_equal(transmittance, expected_t)
    assert np.array_equal(transmittance, before_t) == (kind in ("nan", "off table", "skipped"))
