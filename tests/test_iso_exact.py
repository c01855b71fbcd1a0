"""Iso hits solved on each pixel's own ray: accurate to float precision on band-limited blobs, on each
method's own interpolant, and no crossing missed that a dense march of the same ray finds."""

import sys

import numpy as np
import pytest

from fdrender.errors import FdrenderError
from fdrender.io import phantoms
from fdrender.renderer import modes, pipeline, refine, view
from fdrender.renderer.modes import iso as iso_mode
from fdrender.run.prepare import prepare
from fdrender.scene import CameraSpec, RenderSpec, Scene, VolumeSpec

# Overlapping Gaussians, sigma 2-4 voxels of the coarsest axis (band-limited to float precision there)
BLOBS = [((2.0, -1.5, 0.5), 3.5, 1.0), ((-6.0, 4.0, -2.0), 2.7, 0.9), ((5.0, 6.0, 3.0), 2.6, 0.8),
         ((-3.0, -7.0, 4.0), 3.0, 1.0)]
ISO = 0.4
EXTENT = (48.0, 44.0, 40.0)  # world box: 4 sigma of every blob inside it, whatever the spacing
SIZE = (150, 130)
CASES = [((1.0, 1.0, 1.0), (30, 20)), ((1.0, 1.0, 1.0), (135, -35)), ((1.0, 1.0, 1.0), (250, 60)),
         ((1.0, 0.8, 1.3), (30, 20)), ((1.0, 0.8, 1.3), (135, -35)), ((0.9, 1.0, 1.3), (300, 10))]


def field(points):
    """The blobs' analytic value and gradient at world points (..., 3)."""
    value, gradient = np.zeros(points.shape[:-1]), np.zeros(points.shape)
    for centre, sigma, amplitude in BLOBS:
        d = points - np.array(centre)
        e = amplitude * np.exp(-np.sum(d**2, axis=-1) / (2 * sigma * sigma))
        value += e
        gradient += -d / sigma**2 * e[..., None]
    return value, gradient


def angle_between(a, b):
    """Degrees between vectors (..., 3), well conditioned near 0 (arccos of a float32 dot is not)."""
    a, b = a.astype(np.float64), b.astype(np.float64)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))


def shape_for(spacing):
    return tuple(round(e / s) for e, s in zip(EXTENT, spacing, strict=True))


def blob_frame(spacing, angles, method="fourier", zoom=2.5, size=SIZE):
    shape = shape_for(spacing)
    volume = phantoms.gaussian_blobs(shape, spacing, BLOBS)
    scene = Scene(volume=VolumeSpec(shape=shape, spacing=spacing), render=RenderSpec(
        mode="iso", iso_value=ISO, method=method))  # default sampling distance and warp
    camera = CameraSpec(azimuth=angles[0], elevation=angles[1], zoom=zoom, size=size)
    frame = pipeline.render_frame(prepare(scene, volume), scene, camera)
    hit = frame.rgba[..., 3] > 0
    points = view.pixel_origins(camera, size, spacing) + np.where(hit, frame.aovs["Z"], 0)[..., None] \
        * view.camera_frame(camera)[0]
    return frame, hit, points


@pytest.mark.parametrize("spacing, angles", CASES, ids=lambda v: "x".join(str(c) for c in v))
def test_blob_hits_and_normals_are_exact_on_every_pixel(spacing, angles):
    """Every pixel that hits, silhouettes included: the hit lies on the analytic surface within 1e-5 voxel
    on average and its normal within 0.001 degrees (measured: 1.7e-7 to 2.2e-7 voxel, 6.8e-5 to 7.6e-5
    degrees, p95 at most 2e-4 degrees: the kept grid's derivatives; finufft at 1e-7 gives 1.7e-5 degrees, the
    float32 samples' floor); A is 0 or 1."""
    frame, hit, points = blob_frame(spacing, angles)
    assert hit.sum() > 800
    value, gradient = field(points)
    normal = np.stack([frame.aovs[n] for n in ("N.X", "N.Y", "N.Z")], axis=-1)
    errors = angle_between(normal, -gradient)[hit]
    distance = (np.abs(value - ISO) / np.linalg.norm(gradient, axis=-1))[hit] / min(spacing)
    assert errors.mean() <= 0.001, errors.mean()
    assert distance.mean() <= 1e-5, distance.mean()
    assert set(np.unique(frame.rgba[..., 3])) <= {0.0, 1.0}
    assert np.all(np.isinf(frame.aovs["Z"][~hit])) and np.all(frame.aovs["N.X"][~hit] == 0)


@pytest.mark.parametrize("method", ["cubic", "catmull-rom", "linear", "d0c3-4ef", "bspline"])
def test_spatial_methods_hit_their_own_interpolant(method):
    """A spatial method's hit is a root of its own interpolant (its kernels at the hit: within 1e-6 of the
    iso value per unit slope) and its normal is that interpolant's gradient there: the accuracy chart then
    compares interpolants, not warps."""
    spacing = (1.0, 1.0, 1.0)
    frame, hit, points = blob_frame(spacing, (30, 20), method, zoom=1.0, size=(60, 52))
    assert hit.sum() > 100
    shape = shape_for(spacing)
    volume = phantoms.gaussian_blobs(shape, spacing, BLOBS)
    scene = Scene(volume=VolumeSpec(shape=shape, spacing=spacing), render=RenderSpec(mode="iso", iso_value=ISO,
                                                                                      method=method))
    prepared = prepare(scene, volume)
    evaluator = iso_mode._evaluator(prepared, scene)
    index = view.world_to_index(points[hit], shape, spacing)[:, ::-1] + np.array(prepared.spectrum.offset)
    value, *gradient = evaluator.evaluate(index, [None, 2, 1, 0])
    gradient = np.stack(gradient, axis=-1)
    assert np.median(np.abs(value - ISO) / np.linalg.norm(gradient, axis=-1)) < 1e-6
    normal = np.stack([frame.aovs[n] for n in ("N.X", "N.Y", "N.Z")], axis=-1)[hit]
    assert np.median(angle_between(normal, -gradient)) < 1e-3


def thin_shell(shape, radius, width):
    """A band-limited shell about 1 voxel thick at iso 0.7: exp(-(r - R)^2 / 2 w^2)."""
    z, y, x = np.meshgrid(*[np.arange(n) - (n - 1) / 2 for n in shape], indexing="ij")
    return np.exp(-(np.sqrt(x * x + y * y + z * z) - radius) ** 2 / (2 * width * width))


MISS_CASES = [
    ("shell", {"azimuth": 30, "elevation": 20}), ("shell", {"azimuth": 0, "elevation": 89.5}),
    ("shell", {"azimuth": 45, "elevation": 0.3}), ("small blobs", {"azimuth": 60, "elevation": 35}),
    ("small blobs", {"azimuth": 0.2, "elevation": 0.1}), ("grazing", {"azimuth": 10, "elevation": 2}),
]


def miss_volume(kind):
    if kind == "shell":
        return thin_shell((24, 24, 24), 7.0, 0.6), 0.7
    if kind == "small blobs":
        blobs = [((-4.0, 2.0, 1.0), 1.0, 1.0), ((3.0, -3.0, -2.0), 1.0, 1.0), ((1.0, 5.0, 4.0), 1.1, 1.0)]
        return phantoms.gaussian_blobs((24, 24, 24), (1.0, 1.0, 1.0), blobs), 0.5
    # a flat slab seen almost edge-on: rays graze its faces
    z = np.arange(24) - 11.5
    return np.broadcast_to(np.exp(-z**2 / (2 * 1.2**2))[:, None, None], (24, 24, 24)).copy(), 0.6


@pytest.mark.parametrize("kind, angles", MISS_CASES, ids=lambda v: v if isinstance(v, str) else
                         "-".join(f"{k}{v[k]}" for k in v))
def test_no_crossing_missed_that_a_dense_march_finds(kind, angles):
    """Each pixel's ray marched densely (k steps of 0.02, ~12 per slice interval) on the same interpolant:
    every first crossing it finds, the render finds too, at the same place (count of misses 0), and the
    render finds none it lacks."""
    volume, iso = miss_volume(kind)
    scene = Scene(volume=VolumeSpec(shape=(24, 24, 24)), render=RenderSpec(mode="iso", iso_value=iso))
    prepared = prepare(scene, volume)
    camera = CameraSpec(zoom=1.5, size=(48, 48), **angles)
    frame = pipeline.render_frame(prepared, scene, camera)
    plan = pipeline.plan_view(prepared, scene, camera)
    evaluator = iso_mode._evaluator(prepared, scene)
    fact = plan.fact
    step = np.asarray(fact.direction) / fact.direction[fact.k]
    sign = fact.front_to_back
    k_in, k_out = view.kept_span(plan.origins, step, fact.k, view.box_region((24, 24, 24)))
    k_in, k_out = (k_in, k_out) if sign > 0 else (-k_out, -k_in)
    rays = refine.Rays(plan.origins.reshape(-1, 3), step, fact.k, prepared.spectrum.offset, sign)
    inside = np.flatnonzero((k_in < k_out).ravel())
    found, a, *_ = refine.first_crossings(evaluator, rays.subset(inside), iso, k_in.ravel()[inside],
                                          k_out.ravel()[inside], 0.02)
    reference = np.zeros(k_in.size, dtype=bool)
    reference[inside[found]] = True
    rendered = frame.rgba[..., 3].ravel() > 0
    missed = reference & ~rendered
    assert missed.sum() == 0 and reference.sum() > 20
    assert not (rendered & ~reference).any()
    # the same crossing, not a later one: the dense march's interval holds the hit
    depth = frame.aovs["Z"].ravel()[inside[found]]
    k_hit = sign * (plan.origins.reshape(-1, 3)[inside[found], fact.k] + depth * fact.direction[fact.k])
    assert np.all(np.abs(k_hit - a[found] - 0.01) <= 0.011 + 1e-6)


def test_iso_slice_pass_takes_no_gradients_except_standard():
    """The bracket needs the value stream only; classic shear-warp keeps its gradient streams."""
    mode = modes.get("iso")
    assert not mode.needs_gradients(Scene(render=RenderSpec(mode="iso", iso_value=0.5)))
    assert not mode.needs_gradients(Scene(render=RenderSpec(mode="iso", iso_value=0.5, method="cubic")))
    assert mode.needs_gradients(Scene(render=RenderSpec(mode="iso", iso_value=0.5, method="standard")))


def test_a_missing_finufft_is_a_clear_error(monkeypatch):
    """A broken install without finufft gets an FdrenderError naming the package, not an ImportError."""
    from fdrender.backend import nufft

    monkeypatch.setitem(sys.modules, "finufft", None)
    with pytest.raises(FdrenderError, match="needs the finufft package"):
        nufft.Series((4, 4, 3), "float32").evaluate(np.zeros((1, 3)), [np.zeros((4, 4, 3))])


def bracket_windows(count, slices, seed, noise=0.3, coherent=False):
    """Pixels (rows, cols, kept spans: a crop on some rays) and slices (values, top, left, k) for the bracket's
    kernel: windows of different shapes and places, pixels beside them; values of a smooth field, whose level
    0.1 some rays cross and others stay away from for stretches of slices, plus noise. Coherent: the windows
    move as a shear moves them (mostly), the spans are cut where a plane would cut them (some cells, not all)."""
    rng = np.random.default_rng(seed)
    rows, cols = rng.uniform(-2, 14, count), rng.uniform(-2, 17, count)
    if coherent:
        span_in = np.where(rows > 9, 2 + 0.05 * cols, -np.inf)
        span_out = np.where(cols > 12, 12 + 0.1 * rows, np.inf)
    else:
        span_in = np.where(rng.uniform(size=count) < 0.3, rng.uniform(0, 3, count), -np.inf)
        span_out = np.where(rng.uniform(size=count) < 0.3, rng.uniform(3, 6, count), np.inf)
    windows = []
    for t in range(slices):
        if coherent:
            h, w = (14, 17) if t % 7 else (11, 15)
            top, left = t // 9 % 3, t // 6 % 3
        else:
            h, w = rng.integers(8, 14), rng.integers(10, 16)
            top, left = int(rng.integers(0, 3)), int(rng.integers(0, 3))
        if coherent:  # a field fixed in the intermediate image, the windows moving over it
            x = 0.25 * np.arange(left, left + w)[None, :] + 0.15 * np.arange(top, top + h)[:, None] + 0.2 * t
        else:
            x = np.linspace(0, 3, w)[None, :] + np.linspace(0, 2, h)[:, None] + 0.5 * t
        values = (np.sin(x) + noise * rng.standard_normal((h, w))).astype(np.float32)
        windows.append((values, top, left, 0.6 * t))
    return rows, cols, (span_in, span_out), windows


def bracketed(rows, cols, span, batches, monkeypatch=None, plain=False):
    """The bracket's state after the batches of slices (lists of bracket_windows' slices), one kernel call each,
    every pixel's cell settled as one where it can (iso._cells) or each pixel on its own (plain); and how many
    cells were quiet (settled as one) after any call."""
    if plain:
        monkeypatch.setattr(iso_mode, "_cells", iso_mode._single_cells)
    b = iso_mode._new_state(0.6, (1, rows.size), rows, cols, span, 1e-6)
    if plain:
        monkeypatch.undo()
    quiet = 0
    for batch in batches:
        b.pending.extend((values.ravel(), top, left, values.shape, k) for values, top, left, k in batch)
        iso_mode._flush(b, 0.1)
        quiet = max(quiet, int(np.sum(np.abs(b.cells[5]) == 1)))
    return {name: b.by_pixel(getattr(b, name)) for name in ("runs", "run_count", "sure", "side", "bend")}, quiet


def test_the_bracket_stops_once_every_ray_in_reach_surely_crossed(monkeypatch):
    """Iso.finished on the bracket (kernels.open_ray, searching from the pixel it found open last): a field that
    every ray crosses at the box's face ends the slice pass early, with the frame of a pass that never stops; and
    open_ray finds what numpy's whole mask finds, wherever it starts."""
    from fdrender.renderer import kernels

    z, y, x = np.meshgrid(*(np.linspace(-1, 1, n) for n in (24, 20, 22)), indexing="ij")
    volume = np.maximum(np.maximum(abs(z), abs(y)), abs(x)).astype(np.float32)  # 1 on the faces, 0 inside
    scene = Scene(render=RenderSpec(mode="iso", iso_value=0.8))
    camera = CameraSpec(azimuth=20.0, elevation=30.0, zoom=2.5, size=(24, 20))
    prepared = prepare(scene, volume)
    calls = []
    real = modes.finished

    def counted(acc, region):
        done = real(acc, region)
        calls.append(done)
        return done

    monkeypatch.setattr(modes, "finished", counted)
    stopped = pipeline.render_frame(prepared, scene, camera)
    assert calls[-1] and not calls[0]  # stopped early, not at the start
    monkeypatch.setattr(modes, "finished", lambda acc, region: False)
    whole = pipeline.render_frame(prepared, scene, camera)
    np.testing.assert_array_equal(stopped.rgba, whole.rgba)
    np.testing.assert_array_equal(stopped.aovs["Z"], whole.aovs["Z"])
    assert (stopped.rgba[..., 3] > 0).mean() > 0.9

    rng = np.random.default_rng(4)
    count = 500
    sure = np.where(rng.random(count) < 0.97, 1.0, np.nan)
    rows, cols = rng.uniform(-3, 30, count), rng.uniform(-3, 30, count)
    rows[::50] = np.nan
    for start in (0, 7, count - 1):
        for box in ((-1.0, 12.0, -1.0, 40.0), (5.0, 6.0, 5.0, 6.0), (-10.0, 40.0, -10.0, 40.0)):
            found = kernels.open_ray(sure, rows, cols, *box, start)
            open_rays = ~np.isfinite(sure) & (rows > box[0]) & (rows < box[1]) & (cols > box[2]) & (cols < box[3])
            assert (found >= 0) == open_rays.any()
            if found >= 0:
                assert open_rays[found]


def test_a_batch_of_slices_brackets_as_slices_one_at_a_time():
    """kernels.iso_bracket over a batch of slices (each cell taking them in turn) leaves every pixel's bracket as
    the same slices handed over one call each: runs, sure crossings, sides, bends, to the bit. Windows of different
    shapes and places, pixels beside them, kept spans cut by a crop on some rays."""
    rows, cols, span, windows = bracket_windows(600, 9, 7)
    batched, _ = bracketed(rows, cols, span, [windows[:8], windows[8:]])
    single, _ = bracketed(rows, cols, span, [[window] for window in windows])
    for name in batched:
        np.testing.assert_array_equal(batched[name], single[name], err_msg=name)
    assert np.isfinite(batched["sure"]).sum() > 10 and (batched["run_count"] > 1).sum() > 10


@pytest.mark.parametrize("noise", [0.1, 0.02])
def test_the_bracket_settling_whole_cells_is_the_plain_bracket(monkeypatch, noise):
    """kernels.iso_bracket settles a cell of four intermediate rays at once where its corners prove that no pixel
    of it can cross on a slice (most of S3's pixel-slices), and recomputes its pixels' estimates when that ends.
    Its runs, sure crossings, sides and bends are, to the bit, those of every pixel taking every slice on its own
    (iso._single_cells): ~25 pixels to a cell, spans cut on some rays, pixels beside the windows, in batches
    of 8, of one slice, and of uneven sizes (each call sees the two slices before it); noisy and smooth
    values (where more cells are quiet)."""
    rows, cols, span, windows = bracket_windows(6000, 40, 11, noise, coherent=True)
    plain, _ = bracketed(rows, cols, span, [windows[s:s + 8] for s in range(0, 40, 8)], monkeypatch, plain=True)
    for batches in ([windows[s:s + 8] for s in range(0, 40, 8)], [[window] for window in windows],
                    [windows[:3], windows[3:4], windows[4:13], windows[13:15], windows[15:]]):
        by_cell, quiet = bracketed(rows, cols, span, batches)
        for name in plain:
            np.testing.assert_array_equal(by_cell[name], plain[name], err_msg=name)
        assert quiet > 10  # the cells were settled as one on some slices
    assert np.isfinite(plain["sure"]).sum() > 100 and (plain["run_count"] > 1).sum() > 100


@pytest.mark.parametrize("projection, cut", [("orthographic", False), ("orthographic", True), ("perspective", True)])
def test_frames_bracket_alike_by_cell_and_pixel_by_pixel(monkeypatch, projection, cut):
    """A whole frame's bracket (Iso.finish: sure crossings, bends, runs) is, to the bit, the same whether
    kernels.iso_bracket settles whole cells where it can or takes every pixel on its own (iso._single_cells), and
    so is the frame: Marschner-Lobb 41^3 at iso 0.5 (rays that hover near it), ~6 pixels to a cell, uncut, and cut
    by a crop box and a clip plane, orthographic and perspective. The cells walked in parts on threads (the
    default) and in one walk give the same bits too."""
    from fdrender.scene import ClipPlane  # noqa: PLC0415

    volume = phantoms.marschner_lobb((41, 41, 41)).astype(np.float32)
    render = RenderSpec(mode="iso", iso_value=0.5, sampling_distance=0.25,
                        clip=(ClipPlane((3.0, 0.0, 0.0), (1.0, 0.4, 0.2)),) if cut else ())
    crop = ((-15.0, -18.0, -14.0), (16.0, 12.0, 19.0)) if cut else None
    scene = Scene(volume=VolumeSpec(shape=(41, 41, 41), crop=crop), render=render)
    camera = CameraSpec(azimuth=35, elevation=25, zoom=5.0, size=(120, 100), projection=projection,
                        distance=90.0 if projection == "perspective" else None)
    prepared = prepare(scene, volume)
    brackets = []
    finish = iso_mode.Iso.finish

    def kept(self, acc):
        channels = finish(self, acc)
        brackets.append(channels.copy())
        return channels

    quiet = []
    flush = iso_mode._flush

    def counted(b, iso_value):
        flush(b, iso_value)
        quiet.append(int(np.sum(np.abs(b.cells[5]) == 1)))

    monkeypatch.setattr(iso_mode.Iso, "finish", kept)
    monkeypatch.setattr(iso_mode, "_flush", counted)
    by_cell = pipeline.render_frame(prepared, scene, camera)
    assert max(quiet) > 500  # cells settled as one
    monkeypatch.setattr(iso_mode, "_parts", lambda offsets: [0, len(offsets) - 1])  # the cells in one walk
    one_walk = pipeline.render_frame(prepared, scene, camera)
    monkeypatch.setattr(iso_mode, "_cells", iso_mode._single_cells)
    plain = pipeline.render_frame(prepared, scene, camera)
    for other in brackets[1:]:
        np.testing.assert_array_equal(brackets[0], other)
    for frame in (one_walk, plain):
        np.testing.assert_array_equal(by_cell.rgba, frame.rgba)
        np.testing.assert_array_equal(by_cell.aovs["Z"], frame.aovs["Z"])
    assert (by_cell.rgba[..., 3] > 0).mean() > 0.4


@pytest.mark.parametrize("shape", [(40, 40, 40), (33, 48, 26), (64, 50, 71)])
def test_the_kept_grid_is_the_series_finufft_evaluates(shape):
    """refine.KeptGrid (the deconvolved fine grid kept, the kernel's sums per point) and finufft's transform are
    one series: values, the three axis derivatives and a directional one at points in and beyond the period
    (odd and even padded sizes: the Nyquist bins split as the slice pass splits them). Against finufft at 1e-12:
    float32's width within 1e-8 of the series' l1 norm (values) and 5e-7 of each derivative's, float64's within
    the reference's own 1e-12; and the values within the grid's own error bound (KeptGrid.error)."""
    rng = np.random.default_rng(3)
    volume = rng.standard_normal(shape).astype(np.float32)
    spec = prepare(Scene(render=RenderSpec(mode="iso", iso_value=0.0)), volume).spectrum
    reference = refine.FourierSeries(spec, "float64")
    reference._kept = False  # finufft's transform
    points = rng.uniform(-5, 80, (3000, 3))
    sets = [None, 0, 1, 2, (0.3, -0.5, 0.8)]
    expected = reference.evaluate(points, sets)
    scales = [reference.sup()] + [float(np.sum(np.abs(reference._set(which)))) for which in sets[1:]]
    for precision, value_bound, slope_bound in (("float32", 1e-8, 5e-7), ("float64", 1e-12, 1e-12)):
        kept = refine.FourierSeries(spec, precision)
        got = kept.evaluate(points, sets)
        assert isinstance(kept._kept, refine.KeptGrid)
        # its own error bound (the refinement's margins count it) holds, less the reference's 1e-12
        assert np.max(np.abs(got[0] - expected[0])) <= kept._kept.error + 1e-12 * scales[0]
        assert kept.eps == kept._kept.error / kept.sup() < {"float32": 1e-6, "float64": 1e-11}[precision]
        for which, g, e, scale in zip(sets, got, expected, scales, strict=True):
            bound = value_bound if which is None else slope_bound
            assert np.max(np.abs(g - e)) <= bound * scale, (precision, which, np.max(np.abs(g - e)) / scale)


def test_the_kept_grid_splits_its_points_without_changing_a_bit():
    """Each point's sums are its own: one thread or two, the same bits; a NaN point gives NaN and leaves the
    others as they were."""
    from fdrender.backend import nufft

    rng = np.random.default_rng(5)
    spec = prepare(Scene(render=RenderSpec(mode="iso", iso_value=0.0)),
                   rng.standard_normal((30, 36, 28)).astype(np.float32)).spectrum
    kept = refine.KeptGrid(refine.FourierSeries(spec, "float32"))
    points = rng.uniform(0, 30, (10000, 3))
    try:
        nufft.pin_threads(1)
        one = kept.evaluate(points, [None, 0, 1, 2])
        nufft.pin_threads(2)
        two = kept.evaluate(points, [None, 0, 1, 2])
    finally:
        nufft.pin_threads(None)
    for a, b in zip(one, two, strict=True):
        np.testing.assert_array_equal(a, b)
    points[7] = np.nan
    value, slope = kept.evaluate(points, [None, 1])
    assert np.isnan(value[7]) and np.isnan(slope[7])
    np.testing.assert_array_equal(np.delete(value, 7), np.delete(one[0], 7))


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_the_vectors_sum_as_the_loops_over_the_taps(precision):
    """kernels._series_sums (the kept grid's sums on 4-lane vectors, widths 8 and 14) makes each lane's operations
    in the loops' order: value and gradient bit for bit those of _series_point_any's scalar loops, at points in,
    on the edge of and beyond the period (its wrapped indices), with the gradient and without."""
    from fdrender.renderer import kernels

    rng = np.random.default_rng(11)
    spec = prepare(Scene(render=RenderSpec(mode="iso", iso_value=0.0)),
                   rng.standard_normal((21, 30, 17)).astype(np.float32)).spectrum
    kept = refine.KeptGrid(refine.FourierSeries(spec, precision))
    w = kept.w
    assert w == {"float32": 8, "float64": 14}[precision]
    points = np.concatenate([rng.uniform(-70, 90, (1500, 3)), np.array([[0.0, 0.0, 0.0], [41.0, 59.5, 33.999]])])
    points = np.ascontiguousarray(points * kept.scale)
    period = kept.shape[2]
    for with_gradient in (False, True):
        value, gradient = np.empty(len(points)), np.empty((3, len(points)))
        kernels.series_at_points(kept.grid, period, points, w, kept.taps, kept.scale, value, gradient, with_gradient)
        loop_value, loop_gradient = np.empty(1), np.empty((3, 1))
        scratch = tuple(np.empty(w) for _ in range(8)) + (np.empty(w, dtype=np.int64), np.empty(w, dtype=np.int64))
        for p, (x0, x1, x2) in enumerate(points):
            kernels._series_point_any(kept.grid, period, x0, x1, x2, w, kept.taps, kept.scale, scratch, loop_value,
                                      loop_gradient, 0, with_gradient)
            assert value[p] == loop_value[0], (p, value[p], loop_value[0])
            if with_gradient:
                np.testing.assert_array_equal(gradient[:, p], loop_gradient[:, 0])


def test_a_series_whose_grid_would_not_fit_evaluates_with_finufft(monkeypatch):
    """Where the kept grid would pass refine.KEPT_GRID_BYTES the series is evaluated by finufft's transform (and
    the grid is never made), to the same values within finufft's tolerance."""
    rng = np.random.default_rng(9)
    spec = prepare(Scene(render=RenderSpec(mode="iso", iso_value=0.0)),
                   rng.standard_normal((20, 22, 18)).astype(np.float32)).spectrum
    points = rng.uniform(0, 20, (500, 3))
    kept = refine.FourierSeries(spec, "float32")
    expected = kept.evaluate(points, [None, 2])
    n0, n1, n2 = refine.KeptGrid.grid_shape(spec.padded_shape)
    monkeypatch.setattr(refine, "KEPT_GRID_BYTES", 8 * n0 * n1 * (n2 + 8) - 1)
    large = refine.FourierSeries(spec, "float32")
    made = []
    monkeypatch.setattr(refine.KeptGrid, "__init__", lambda *args: made.append(args))
    got = large.evaluate(points, [None, 2])
    assert large._kept is False and not made and large._series is not None
    for g, e, which in zip(got, expected, [None, 2], strict=True):
        assert np.max(np.abs(g - e)) <= 2e-7 * np.sum(np.abs(kept._set(which)))


class _Passes:
    """A Fourier series seen only through evaluate: refine.iso_channels then takes its passes over all rays
    (first_crossings, newton), not the per-ray kernel."""

    def __init__(self, series):
        self.series = series

    def evaluate(self, points, sets):
        return self.series.evaluate(points, sets)


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_each_ray_solved_alone_agrees_with_the_passes_over_all_rays(monkeypatch, precision):
    """kernels.iso_rays (each ray's march, cuts and Newton steps in order along it, on the kept grid) and
    refine's numpy passes over all rays (first_crossings, _resolve, newton) follow the same rules on the same
    interpolant: the same pixels hit, at the same k within 1e-8, normals within 0.003 degrees (their last
    Newton steps differ: both stop once a step moves the hit by at most 1e-5). A crop box gives rays with
    several runs and rays with none. Both precisions (the kernel's widths 8 and 14). Splitting the rays into other
    kernel calls changes no bit."""
    spacing = (1.0, 0.8, 1.3)
    shape = shape_for(spacing)
    volume = phantoms.gaussian_blobs(shape, spacing, BLOBS)
    scene = Scene(volume=VolumeSpec(shape=shape, spacing=spacing, crop=((-20.0, -15.0, -14.0), (12.0, 18.0, 6.0))),
                  render=RenderSpec(mode="iso", iso_value=ISO, precision=precision))
    prepared = prepare(scene, volume)
    captured = []
    original = refine.iso_channels
    monkeypatch.setattr(refine, "iso_channels", lambda *args: captured.append(args) or original(*args))
    pipeline.render_frame(prepared, scene, CameraSpec(azimuth=135, elevation=-35, zoom=2.5, size=(90, 80)))
    evaluator, rays, iso, k_lo, k_hi, h, bend, rounding, spacing_xyz = captured[0]
    per_ray = original(evaluator, rays, iso, k_lo, k_hi, h, bend, rounding, spacing_xyz)
    passes = original(_Passes(evaluator), rays, iso, k_lo, k_hi, h, bend, rounding, spacing_xyz)
    hit = per_ray[0] > 0
    assert 1000 < hit.sum() < hit.size and np.array_equal(hit, passes[0] > 0)
    assert (np.isfinite(k_lo).sum(axis=1) > 1).any() and not np.isfinite(k_lo).any(axis=1).all()
    np.testing.assert_allclose(per_ray[1, hit], passes[1, hit], rtol=0, atol=1e-8)
    assert angle_between(per_ray[2:, hit].T, passes[2:, hit].T).max() < 0.003
    monkeypatch.setattr(refine, "_RAYS_PER_CALL", 97)
    np.testing.assert_array_equal(original(evaluator, rays, iso, k_lo, k_hi, h, bend, rounding, spacing_xyz),
                                  per_ray)
