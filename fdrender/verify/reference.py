"""Analytic references for tests and benchmarks: exact or finely integrated renders of analytic fields."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np
from scipy.special import ndtr

from fdrender.io import phantoms
from fdrender.renderer import optics, perspective, view
from fdrender.renderer.pipeline import Frame
from fdrender.scene import CameraSpec, Scene

Blob = tuple[Sequence[float], float, float]  # (centre (x, y, z) world, sigma world, amplitude)

# How a reference samples a ray (see `trace`).
QUADRATURES = ("converged", "slices", "rays")
# The converged reference's step along a ray (voxel units): the midpoint rule's error falls as its
# square, and ~1e-5 relative on rho_ml at 41^3 is far below any renderer's error there.
FINE_DISTANCE = 1 / 32
# Gauss-Legendre nodes per step of a numerical line integral (x-ray of a field with no closed form).
_GAUSS_NODES = 4
# Points evaluated at once: bounds the memory of a reference (values, gradients, colours).
_POINTS_PER_CHUNK = 2**19
# Bisection/Newton steps locating a crossing or a maximum within its bracket (a bracket is a sample
# apart; 2^-50 of it is below float64 resolution of t).
_ROOT_STEPS = 50
# Samples composited per pass, and the transmittance below which what lies behind is dropped (it adds
# less than this times the brightest colour: far below float64's use here and float32's in the renderer).
_BLOCK = 128
_OPAQUE = 1e-13
_GOLDEN_STEPS = 60


class Field(Protocol):
    """An analytic scalar field in world space (docs/design.md §1): value and gradient at points (..., 3).

    A field may also offer `line_integral(origins, forward, t0, t1)`: the world-length integral of the
    value along P + t f from t0 to t1, in closed form; and `breaks(origins, forward)`: (R, B) t where the
    rays cross a surface on which the field or its gradient jumps, so that a converged integral steps
    across them instead of straddling them (a jump straddled costs O(step), not O(step^2)).
    """

    def value(self, points: np.ndarray) -> np.ndarray: ...

    def gradient(self, points: np.ndarray) -> np.ndarray: ...


def _xyz(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    points = np.asarray(points, dtype=np.float64)
    return points[..., 0], points[..., 1], points[..., 2]


def sample(field: Field, shape_xyz, spacing) -> np.ndarray:
    """The (nz, ny, nx) volume of the field's values at the voxel centres (docs/design.md §1), float64."""
    X, Y, Z = phantoms.voxel_world_coordinates(shape_xyz, spacing)
    X, Y, Z = np.broadcast_arrays(X, Y, Z)
    return np.ascontiguousarray(field.value(np.stack([X, Y, Z], axis=-1)))


@dataclass(frozen=True)
class GaussianBlobs:
    """Σ a exp(-|p - c|² / 2σ²) over (centre c world, σ world, amplitude a); its line integrals in closed form."""

    blobs: tuple[Blob, ...]

    def value(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64)
        out = np.zeros(points.shape[:-1])
        for centre, sigma, amplitude in self.blobs:
            out += amplitude * np.exp(-np.sum((points - np.asarray(centre)) ** 2, axis=-1) / (2 * sigma**2))
        return out

    def gradient(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64)
        out = np.zeros(points.shape)
        for centre, sigma, amplitude in self.blobs:
            offset = points - np.asarray(centre)
            weight = amplitude * np.exp(-np.sum(offset**2, axis=-1) / (2 * sigma**2)) / sigma**2
            out -= weight[..., None] * offset
        return out

    def line_integral(self, origins: np.ndarray, forward: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
        """a sqrt(2π) σ exp(-d²/2σ²) [Φ((t1 - tc)/σ) - Φ((t0 - tc)/σ)] per blob: d the distance from c to the
        ray, tc the t closest to c."""
        out = np.zeros(np.shape(t0))
        for centre, sigma, amplitude in self.blobs:
            to_centre = np.asarray(centre, dtype=np.float64) - origins
            # forward (3,), or one direction per ray (..., 3): a perspective view's
            t_c = to_centre @ forward if np.ndim(forward) == 1 else np.sum(to_centre * forward, axis=-1)
            d2 = np.sum(to_centre**2, axis=-1) - t_c**2
            along = ndtr((t1 - t_c) / sigma) - ndtr((t0 - t_c) / sigma)
            out += amplitude * math.sqrt(2 * math.pi) * sigma * np.exp(-d2 / (2 * sigma**2)) * along
        return out

    def sample(self, shape_xyz, spacing) -> np.ndarray:
        return phantoms.gaussian_blobs(shape_xyz, spacing, self.blobs)


@dataclass(frozen=True)
class CosineSum:
    """A band-limited field periodic in a volume's box: offset + Σ a cos(2π Σ k_axis p_axis / (n_axis s_axis) + φ).

    terms : ((kx, ky, kz) integer cycles per box, amplitude, phase). Every 2|k_axis| < n_axis, so the
    samples determine the field and boundary 'periodic' with the sinc interpolant reproduces it exactly.
    """

    shape_xyz: tuple[int, int, int]
    spacing: tuple[float, float, float]
    terms: tuple[phantoms.Term, ...]
    offset: float = 0.0

    def __post_init__(self):
        phantoms.check_band_limit(self.shape_xyz, self.terms)

    @property
    def period(self) -> tuple[float, float, float]:
        return tuple(n * float(s) for n, s in zip(self.shape_xyz, self.spacing, strict=True))

    def _angular(self, frequency) -> np.ndarray:
        return 2 * np.pi * np.asarray(frequency, dtype=np.float64) / np.asarray(self.period)

    def value(self, points: np.ndarray) -> np.ndarray:
        return phantoms.cosine_sum_field(*_xyz(points), self.period, self.terms, self.offset)

    def gradient(self, points: np.ndarray) -> np.ndarray:
        return np.stack(phantoms.cosine_sum_gradient(*_xyz(points), self.period, self.terms), axis=-1)

    def line_integral(self, origins: np.ndarray, forward: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
        """∫ cos(θ + w t) dt from t0 to t1 = L cos(θ + w t_mid) sinc(w L / 2π), L = t1 - t0 (no division by w)."""
        length, middle = t1 - t0, (t0 + t1) / 2
        out = self.offset * length
        for frequency, amplitude, phase in self.terms:
            omega = self._angular(frequency)
            w = float(omega @ forward)
            out = out + amplitude * length * np.cos(origins @ omega + phase + w * middle) * np.sinc(w * length / (2 * np.pi))
        return out

    def sample(self, shape_xyz=None, spacing=None) -> np.ndarray:
        """The volume on the field's own lattice (or another one: then no longer one period per box)."""
        shape = self.shape_xyz if shape_xyz is None else shape_xyz
        spacing = self.spacing if spacing is None else spacing
        if tuple(shape) == tuple(self.shape_xyz) and tuple(spacing) == tuple(self.spacing):
            return phantoms.cosine_sum(shape, spacing, self.terms, self.offset)
        return sample(self, shape, spacing)


@dataclass(frozen=True)
class MarschnerLobb:
    """ρ_ml on [-1, 1]³ as `phantoms.marschner_lobb` samples it: the lattice of shape_xyz and spacing spans
    [-1, 1] per axis, so world p maps to p / ((n - 1) s / 2). mirrored: ρ_ml_ext, the field boundary
    'mirror' extends the samples to (`phantoms.marschner_lobb_ext_field`); it differs from ρ_ml only in the
    half-voxel rim of the box outside [-1, 1]³."""

    shape_xyz: tuple[int, int, int] = (41, 41, 41)
    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0)
    mirrored: bool = False
    f_m: float = 6.0
    alpha: float = 0.25

    @property
    def half_extent(self) -> np.ndarray:
        """World half-width of [-1, 1] per axis: (n - 1) s / 2."""
        return (np.asarray(self.shape_xyz, dtype=np.float64) - 1) * np.asarray(self.spacing, dtype=np.float64) / 2

    def value(self, points: np.ndarray) -> np.ndarray:
        unit = np.asarray(points, dtype=np.float64) / self.half_extent
        function = phantoms.marschner_lobb_ext_field if self.mirrored else phantoms.marschner_lobb_field
        return function(*_xyz(unit), f_m=self.f_m, alpha=self.alpha)

    def gradient(self, points: np.ndarray) -> np.ndarray:
        unit = np.asarray(points, dtype=np.float64) / self.half_extent
        function = phantoms.marschner_lobb_ext_gradient if self.mirrored else phantoms.marschner_lobb_gradient
        return np.stack(function(*_xyz(unit), f_m=self.f_m, alpha=self.alpha), axis=-1) / self.half_extent

    def breaks(self, origins: np.ndarray, forward: np.ndarray) -> np.ndarray:
        """ρ_ml_ext's folds: the planes p_axis = ±1, where its gradient across them flips sign (x and y) or its
        curvature jumps (z). ρ_ml itself is smooth: none."""
        if not self.mirrored:
            return np.zeros((len(origins), 0))
        crossings = []
        for axis in range(3):
            if abs(forward[axis]) > 1e-15:
                for face in (-self.half_extent[axis], self.half_extent[axis]):
                    crossings.append((face - origins[:, axis]) / forward[axis])
        return np.stack(crossings, axis=1) if crossings else np.zeros((len(origins), 0))

    def sample(self, shape_xyz=None, spacing=None) -> np.ndarray:
        """The volume the renderer is given: phantoms.marschner_lobb on the field's own lattice (default)."""
        shape = self.shape_xyz if shape_xyz is None else shape_xyz
        spacing = self.spacing if spacing is None else spacing
        if tuple(shape) == tuple(self.shape_xyz):
            return phantoms.marschner_lobb(shape, f_m=self.f_m, alpha=self.alpha)
        return sample(self, shape, spacing)


def box_interval(origins: np.ndarray, forward: np.ndarray, shape_xyz, spacing) -> tuple[np.ndarray, np.ndarray]:
    """World path parameters (t_near, t_far) of the rays P + t f inside the volume's box (t_near >= t_far: a miss)."""
    half = np.asarray(shape_xyz, dtype=np.float64) * np.asarray(spacing, dtype=np.float64) / 2
    t_near = np.full(origins.shape[:-1], -np.inf)
    t_far = np.full(origins.shape[:-1], np.inf)
    for axis in range(3):
        d, o = forward[axis], origins[..., axis]
        if abs(d) < 1e-15:
            outside = (o < -half[axis]) | (o >= half[axis])
            t_far = np.where(outside, -np.inf, t_far)
            continue
        t0, t1 = (-half[axis] - o) / d, (half[axis] - o) / d
        t_near = np.maximum(t_near, np.minimum(t0, t1))
        t_far = np.minimum(t_far, np.maximum(t0, t1))
    return t_near, t_far


def pixel_rays(camera: CameraSpec, size: tuple[int, int], shape_xyz, spacing):
    """Every pixel's ray P + t f (docs/design.md §1) and the part of it in the volume's box: (origins (H, W, 3),
    directions: the camera's forward (3,), or in perspective each pixel's own (H, W, 3) from the eye, t_near,
    t_far (H, W); t_near >= t_far: a miss)."""
    if camera.projection == "perspective":
        eye, directions = perspective.pixel_rays(camera, size, spacing)
        half = np.asarray(shape_xyz, dtype=np.float64) * np.asarray(spacing, dtype=np.float64) / 2
        t_near, t_far = perspective.ray_spans(eye, directions, view.Region(low=tuple(-half), high=tuple(half)))
        return np.broadcast_to(eye, directions.shape), directions, t_near, t_far
    forward = view.camera_frame(camera)[0]
    origins = view.pixel_origins(camera, size, spacing)
    return (origins, forward, *box_interval(origins, forward, shape_xyz, spacing))


def gaussian_xray(camera: CameraSpec, size: tuple[int, int], shape_xyz, spacing, blobs: Sequence[Blob]) -> np.ndarray:
    """(H, W) x-ray image (line integral in voxel units) of a sum of Gaussians, clipped to the volume's box.

    Along a ray, a exp(-|p - c|^2 / 2 sigma^2) integrates to
    a sqrt(2 pi) sigma exp(-d^2 / 2 sigma^2) [Phi((t1 - tc) / sigma) - Phi((t0 - tc) / sigma)],
    d the distance from c to the ray, tc the t closest to c and [t0, t1] the part of the ray in the box.
    """
    origins, forward, t_near, t_far = pixel_rays(camera, size, shape_xyz, spacing)
    hit = t_near < t_far
    image = GaussianBlobs(tuple(blobs)).line_integral(origins, forward, np.where(hit, t_near, 0), np.where(hit, t_far, 0))
    return np.where(hit, image, 0) / view.voxel_unit(spacing)


# --- rendering -----------------------------------------------------------------------------------


def render(field: Field, scene: Scene, camera: CameraSpec, *, quadrature: str = "converged",
           shape_xyz=None, fine_distance: float = FINE_DISTANCE, closed_form: bool = True) -> Frame:
    """The frame `scene` would show of the analytic field from `camera`: same pixels, modes and conventions
    as pipeline.render_frame (docs/design.md §1), but float64 and free of resampling error.

    Parameters
    ----------
    field : Field
        GaussianBlobs, CosineSum, MarschnerLobb or any object with value and gradient at world points.
    scene : Scene
        The mode, sampling distance, transfer function, shading and lights; the box is scene.volume's
        (shape and spacing).
    camera : CameraSpec
    quadrature : {'converged', 'slices', 'rays'}
        See `trace`. 'converged' is the whole error's reference; 'slices' is the shear-warp's own samples
        and weights on the exact field, so a difference from the renderer is resampling (and warp) error
        alone; 'rays' is the ray caster's (fdrender.verify.raycast) samples.
    shape_xyz : (nx, ny, nz), optional
        The box, when scene.volume.shape does not say it (a .npy volume); else the field's own.
    fine_distance, closed_form
        See `trace`.

    Returns
    -------
    Frame with float64 rgba (premultiplied composite over the background; the raw value in R, G, B and
    the box coverage in A for mip and xray; iso: shaded, A = 1 where a surface is hit, 0 elsewhere, and
    the AOVs Z and N.X, N.Y, N.Z as modes.iso.iso_frame defines them).
    """
    spacing = tuple(float(s) for s in scene.volume.spacing)
    shape_xyz = _box_shape(field, scene, shape_xyz)
    size = camera.size or view.default_size(shape_xyz, spacing, camera.zoom)
    forward = view.camera_frame(camera)[0]
    origins = view.pixel_origins(camera, size, spacing)
    channels, covered = trace(field, scene, origins, forward, shape_xyz=shape_xyz, quadrature=quadrature,
                              fine_distance=fine_distance, closed_form=closed_form)
    return _frame(channels, covered, scene, forward)


def trace(field: Field, scene: Scene, origins: np.ndarray, forward: np.ndarray, *, quadrature: str = "converged",
          shape_xyz=None, fine_distance: float = FINE_DISTANCE, closed_form: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The channels of the rays origins + t forward (world, origins (..., 3)) through the field in the box.

    quadrature : {'converged', 'slices', 'rays'}
        'converged': the continuous integral along each ray. xray: the field's `line_integral` (closed form)
        where it has one and closed_form is True, else Gauss-Legendre on steps of at most fine_distance
        voxel units; composite: the emission-absorption integral by the opacity-corrected over operator on
        steps of at most fine_distance (error ~ fine_distance^2); mip: the largest of those samples
        refined by golden-section search; iso: the first crossing, bracketed by those samples and solved
        by bisection and Newton steps.
        'slices': the shear-warp pipeline's samples (view.ray_samples: planes of constant k, centred in
        the box, sampling_distance apart along every ray; "standard": one per voxel slice), each weighted
        by the share of its cell inside the box, the scene's opacity correction; iso: the crossing lies
        between the first two samples that bracket it (as the pipeline looks for it), solved exactly.
        'rays': the ray caster's samples (fdrender.verify.raycast: t = m sampling_distance from the image plane),
        weighted likewise.
    shape_xyz : the box (see `render`).

    Returns
    -------
    (channels, covered): float64 channels (C, ...) as fdrender.renderer.modes (finish) lay them out (composite: 4,
    premultiplied RGBA without the background; mip, xray: 1, the value, 0 outside the box; iso: 5, the hit
    (0 or 1), Z (world t of the hit, +inf without one) and the world gradient there), and the rays that
    cross the box (...).
    """
    if quadrature not in QUADRATURES:
        raise ValueError(f"unknown quadrature {quadrature!r} (expected one of {', '.join(QUADRATURES)})")
    mode = scene.render.mode
    spacing = tuple(float(s) for s in scene.volume.spacing)
    shape_xyz = _box_shape(field, scene, shape_xyz)
    forward = np.asarray(forward, dtype=np.float64)
    origins = np.asarray(origins, dtype=np.float64)
    flat = origins.reshape(-1, 3)
    t_near, t_far = box_interval(flat, forward, shape_xyz, spacing)
    covered = t_near < t_far
    count = {"composite": 4, "iso": 5}.get(mode, 1)
    out = np.zeros((count, len(flat)))
    if mode == "iso":
        out[1] = np.inf
    rays = np.flatnonzero(covered)
    ray = _Rays(field, scene, forward, shape_xyz, spacing, quadrature, fine_distance)
    if len(rays):
        per_ray = max(1, _POINTS_PER_CHUNK // ray.samples_per_ray(t_far[rays] - t_near[rays]))
        for start in range(0, len(rays), per_ray):
            chunk = rays[start:start + per_ray]
            out[:, chunk] = ray.channels(flat[chunk], t_near[chunk], t_far[chunk], closed_form)
    shape = origins.shape[:-1]
    return out.reshape((count,) + shape), covered.reshape(shape)


def _box_shape(field: Field, scene: Scene, shape_xyz) -> tuple[int, int, int]:
    shape = shape_xyz or scene.volume.shape or getattr(field, "shape_xyz", None)
    if shape is None:
        raise ValueError("reference: the volume's shape is unknown (give shape_xyz, or a scene with volume.shape)")
    return tuple(int(n) for n in shape)


class _Rays:
    """Samples along a chunk of rays of one direction, and what each mode makes of them."""

    def __init__(self, field: Field, scene: Scene, forward: np.ndarray, shape_xyz, spacing, quadrature: str,
                 fine_distance: float):
        self.field, self.scene, self.forward = field, scene, forward
        self.shape_xyz, self.spacing, self.quadrature = shape_xyz, np.asarray(spacing), quadrature
        self.h = view.voxel_unit(tuple(spacing))
        self.fine = float(fine_distance)
        direction = forward / self.spacing  # index space, as view.factorize
        self.k = int(np.argmax(np.abs(direction)))
        self.direction = direction
        step_length = float(np.linalg.norm(direction / direction[self.k] * self.spacing) / self.h)
        # classic shear-warp samples each voxel slice once, whatever the scene's sampling distance
        standard = scene.render.method == "standard"
        self.sampling_distance = step_length if standard else scene.render.sampling_distance
        self.positions, self.cells, _ = view.ray_samples(shape_xyz[self.k], step_length, self.sampling_distance)

    def samples_per_ray(self, chords: np.ndarray) -> int:
        if self.quadrature == "slices":
            return len(self.positions)
        step = self.sampling_distance if self.quadrature == "rays" else self.fine
        nodes = _GAUSS_NODES if self.scene.render.mode == "xray" else 1
        return nodes * (int(math.ceil(float(chords.max()) / (step * self.h))) + 8)  # + the pieces between breaks

    def fine_steps(self, origins, t_near, t_far, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(t (R, M), world length of the step each stands for (R, M)): [t_near, t_far] cut at the field's
        breaks, each piece into equal steps of at most fine_distance voxel units, `nodes` (fractions of a
        step, ascending) in each step."""
        ends = [t_near[:, None], t_far[:, None]]
        if hasattr(self.field, "breaks"):
            ends.insert(1, np.clip(self.field.breaks(origins, self.forward), t_near[:, None], t_far[:, None]))
        ends = np.sort(np.concatenate(ends, axis=1), axis=1)
        t, length = [], []
        for a, b in zip(ends[:, :-1].T, ends[:, 1:].T, strict=True):
            piece = b - a
            if not piece.max() > 0:
                continue
            steps = max(1, int(math.ceil(float(piece.max()) / (self.fine * self.h) - 1e-9)))
            fraction = ((np.arange(steps)[:, None] + nodes[None, :]) / steps).ravel()
            t.append(a[:, None] + piece[:, None] * fraction)
            length.append(np.broadcast_to((piece / steps)[:, None], t[-1].shape))
        return np.concatenate(t, axis=1), np.concatenate(length, axis=1)

    def placement(self, origins, t_near, t_far) -> tuple[np.ndarray, np.ndarray]:
        """(t (R, M) world, ascending; path (R, M) the voxel units of ray each sample stands for, 0 if none)."""
        ds = self.sampling_distance * self.h
        if self.quadrature == "converged":
            t, length = self.fine_steps(origins, t_near, t_far, nodes=np.array([0.5]))
            return t, length / self.h
        if self.quadrature == "slices":
            centre = (np.asarray(self.shape_xyz, dtype=np.float64) - 1) / 2
            o_k = origins[:, self.k] / self.spacing[self.k] + centre[self.k]
            d_k = self.direction[self.k]
            t = (self.positions[None, :] - o_k[:, None]) / d_k
            ends = (self.cells[None, :, :] - o_k[:, None, None]) / d_k
            lo, hi = ends.min(axis=2), ends.max(axis=2)
            if d_k < 0:
                t, lo, hi = t[:, ::-1], lo[:, ::-1], hi[:, ::-1]
        else:
            m = np.arange(math.floor(float(t_near.min()) / ds), math.ceil(float(t_far.max()) / ds) + 1)
            t = np.broadcast_to(m * ds, (len(origins), len(m)))
            lo, hi = t - ds / 2, t + ds / 2
        share = np.clip(np.minimum(hi, t_far[:, None]) - np.maximum(lo, t_near[:, None]), 0, None) / ds
        return t, share * self.sampling_distance

    def points(self, origins, t) -> np.ndarray:
        return origins[:, None, :] + t[..., None] * self.forward

    def channels(self, origins, t_near, t_far, closed_form: bool) -> np.ndarray:
        mode = self.scene.render.mode
        if mode == "xray":
            return self.xray(origins, t_near, t_far, closed_form)[None]
        if mode == "iso":
            return self.iso(origins, t_near, t_far)
        t, path = self.placement(origins, t_near, t_far)
        if mode == "mip":
            return self.mip(origins, t, path, t_near, t_far)[None]
        return self.composite(origins, t, path)

    def xray(self, origins, t_near, t_far, closed_form: bool) -> np.ndarray:
        if self.quadrature == "converged":
            if closed_form and hasattr(self.field, "line_integral"):
                return self.field.line_integral(origins, self.forward, t_near, t_far) / self.h
            nodes, weights = np.polynomial.legendre.leggauss(_GAUSS_NODES)
            t, length = self.fine_steps(origins, t_near, t_far, nodes=(nodes + 1) / 2)
            values = self.field.value(self.points(origins, t))
            return np.sum(values * length * np.tile(weights / 2, t.shape[1] // _GAUSS_NODES), axis=1) / self.h
        t, path = self.placement(origins, t_near, t_far)
        return np.sum(self.field.value(self.points(origins, t)) * path, axis=1)

    def mip(self, origins, t, path, t_near, t_far) -> np.ndarray:
        if self.quadrature != "converged":
            values = np.where(path > 0, self.field.value(self.points(origins, t)), -np.inf)
            return values.max(axis=1)
        # the samples and both ends of the chord; then a golden-section search around the largest
        t = np.concatenate([t_near[:, None], t, t_far[:, None]], axis=1)
        values = self.field.value(self.points(origins, t))
        best = np.argmax(values, axis=1)
        rows = np.arange(len(t))
        lo = t[rows, np.maximum(best - 1, 0)]
        hi = t[rows, np.minimum(best + 1, t.shape[1] - 1)]
        ratio = (math.sqrt(5) - 1) / 2
        a, b = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
        fa, fb = self._along(origins, a), self._along(origins, b)
        for _ in range(_GOLDEN_STEPS):  # one new point per step and ray: the other is kept
            left = fa > fb  # the maximum lies in [lo, b]: b becomes hi, a becomes b
            lo, hi = np.where(left, lo, a), np.where(left, b, hi)
            fresh = np.where(left, hi - ratio * (hi - lo), lo + ratio * (hi - lo))
            f_fresh = self._along(origins, fresh)
            a, b, fa, fb = (np.where(left, fresh, b), np.where(left, a, fresh),
                            np.where(left, f_fresh, fb), np.where(left, fa, f_fresh))
        return np.maximum(values[rows, best], np.maximum(fa, fb))

    def _along(self, origins, t) -> np.ndarray:
        return self.field.value(origins + t[:, None] * self.forward)

    def composite(self, origins, t, path) -> np.ndarray:
        """Front to back, a block of samples at a time; rays stop once nothing behind can show (_OPAQUE), and
        gradients are evaluated only where a sample is visible."""
        scene = self.scene
        tf, render = scene.transfer_function, scene.render
        lights = optics.frame_lights(scene.lighting, self.forward) if render.shading else None
        needs_gradient = render.shading or tf.gradient_weight is not None
        color, transmittance = np.zeros((3, len(t))), np.ones(len(t))
        for start in range(0, t.shape[1], _BLOCK):
            live = np.flatnonzero(transmittance > _OPAQUE)
            if not len(live):
                break
            block = np.s_[start:start + _BLOCK]
            points = self.points(origins[live], t[live, block])
            length = path[live, block]
            rgb, opacity = optics.classify(self.field.value(points), tf)
            opacity = np.where(length > 0, opacity, 0.0)
            if needs_gradient:
                seen = opacity > 0
                gradient = np.moveaxis(self.field.gradient(points[seen]), -1, 0)
                if tf.gradient_weight is not None:
                    lo, hi = tf.gradient_weight
                    magnitude = np.sqrt(np.sum(gradient**2, axis=0)) * self.h
                    opacity[seen] *= np.clip((magnitude - lo) / (hi - lo), 0, 1)
                if lights is not None:
                    rgb[:, seen] = optics.shade(rgb[:, seen], gradient, lights)
            alpha = optics.corrected_opacity(opacity, length)
            through = np.cumprod(1 - alpha, axis=1)
            before = transmittance[live, None] * np.concatenate([np.ones((len(live), 1)), through[:, :-1]], axis=1)
            color[:, live] += np.sum(rgb * (alpha * before), axis=2)
            transmittance[live] *= through[:, -1]
        return np.concatenate([color, (1 - transmittance)[None]])

    def iso(self, origins, t_near, t_far) -> np.ndarray:
        iso = self.scene.render.iso_value or 0.0
        if self.quadrature == "converged":
            t, _ = self.fine_steps(origins, t_near, t_far, nodes=np.array([0.0]))
            t = np.concatenate([t, t_far[:, None]], axis=1)
            valid = np.ones(t.shape, dtype=bool)
        else:
            t, path = self.placement(origins, t_near, t_far)
            valid = path > 0  # a ray's samples are consecutive
        below = self.field.value(self.points(origins, t)) <= iso
        crossing = valid[:, :-1] & valid[:, 1:] & (below[:, :-1] != below[:, 1:])
        hit = crossing.any(axis=1)
        first = np.argmax(crossing, axis=1)
        rows = np.arange(len(t))
        lo, hi = t[rows, first], t[rows, first + 1]
        root = self._root(origins, lo, hi, below[rows, first], iso)
        gradient = self.field.gradient(origins + root[:, None] * self.forward)
        out = np.zeros((5, len(t)))
        out[0] = hit
        out[1] = np.where(hit, root, np.inf)
        out[2:] = np.where(hit, gradient.T, 0)
        return out

    def _root(self, origins, lo, hi, lo_below, iso) -> np.ndarray:
        """The crossing of the iso value in [lo, hi] (value - iso changes sign there): Newton steps kept
        inside the shrinking bracket, bisection where a step would leave it."""
        u = (lo + hi) / 2
        for _ in range(_ROOT_STEPS):
            point = origins + u[:, None] * self.forward
            residual = self.field.value(point) - iso
            slope = self.field.gradient(point) @ self.forward
            # the crossing lies above u where u is on the same side of the iso value as lo
            above = (residual <= 0) == lo_below
            lo, hi = np.where(above, u, lo), np.where(above, hi, u)
            step = u - residual / np.where(np.abs(slope) > 1e-300, slope, 1e-300)
            u = np.where((step > lo) & (step < hi), step, (lo + hi) / 2)
        return u


def _frame(channels: np.ndarray, covered: np.ndarray, scene: Scene, forward: np.ndarray) -> Frame:
    """The float64 Frame of the channels, by the rules of the modes (Mode.rgba, modes.iso.iso_frame)."""
    mode, render = scene.render.mode, scene.render
    rgba = np.zeros(channels.shape[1:] + (4,))
    if mode == "composite":
        alpha = np.clip(channels[3], 0, 1)
        rgba[..., 3] = alpha
        rgba[..., :3] = np.clip(np.moveaxis(channels[:3], 0, -1), 0, alpha[..., None])
        back = np.asarray(render.background or (0.0, 0.0, 0.0, 0.0), dtype=np.float64)
        rgba += (1 - rgba[..., 3:4]) * np.append(back[:3] * back[3], back[3])
        return Frame(rgba=rgba, mode=mode)
    if mode != "iso":
        rgba[..., :3] = np.where(covered, channels[0], 0)[..., None]
        rgba[..., 3] = covered
        return Frame(rgba=rgba, mode=mode)
    tf = scene.transfer_function
    color = optics.classify(np.array([render.iso_value]), tf)[0][:, 0] if tf.points else np.ones(3)
    hit = channels[0] > 0
    gradient = channels[2:5]
    norm = np.sqrt(np.sum(gradient**2, axis=0))
    normal = np.where(norm > 0, -gradient / np.where(norm > 0, norm, 1), 0)
    base = np.broadcast_to(np.asarray(color, dtype=np.float64)[:, None, None], gradient.shape)
    shaded = np.clip(optics.shade(base, gradient, optics.frame_lights(scene.lighting, forward)), 0, 1)
    rgba[..., :3] = np.where(hit[..., None], np.moveaxis(shaded, 0, -1), 0)
    rgba[..., 3] = hit
    aovs = {"Z": np.where(hit, channels[1], np.inf)}
    for name, component in zip(("N.X", "N.Y", "N.Z"), normal, strict=True):
        aovs[name] = np.where(hit, component, 0)
    return Frame(rgba=rgba, mode=mode, aovs=aovs)
