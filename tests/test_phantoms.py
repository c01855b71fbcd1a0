"""Procedural signals: analytic values, gradients against finite differences, world-space lattice."""

import numpy as np
import pytest

from fdrender.io.phantoms import (
    cosine_sum,
    cosine_sum_field,
    cosine_sum_gradient,
    gaussian_blobs,
    lattice_coordinates,
    marschner_lobb,
    marschner_lobb_ext,
    marschner_lobb_ext_field,
    marschner_lobb_ext_gradient,
    marschner_lobb_field,
    marschner_lobb_gradient,
    mirror_fold,
    voxel_world_coordinates,
)


def test_ml_field_known_values():
    """rho_ml at points worked by hand equals the closed form to 1e-15: 0.6 at the origin, 0.2 at z = 1 on the axis,
    1.0 at r = 1, z = -1, and 0.5 at the origin with f_m and alpha changed."""
    # Origin: r = 0 -> rho_r = cos(2*pi*6) = 1; z = 0 -> sin = 0. rho = (1 + 0.25*2) / 2.5 = 0.6.
    assert marschner_lobb_field(0.0, 0.0, 0.0) == pytest.approx(0.6, abs=1e-15)
    # z = 1: sin(pi/2) = 1 -> rho = 0.25 * 2 / 2.5 = 0.2 on the axis.
    assert marschner_lobb_field(0.0, 0.0, 1.0) == pytest.approx(0.2, abs=1e-15)
    # r = 1: cos(pi/2) = 0 -> rho_r = cos(0) = 1; z = -1: 1 - (-1) = 2 -> (2 + 0.5) / 2.5 = 1.
    assert marschner_lobb_field(1.0, 0.0, -1.0) == pytest.approx(1.0, abs=1e-15)
    # alpha and f_m are honoured: f_m = 0.25 at r = 0 gives rho_r = cos(pi/2) = 0.
    assert marschner_lobb_field(0.0, 0.0, 0.0, f_m=0.25, alpha=1.0) == pytest.approx(0.5, abs=1e-15)


def test_ml_gradient_matches_central_differences():
    """The analytic rho_ml gradient agrees with central differences within 1e-6 at 500 random points, including on
    and next to the z axis where x/r is 0/0, and is finite there."""
    rng = np.random.default_rng(1234)
    pts = rng.uniform(-1.0, 1.0, size=(3, 500))
    # Include the z axis (r = 0), where x/r is 0/0 in the naive formula.
    pts[:, :3] = [[0.0, 1e-9, 0.0], [0.0, 0.0, -1e-9], [0.3, -0.7, 0.9]]
    x, y, z = pts
    gx, gy, gz = marschner_lobb_gradient(x, y, z)
    assert np.all(np.isfinite(gx)) and np.all(np.isfinite(gy))
    h = 1e-5
    f = marschner_lobb_field
    fdx = (f(x + h, y, z) - f(x - h, y, z)) / (2 * h)
    fdy = (f(x, y + h, z) - f(x, y - h, z)) / (2 * h)
    fdz = (f(x, y, z + h) - f(x, y, z - h)) / (2 * h)
    # Derivatives reach ~15 in magnitude; central-difference truncation (~h²·f'''/6) stays far below 1e-6.
    assert np.max(np.abs(gx - fdx)) <= 1e-6
    assert np.max(np.abs(gy - fdy)) <= 1e-6
    assert np.max(np.abs(gz - fdz)) <= 1e-6
    assert np.max(np.abs(gx)) > 1.0  # not trivially zero


def test_ml_gradient_on_axis_is_zero_in_xy():
    """At the origin the rho_ml gradient has no x or y component and its z component is the closed form
    -pi / 2 / 2.5."""
    gx, gy, gz = marschner_lobb_gradient(0.0, 0.0, 0.0)
    assert gx == 0.0 and gy == 0.0
    assert gz == pytest.approx(-np.pi / 2 / 2.5, abs=1e-15)


def test_ml_lattice_is_41_cubed_and_spans_minus_one_to_one():
    """The default rho_ml volume is a C-contiguous float64 41³ lattice from -1 to 1 in steps of 2/40, its centre
    voxel 0.6 and its corner the field's value at (-1, -1, -1)."""
    vol = marschner_lobb()
    assert vol.shape == (41, 41, 41)
    assert vol.dtype == np.float64 and vol.flags.c_contiguous
    c = lattice_coordinates(41)
    assert c[0] == -1.0 and c[-1] == 1.0 and c[20] == 0.0
    assert c[1] == pytest.approx(-1 + 2 / 40, abs=1e-15)
    # Centre voxel is the origin; the corner (x=-1, y=-1, z=-1) is r = sqrt(2).
    assert vol[20, 20, 20] == pytest.approx(0.6, abs=1e-15)
    assert vol[0, 0, 0] == pytest.approx(marschner_lobb_field(-1.0, -1.0, -1.0), abs=1e-15)


def test_ml_shape_is_xyz_order():
    """A phantom shape is given in (x, y, z) and the array is indexed [z, y, x]: voxel [0, 3, 4] is the field
    at x = 1, y = 0, z = -1."""
    vol = marschner_lobb((5, 7, 9))
    assert vol.shape == (9, 7, 5)
    # a[z, y, x]: the last index walks x.
    assert vol[0, 3, 4] == pytest.approx(marschner_lobb_field(1.0, 0.0, -1.0), abs=1e-15)


def test_ml_rejects_degenerate_axis():
    """An axis of one sample, where the lattice spacing is undefined, raises ValueError."""
    with pytest.raises(ValueError, match="at least 2 samples|each >= 2"):
        marschner_lobb((1, 5, 5))


def test_voxel_world_coordinates_centred_on_origin():
    """Voxel centres in world space are centred on the origin with the given spacing, per axis, broadcastable as [z,
    y, x]."""
    X, Y, Z = voxel_world_coordinates((4, 3, 2), (0.5, 2.0, 3.0))
    assert X.shape == (1, 1, 4) and Y.shape == (1, 3, 1) and Z.shape == (2, 1, 1)
    np.testing.assert_array_equal(X.ravel(), [-0.75, -0.25, 0.25, 0.75])
    np.testing.assert_array_equal(Y.ravel(), [-2.0, 0.0, 2.0])
    np.testing.assert_array_equal(Z.ravel(), [-1.5, 1.5])


def test_gaussian_blobs_value_at_known_voxel():
    """gaussian_blobs at a voxel worked by hand equals the sum of the blobs' closed forms (a negative amplitude
    included); one blob at the origin is point-symmetric; no blobs give zero."""
    shape, spacing = (5, 4, 3), (1.0, 0.5, 2.0)
    blobs = [((0.0, 0.0, 0.0), 1.0, 2.0), ((1.0, -0.25, 2.0), 0.5, -1.0)]
    vol = gaussian_blobs(shape, spacing, blobs)
    assert vol.shape == (3, 4, 5) and vol.dtype == np.float64
    # Voxel (x=3, y=1, z=2) sits at ((3-2)*1, (1-1.5)*0.5, (2-1)*2) = (1, -0.25, 2).
    d2_first = 1.0**2 + 0.25**2 + 2.0**2
    expected = 2.0 * np.exp(-d2_first / 2.0) + (-1.0) * 1.0
    assert vol[2, 1, 3] == pytest.approx(expected, abs=1e-14)
    # Symmetric blob at the origin: mirror voxels agree.
    single = gaussian_blobs(shape, spacing, blobs[:1])
    np.testing.assert_allclose(single, single[::-1, ::-1, ::-1], rtol=0, atol=1e-15)
    assert np.all(gaussian_blobs(shape, spacing, []) == 0.0)


def test_gaussian_blobs_rejects_nonpositive_sigma():
    """A blob of sigma 0 raises ValueError instead of dividing by zero."""
    with pytest.raises(ValueError, match="sigma must be positive"):
        gaussian_blobs((3, 3, 3), (1, 1, 1), [((0, 0, 0), 0.0, 1.0)])


def test_ml_ext_is_the_mirror_boundary_extension_of_the_samples():
    """ρ_ml_ext sampled on one period is exactly what boundary 'mirror' makes of the ρ_ml samples
    (spectrum.preprocess), 41³ -> 80³, and a shape with a 2-sample axis (left as is)."""
    from fdrender.renderer import spectrum

    for shape in [(41, 41, 41), (5, 7, 9), (2, 6, 3)]:
        extended = marschner_lobb_ext(shape)
        expected = spectrum.preprocess(marschner_lobb(shape), "mirror")[0]
        assert extended.shape == expected.shape
        np.testing.assert_allclose(extended, expected, rtol=0, atol=1e-14)


def test_ml_ext_field_folds_at_the_faces_and_equals_ml_inside():
    """rho_ml_ext equals rho_ml inside the box, mirrors it at z = 1, repeats with period 4 (period 2 along x and y,
    where rho_ml is even), and mirror_fold folds coordinates and signs as worked by hand."""
    rng = np.random.default_rng(5)
    x, y, z = rng.uniform(-1, 1, size=(3, 200))
    np.testing.assert_array_equal(marschner_lobb_ext_field(x, y, z), marschner_lobb_field(x, y, z))
    # mirrored at z = 1 (the paper's ρ_ml_ext: no jump between periods), period 4 along every axis
    np.testing.assert_allclose(marschner_lobb_ext_field(x, y, 2 - z), marschner_lobb_field(x, y, z), atol=1e-15)
    np.testing.assert_allclose(marschner_lobb_ext_field(x + 4, y - 8, z + 4), marschner_lobb_field(x, y, z), atol=1e-14)
    # along x and y, where ρ_ml is even, the mirror is the period-2 repetition
    np.testing.assert_allclose(marschner_lobb_ext_field(x + 2, y, z), marschner_lobb_field(x, y, z), atol=1e-14)
    q, sign = mirror_fold(np.array([1.5, -1.25, 3.5, 0.5]))
    np.testing.assert_allclose(q, [0.5, -0.75, -0.5, 0.5])
    np.testing.assert_array_equal(sign, [-1, -1, 1, 1])


def test_ml_ext_gradient_matches_central_differences_beyond_the_faces():
    """The analytic rho_ml_ext gradient outside the box (|coordinates| from 1.05 to 2.95) agrees with central
    differences of the folded field within 1e-6."""
    rng = np.random.default_rng(6)
    x, y, z = rng.uniform(1.05, 2.95, size=(3, 100)) * rng.choice([-1, 1], size=(3, 100))
    h = 1e-6
    f = marschner_lobb_ext_field
    gx, gy, gz = marschner_lobb_ext_gradient(x, y, z)
    for g, d in ((gx, (h, 0, 0)), (gy, (0, h, 0)), (gz, (0, 0, h))):
        numeric = (f(x + d[0], y + d[1], z + d[2]) - f(x - d[0], y - d[1], z - d[2])) / (2 * h)
        np.testing.assert_allclose(g, numeric, atol=1e-6)


def test_cosine_sum_samples_the_field_at_the_voxel_centres_and_checks_nyquist():
    """cosine_sum at a voxel worked by hand is the closed-form sum of cosines at that voxel's centre, its gradient
    agrees with a central difference, and a term at the Nyquist frequency is refused."""
    shape, spacing = (6, 5, 7), (1.0, 0.5, 2.0)
    terms = [((2, -2, 3), 0.7, 0.4), ((0, 1, 0), -0.3, 0.0)]
    volume = cosine_sum(shape, spacing, terms, offset=1.5)
    assert volume.shape == (7, 5, 6)
    # voxel (x=1, y=4, z=6) sits at (-1.5, 1.0, 6.0); the periods are (6, 2.5, 14)
    expected = 1.5 + 0.7 * np.cos(2 * np.pi * (2 * -1.5 / 6 - 2 * 1.0 / 2.5 + 3 * 6.0 / 14) + 0.4) \
        - 0.3 * np.cos(2 * np.pi * 1.0 / 2.5)
    assert volume[6, 4, 1] == pytest.approx(expected, abs=1e-14)
    gx, gy, gz = cosine_sum_gradient(0.3, -0.2, 1.1, (6, 2.5, 14), terms)
    h = 1e-6
    numeric = (cosine_sum_field(0.3 + h, -0.2, 1.1, (6, 2.5, 14), terms) - cosine_sum_field(0.3 - h, -0.2, 1.1, (6, 2.5, 14), terms)) / (2 * h)
    assert gx == pytest.approx(numeric, abs=1e-8)
    with pytest.raises(ValueError, match="Nyquist"):
        cosine_sum(shape, spacing, [((3, 0, 0), 1.0, 0.0)])  # 2|k| = nx = 6
