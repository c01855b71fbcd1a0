"""Procedural test signals (Marschner–Lobb and its mirrored extension, Gaussian blobs, band-limited cosine sums) and the world-space voxel lattice."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

# Every function here is pure and float64: these are references, so precision is not traded for speed.


def marschner_lobb_field(x, y, z, f_m: float = 6.0, alpha: float = 0.25) -> np.ndarray:
    """The Marschner–Lobb test signal ρ_ml on [-1, 1]³ (Marschner & Lobb, Vis 1994).

    ρ(x, y, z) = (1 − sin(πz/2) + α (1 + ρ_r(√(x² + y²)))) / (2 (1 + α)),
    ρ_r(r) = cos(2π f_m cos(πr/2)).

    Parameters
    ----------
    x, y, z : array_like
        Coordinates (broadcast against each other).
    f_m : float
        Modulation frequency (6 in the original paper).
    alpha : float
        Weight of the radial modulation (0.25 in the original paper).

    Returns
    -------
    ndarray of float64, the broadcast shape of x, y, z. Values lie in [0, 1].
    """
    x, y, z = (np.asarray(c, dtype=np.float64) for c in (x, y, z))
    r = np.hypot(x, y)
    rho_r = np.cos(2.0 * np.pi * f_m * np.cos(0.5 * np.pi * r))
    return (1.0 - np.sin(0.5 * np.pi * z) + alpha * (1.0 + rho_r)) / (2.0 * (1.0 + alpha))


def marschner_lobb_gradient(x, y, z, f_m: float = 6.0, alpha: float = 0.25):
    """The analytic gradient of `marschner_lobb_field`.

    Parameters
    ----------
    x, y, z, f_m, alpha
        As for `marschner_lobb_field`.

    Returns
    -------
    (gx, gy, gz) : tuple of ndarray of float64, each of the broadcast shape of x, y, z.
    """
    x, y, z = (np.asarray(c, dtype=np.float64) for c in (x, y, z))
    x, y, z = np.broadcast_arrays(x, y, z)
    r = np.hypot(x, y)
    norm = 1.0 / (2.0 * (1.0 + alpha))
    # dρ_r/dr = π² f_m sin(2π f_m cos(πr/2)) sin(πr/2), and ∂r/∂x = x/r. sin(πr/2)/r is written as
    # (π/2) sinc(r/2) so the axis r = 0 needs no special case (the limit is π/2, finite).
    radial = (
        alpha * norm * np.pi**2 * f_m
        * np.sin(2.0 * np.pi * f_m * np.cos(0.5 * np.pi * r))
        * (0.5 * np.pi) * np.sinc(0.5 * r)
    )
    gx = radial * x
    gy = radial * y
    gz = -norm * 0.5 * np.pi * np.cos(0.5 * np.pi * z)
    return gx, gy, gz


def mirror_fold(p) -> tuple[np.ndarray, np.ndarray]:
    """(q, dq/dp): p folded into [-1, 1] by reflection at ±1 (period 4), and the sign of the fold there.

    On the lattice −1 + 2i/(n−1) this is the whole-sample symmetric extension
    [v_0 .. v_{n−1}, v_{n−2} .. v_1] repeated (spectrum.preprocess's 'mirror'): sample i and sample
    2(n−1) − i hold the same value.
    """
    q = np.mod(np.asarray(p, dtype=np.float64) + 1.0, 4.0)
    back = q > 2.0
    return np.where(back, 3.0 - q, q - 1.0), np.where(back, -1.0, 1.0)


def marschner_lobb_ext_field(x, y, z, f_m: float = 6.0, alpha: float = 0.25) -> np.ndarray:
    """ρ_ml_ext: ρ_ml mirrored at the faces of [-1, 1]³ along every axis, defined everywhere (period 4).

    The field the boundary 'mirror' extends the sampled ρ_ml to. Along z this removes the jump of
    ρ_ml between its periods (the paper's ρ_ml_ext); along x and y, where ρ_ml is even, the mirror
    image equals the period-2 repetition. Inside [-1, 1]³ it is ρ_ml.
    """
    (x, _), (y, _), (z, _) = (mirror_fold(c) for c in (x, y, z))
    return marschner_lobb_field(x, y, z, f_m=f_m, alpha=alpha)


def marschner_lobb_ext_gradient(x, y, z, f_m: float = 6.0, alpha: float = 0.25):
    """The analytic gradient of `marschner_lobb_ext_field` (the fold's sign times ρ_ml's gradient)."""
    (x, sx), (y, sy), (z, sz) = (mirror_fold(c) for c in (x, y, z))
    gx, gy, gz = marschner_lobb_gradient(x, y, z, f_m=f_m, alpha=alpha)
    return gx * sx, gy * sy, gz * sz


def marschner_lobb_ext(
    shape_xyz: Sequence[int] = (41, 41, 41), f_m: float = 6.0, alpha: float = 0.25
) -> np.ndarray:
    """ρ_ml_ext sampled on one period: 2n − 2 samples per axis (n > 2) of the lattice −1 + 2i/(n−1).

    Equals spectrum.preprocess(marschner_lobb(shape_xyz), 'mirror')[0]: (nz', ny', nx'), float64.
    """
    nx, ny, nz = _shape3(shape_xyz)
    # an axis of 2 samples is not extended by 'mirror' (there is nothing between its ends to reflect)
    x, y, z = (np.arange(2 * n - 2 if n > 2 else n) * 2.0 / (n - 1) - 1.0 for n in (nx, ny, nz))
    return np.ascontiguousarray(marschner_lobb_ext_field(x[None, None, :], y[None, :, None], z[:, None, None],
                                                         f_m=f_m, alpha=alpha))


def lattice_coordinates(n: int) -> np.ndarray:
    """The n sample positions −1 + 2i/(n−1), i = 0..n−1, spanning [-1, 1] inclusive (n ≥ 2)."""
    if int(n) != n or n < 2:
        raise ValueError(f"a lattice axis needs at least 2 samples (got {n!r}; expected an integer >= 2)")
    return np.linspace(-1.0, 1.0, int(n))


def marschner_lobb(
    shape_xyz: Sequence[int] = (41, 41, 41), f_m: float = 6.0, alpha: float = 0.25
) -> np.ndarray:
    """Sample ρ_ml on the lattice −1 + 2i/(n−1) per axis (the standard 41³ lattice spans [-1, 1]).

    Parameters
    ----------
    shape_xyz : (nx, ny, nz)
        Samples per axis, each at least 2.
    f_m, alpha
        As for `marschner_lobb_field`.

    Returns
    -------
    ndarray of float64, shape (nz, ny, nx), C-contiguous.
    """
    nx, ny, nz = _shape3(shape_xyz)
    x = lattice_coordinates(nx)[None, None, :]
    y = lattice_coordinates(ny)[None, :, None]
    z = lattice_coordinates(nz)[:, None, None]
    return np.ascontiguousarray(marschner_lobb_field(x, y, z, f_m=f_m, alpha=alpha))


def voxel_world_coordinates(shape_xyz: Sequence[int], spacing_xyz: Sequence[float]):
    """World positions of the voxel centres, as docs/design.md §1 defines them (volume centred on the origin).

    Voxel (x, y, z) sits at ((x − (nx−1)/2)·sx, (y − (ny−1)/2)·sy, (z − (nz−1)/2)·sz).

    Parameters
    ----------
    shape_xyz : (nx, ny, nz)
    spacing_xyz : (sx, sy, sz)

    Returns
    -------
    (X, Y, Z) : float64 arrays of shapes (1, 1, nx), (1, ny, 1), (nz, 1, 1), which broadcast to
    (nz, ny, nx), the array layout a[z, y, x].
    """
    nx, ny, nz = _shape3(shape_xyz, minimum=1)
    sx, sy, sz = (float(s) for s in spacing_xyz)
    X = ((np.arange(nx) - (nx - 1) / 2.0) * sx)[None, None, :]
    Y = ((np.arange(ny) - (ny - 1) / 2.0) * sy)[None, :, None]
    Z = ((np.arange(nz) - (nz - 1) / 2.0) * sz)[:, None, None]
    return X, Y, Z


def gaussian_blobs(shape_xyz: Sequence[int], spacing_xyz: Sequence[float], blobs) -> np.ndarray:
    """A sum of isotropic Gaussians evaluated at the world positions of the voxel centres.

    value(p) = Σ a · exp(−|p − c|² / (2σ²)) over the blobs.

    Parameters
    ----------
    shape_xyz : (nx, ny, nz)
    spacing_xyz : (sx, sy, sz)
        World size of a voxel; positions follow `voxel_world_coordinates`.
    blobs : sequence of (center_xyz, sigma, amplitude)
        Centre in world coordinates, standard deviation σ > 0 in world units, amplitude a.

    Returns
    -------
    ndarray of float64, shape (nz, ny, nx), C-contiguous; all zeros when `blobs` is empty.
    """
    X, Y, Z = voxel_world_coordinates(shape_xyz, spacing_xyz)
    out = np.zeros(np.broadcast_shapes(X.shape, Y.shape, Z.shape), dtype=np.float64)
    for center, sigma, amplitude in blobs:
        cx, cy, cz = (float(c) for c in center)
        sigma = float(sigma)
        if not sigma > 0.0:
            raise ValueError(f"a blob's sigma must be positive (got {sigma!r}; expected > 0)")
        # Separable: three 1-D exponentials and one outer product instead of a 3-D exp.
        ex = np.exp(-((X - cx) ** 2) / (2.0 * sigma**2))
        ey = np.exp(-((Y - cy) ** 2) / (2.0 * sigma**2))
        ez = np.exp(-((Z - cz) ** 2) / (2.0 * sigma**2))
        out += float(amplitude) * (ez * ey * ex)
    return out


def _shape3(shape_xyz: Sequence[int], minimum: int = 2) -> tuple[int, int, int]:
    shape = tuple(shape_xyz)
    if len(shape) != 3 or any(int(n) != n or n < minimum for n in shape):
        raise ValueError(
            f"shape must be three integers (nx, ny, nz) (got {shape_xyz!r}; expected each >= {minimum})"
        )
    return tuple(int(n) for n in shape)  # type: ignore[return-value]


Term = tuple[Sequence[int], float, float]  # (frequency (kx, ky, kz) in cycles per period, amplitude, phase)


def cosine_sum_field(x, y, z, period_xyz: Sequence[float], terms: Sequence[Term], offset: float = 0.0) -> np.ndarray:
    """A sum of plane cosines, periodic in the box: offset + Σ a cos(2π Σ_axis k_axis p_axis / L_axis + φ).

    Parameters
    ----------
    x, y, z : array_like
        World coordinates (broadcast against each other).
    period_xyz : (Lx, Ly, Lz)
        The period along each axis, in world units (a volume's box: n · spacing).
    terms : sequence of ((kx, ky, kz), amplitude, phase)
        Integer frequencies in cycles per period, the amplitude and the phase in radians.
    offset : float
        A constant added to the sum.

    Returns
    -------
    ndarray of float64, the broadcast shape of x, y, z.
    """
    x, y, z = (np.asarray(c, dtype=np.float64) for c in (x, y, z))
    out = np.full(np.broadcast_shapes(x.shape, y.shape, z.shape), float(offset))
    for (kx, ky, kz), amplitude, phase in terms:
        wx, wy, wz = (2.0 * np.pi * k / L for k, L in zip((kx, ky, kz), period_xyz, strict=True))
        out += amplitude * np.cos(wx * x + wy * y + wz * z + phase)
    return out


def cosine_sum_gradient(x, y, z, period_xyz: Sequence[float], terms: Sequence[Term]):
    """The analytic gradient (gx, gy, gz) of `cosine_sum_field` (world units), each of the broadcast shape."""
    x, y, z = (np.asarray(c, dtype=np.float64) for c in (x, y, z))
    shape = np.broadcast_shapes(x.shape, y.shape, z.shape)
    gradient = [np.zeros(shape), np.zeros(shape), np.zeros(shape)]
    for (kx, ky, kz), amplitude, phase in terms:
        w = [2.0 * np.pi * k / L for k, L in zip((kx, ky, kz), period_xyz, strict=True)]
        sine = -amplitude * np.sin(w[0] * x + w[1] * y + w[2] * z + phase)
        for axis in range(3):
            gradient[axis] = gradient[axis] + w[axis] * sine
    return tuple(gradient)


def cosine_sum(shape_xyz: Sequence[int], spacing_xyz: Sequence[float], terms: Sequence[Term],
               offset: float = 0.0) -> np.ndarray:
    """`cosine_sum_field` with the volume's box as its period, sampled at the voxel centres.

    Every frequency must lie below the Nyquist frequency of its axis (2 |k_axis| < n_axis): then the
    samples determine the field, the periodic sinc interpolant of the samples (boundary 'periodic')
    is the field itself, and any resampling in the frequency domain is exact.

    Returns
    -------
    ndarray of float64, shape (nz, ny, nx), C-contiguous.
    """
    shape = _shape3(shape_xyz, minimum=1)
    check_band_limit(shape, terms)
    X, Y, Z = voxel_world_coordinates(shape, spacing_xyz)
    period = [n * float(s) for n, s in zip(shape, spacing_xyz, strict=True)]
    return np.ascontiguousarray(cosine_sum_field(X, Y, Z, period, terms, offset))


def check_band_limit(shape_xyz: Sequence[int], terms: Sequence[Term]) -> None:
    """Raise ValueError unless every term's frequencies are integers below the Nyquist frequency of a
    volume of shape_xyz (2 |k| < n per axis)."""
    for frequency, _, _ in terms:
        if len(frequency) != 3 or any(int(k) != k for k in frequency):
            raise ValueError(f"a cosine's frequency must be three integers (kx, ky, kz) (got {frequency!r})")
        if any(2 * abs(int(k)) >= n for k, n in zip(frequency, shape_xyz, strict=True)):
            raise ValueError(
                f"a cosine's frequency {tuple(frequency)!r} is not below the Nyquist frequency of a volume of shape "
                f"{tuple(shape_xyz)!r} (expected 2 |k| < n per axis)")
