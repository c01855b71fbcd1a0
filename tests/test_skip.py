"""Skipping what is provably invisible (fdrender.renderer.skip; docs/speed.md): the per-brick bounds hold for the
band-limited interpolant evaluated densely, and frames that skip rows are the frames that compute them."""

from dataclasses import replace

import numpy as np
import pytest

from fdrender.backend import determinism, fft
from fdrender.io import phantoms
from fdrender.renderer import fourier, pipeline, skip, spectrum, view
from fdrender.run.prepare import prepare
from fdrender.scene import CameraSpec, RenderSpec, Scene, TFPoint, TransferFunction, VolumeSpec


def dense_interpolant(spec, factor: int, shift: np.ndarray) -> np.ndarray:
    """The interpolant of the spectrum at (m + shift_a) / factor along each axis a, m = 0 .. factor n_a - 1: every
    axis zero-padded (an even length's Nyquist bin split in two) and phase-shifted, in float64."""
    shape = spec.padded_shape
    values = np.fft.fftn(np.fft.irfftn(np.asarray(spec.data, dtype=np.complex128), s=shape, axes=(0, 1, 2)))
    for axis, n in enumerate(shape):
        big = factor * n
        moved = np.moveaxis(values, axis, 0)
        padded = np.zeros((big,) + moved.shape[1:], dtype=complex)
        frequencies = np.fft.fftfreq(n, 1 / n).astype(int)
        for bin_, f in enumerate(frequencies):
            weight = 0.5 if n % 2 == 0 and bin_ == n // 2 else 1.0
            padded[f % big] += weight * moved[bin_]
            if weight == 0.5:
                padded[(-f) % big] += weight * moved[bin_]
        ramp = np.exp(2j * np.pi * np.fft.fftfreq(big, 1 / big) * shift[axis] / big)
        values = np.moveaxis(padded * ramp[(slice(None),) + (None,) * (moved.ndim - 1)], 0, axis)
    return np.fft.ifftn(values).real * factor**3


def assert_bounds_hold(volume, shifts=3, factor=3, seed=0, pad_value=0.0):
    """The bounds of the volume's float32 spectrum against its interpolant at factor x the samples, shifted."""
    spec = spectrum.compute_spectrum(np.asarray(volume, dtype=np.float32), "zero", pad_value=pad_value)
    bounds = skip.interpolant_bounds(spec)
    rng = np.random.default_rng(seed)
    for shift in rng.random((shifts, 3)):
        values = dense_interpolant(spec, factor, shift)
        # each point's brick, from its position in voxels of the padded grid
        index = np.meshgrid(*[((np.arange(factor * n) + shift[a]) / factor // bounds.brick[a]).astype(int)
                              for a, n in enumerate(spec.padded_shape)], indexing="ij")
        lo, hi = bounds.lo[tuple(index)], bounds.hi[tuple(index)]
        assert (values >= lo).all() and (values <= hi).all(), (float((lo - values).max()), float((values - hi).max()))
    return bounds, spec


@pytest.mark.parametrize(("shape", "padded"), [((30, 24, 23), (35, 28, 27)), ((24, 29, 26), (28, 35, 30))])
def test_the_spectrum_inverted_a_few_planes_at_a_time_is_the_interpolant(shape, padded):
    """spectrum.inverse_planes, which the bounds and the data's steepest gradient read so as to hold one array the
    spectrum's size: runs of 4 planes of the grid's samples, of the fine grid's (y and x twice as fine) and of its
    odd planes (half a voxel beyond each) are the interpolant there (odd and even padded lengths), to float32's
    rounding."""
    volume = np.random.default_rng(5).standard_normal(shape).astype(np.float32)
    spec = spectrum.compute_spectrum(volume, "zero")
    assert spec.padded_shape == padded  # odd and even lengths along each axis, the split one (z) first
    fine = dense_interpolant(spec, 2, np.zeros(3))
    grid = np.fft.irfftn(np.asarray(spec.data, dtype=np.complex128), s=spec.padded_shape, axes=(0, 1, 2))
    expected = {(False, False): grid, (False, True): fine[0::2], (True, True): fine[1::2]}
    for (odd, fine_grid), values in expected.items():
        runs = list(spectrum.inverse_planes(spec, 4, odd=odd, fine=fine_grid))
        assert [start for start, _ in runs] == list(range(0, spec.padded_shape[0], 4))
        got = np.concatenate([run for _, run in runs])
        np.testing.assert_allclose(got, values, rtol=0, atol=2e-6 * np.abs(values).max())


def test_the_fine_kernel_reproduces_the_interpolant():
    """The rule's foundation: on the grid twice as fine, sum_m y_m K(t - m) is the interpolant itself at any t
    (odd and even n), and its sum of |K| (L) and tails are what the bound uses (with the 5 % margin): L about 1.68,
    the mass beyond 8 and 16 fine samples about 7.6e-3 and 9.2e-4."""
    rng = np.random.default_rng(1)
    for n in (15, 16):
        signal = rng.standard_normal(n)
        fine = fourier.fourier_shift_zoom_1d(signal, 2 * n, 0.0)
        t = rng.random(5) * 2 * n
        exact = [fourier.fourier_shift_zoom_1d(signal, n, u / 2)[0] for u in t]  # the interpolant at u / 2 samples
        whole, phase = np.floor(t).astype(int), t - np.floor(t)
        kernel = skip.fine_kernel(n, phase)  # K(phase - m)
        approx = [np.dot(np.roll(fine, -w), kernel[s]) for s, w in enumerate(whole)]
        np.testing.assert_allclose(approx, exact, atol=1e-12)
    total, near = skip.kernel_constants(135, 8)
    assert 1.6 < total < 1.75 and 5e-3 < near < 1e-2 and skip.kernel_constants(135, 16)[1] < 1e-3


@pytest.mark.parametrize("kind", ["step", "noise", "spikes", "ct"])
def test_the_bounds_hold_where_the_interpolant_overshoots(kind):
    """The largest and least of the interpolant evaluated densely (3x the samples, three random sub-sample shifts)
    never leave their brick's bound: a box step (Gibbs ringing beyond the samples), white noise (the most
    overshoot per range), two spikes, and a CT-like slab (air at -1000 around a 2000 HU shell)."""
    rng = np.random.default_rng(2)
    if kind == "step":
        volume = np.zeros((30, 30, 30))
        volume[8:20, 5:25, 10:14] = 1
    elif kind == "noise":
        volume = rng.standard_normal((24, 24, 24))
    elif kind == "spikes":
        volume = np.zeros((36, 36, 36))
        volume[18, 18, 18], volume[5, 5, 5] = 1, -1
    else:  # blurred by a scanner's point-spread function (sigma 1 voxel), as real CT is
        from scipy.ndimage import gaussian_filter  # noqa: PLC0415

        volume = np.full((40, 40, 40), -1000.0)
        volume[12:28, 8:32, 8:32] = 40 + 10 * rng.standard_normal((16, 24, 24))
        volume[12:28, 8:32, 8:10] = 2000
        volume = gaussian_filter(volume, 1.0, mode="nearest")
    bounds, _ = assert_bounds_hold(volume, shifts=2, pad_value=-1000.0 if kind == "ct" else 0.0)
    if kind == "ct":  # and they are of use: a share of the bricks is provably below the ct-bone preset's 150 HU
        assert (bounds.hi < 150).mean() > 0.2


@pytest.mark.parametrize("largest", [0, fft.POCKETFFT_LARGEST], ids=["fftw", "pocketfft"])
@pytest.mark.parametrize("n, m", [((135, 140), (270, 288)), ((40, 41), (81, 80)), ((64, 63), (41, 30))])
def test_the_pruned_transform_is_the_zoom_at_the_rows_asked_for(n, m, largest, monkeypatch):
    """fourier_zoom_shift_rows is fourier_zoom_shift (magnifying and minifying) to float32 rounding at the rows asked
    for and `fill` elsewhere, and a row's bits do not depend on which rows are computed with it, nor on the FFT
    thread count: with FFTW's plans (the sides beyond fft.POCKETFFT_LARGEST; here every size) and pocketfft."""
    monkeypatch.setattr(fft, "POCKETFFT_LARGEST", largest)
    rng = np.random.default_rng(3)
    slices = 11
    spectra = (rng.standard_normal((slices, n[0], n[1] // 2 + 1))
               + 1j * rng.standard_normal((slices, n[0], n[1] // 2 + 1))).astype(np.complex64)
    shifts = rng.random((slices, 2))
    whole = fourier.fourier_zoom_shift(spectra, n, m, shifts)
    every = fourier.fourier_zoom_shift_rows(spectra, n, m, shifts, [np.arange(m[0])] * slices, 0.0)
    np.testing.assert_allclose(every, whole, rtol=0, atol=1e-6 * np.abs(whole).max())
    some = [np.sort(rng.choice(m[0], size=rng.integers(1, m[0]), replace=False)) for _ in range(slices)]
    with fft.thread_limit(1):
        pruned = fourier.fourier_zoom_shift_rows(spectra, n, m, shifts, some, -7.0)
    for s, rows in enumerate(some):
        np.testing.assert_array_equal(pruned[s, rows], every[s, rows])
        assert (np.delete(pruned[s], rows, axis=0) == -7).all()


def blob_scene(opacity: float, shading: bool, walls: bool = False, gradients: str = "spectral"):
    """Two blobs; walls: between two slabs across half the (periodic) volume (z < 20; x 4..11 and 28..35), which rays
    looking along x cannot cross without turning opaque when the opacity is high, while the other half's stay open.
    Shaded, the gradients of the derivative streams, which pruning leaves out with the rows (differences of the
    zoomed values read the rows around each sample, and frames that take them do not prune)."""
    shape = (40, 44, 36)
    volume = phantoms.gaussian_blobs(shape, (1, 1, 1), [((-6, 0, 0), 3.0, 1.0), ((8, -4, 5), 2.0, 0.6)])
    if walls:
        volume[:20, :, 4:12] = volume[:20, :, 28:36] = 0.8
    # the point rule, which skipping serves ("auto" may pre-integrate these)
    tf = TransferFunction(points=(TFPoint(0.25, (0.2, 0.4, 1.0), 0.0), TFPoint(0.6, (1.0, 0.6, 0.2), opacity),
                                  TFPoint(1.0, (1.0, 1.0, 1.0), opacity)), integration="point")
    scene = Scene(volume=VolumeSpec(shape=shape, boundary="periodic" if walls else "zero"),
                  render=RenderSpec(sampling_distance=0.5, shading=shading, gradients=gradients),
                  transfer_function=tf)
    return scene, volume


def render(prepared, scene, camera, mode, monkeypatch, final_rays_allowed=False):
    """The frame and skip.COUNTS with skip.MODE `mode`, pruning wherever it applies (not only where it pays); on
    the warp path unless final_rays_allowed (sharp transfer functions composite on the final rays otherwise, which
    never prune)."""
    from fdrender.renderer import final_rays  # noqa: PLC0415

    if not final_rays_allowed:
        monkeypatch.setattr(final_rays, "SHARP", np.inf)
    monkeypatch.setattr(skip, "MODE", mode)
    monkeypatch.setattr(skip, "PAYS_BELOW", 1.01)
    skip.COUNTS.update(dict.fromkeys(skip.COUNTS, 0))
    return pipeline.render_frame(prepared, scene, camera).rgba, dict(skip.COUNTS)


@pytest.mark.parametrize("shading", [False, True])
def test_skipping_invisible_rows_changes_no_bit(shading, monkeypatch):
    """Where no ray turns opaque, a frame that skips the rows its bounds prove invisible is bit for bit the frame that
    computes every row of each window (the same pruned transforms), and skips some; against the whole slices'
    2D transforms (skipping off) it differs by float32 rounding in the FFT (max 1e-6 measured 2.4e-7)."""
    scene, volume = blob_scene(0.02, shading)
    camera = CameraSpec(azimuth=30, elevation=20, zoom=2)
    prepared = prepare(scene, volume)
    pruned, counts = render(prepared, scene, camera, "prune", monkeypatch)
    every, every_counts = render(prepared, scene, camera, "rows", monkeypatch)
    whole, _ = render(prepared, scene, camera, "off", monkeypatch)
    assert counts["invisible"] > 0.2 * counts["window"] and counts["opaque"] == 0
    assert every_counts["computed"] == every_counts["window"] < every_counts["zoomed"]
    np.testing.assert_array_equal(pruned, every)
    np.testing.assert_allclose(pruned, whole, rtol=0, atol=1e-6)
    assert pruned[..., 3].max() > 0.1


@pytest.mark.parametrize("gradients", ["differences", "slice"])
def test_frames_with_difference_gradients_do_not_prune(gradients, monkeypatch):
    """Gradients by differences of the zoomed values read the rows (and slices) beside each sample: such a frame
    computes every row of its windows' slices, and is the frame without skipping, bit for bit."""
    scene, volume = blob_scene(0.02, True, gradients=gradients)
    camera = CameraSpec(azimuth=30, elevation=20, zoom=2)
    prepared = prepare(scene, volume)
    pruned, counts = render(prepared, scene, camera, "prune", monkeypatch)
    whole, _ = render(prepared, scene, camera, "off", monkeypatch)
    assert counts["invisible"] == counts["computed"] == 0
    np.testing.assert_array_equal(pruned, whole)


def test_frames_on_the_final_rays_do_not_prune(monkeypatch):
    """Under a sharp peak the slices are interpolated at each final pixel's ray (renderer/final_rays.py), whose
    stencils reach rows beside those the windows' rays need: such a frame computes every row, bit for bit the
    frame without skipping."""
    from fdrender.renderer import final_rays  # noqa: PLC0415

    scene, volume = blob_scene(0.02, False)
    tf = TransferFunction(points=(TFPoint(0.48, (1.0, 0.6, 0.2), 0.0), TFPoint(0.5, (1.0, 0.6, 0.2), 0.5),
                                  TFPoint(0.52, (1.0, 0.6, 0.2), 0.0)), integration="point")
    scene = replace(scene, transfer_function=tf)
    camera = CameraSpec(azimuth=30, elevation=20, zoom=2)
    prepared = prepare(scene, volume)
    assert final_rays.chosen(prepared, scene, pipeline.plan_view(prepared, scene, camera))
    pruned, counts = render(prepared, scene, camera, "prune", monkeypatch, final_rays_allowed=True)
    whole, _ = render(prepared, scene, camera, "off", monkeypatch, final_rays_allowed=True)
    assert counts["invisible"] == counts["computed"] == 0
    np.testing.assert_array_equal(pruned, whole)
    assert pruned[..., 3].max() > 0.05


def test_skipping_opaque_rows_changes_less_than_float32_resolves(monkeypatch):
    """Rows whose rays are all below transmittance 2^-24 (and rows provably invisible) are skipped: the frame moves
    by less than what those rays could still add (2^-24 per channel, the warp's filter at most doubling it)."""
    scene, volume = blob_scene(0.99, False, walls=True)
    camera = CameraSpec(azimuth=0, elevation=0, zoom=2)
    prepared = prepare(scene, volume)
    pruned, counts = render(prepared, scene, camera, "prune", monkeypatch)
    every, _ = render(prepared, scene, camera, "rows", monkeypatch)
    assert counts["opaque"] > 0
    assert float(np.abs(pruned - every).max()) <= 2 * 2.0**-24
    assert pruned[..., 3].max() > 0.99


@pytest.mark.parametrize("shading", [False, True])
def test_skipping_frames_do_not_depend_on_threads_or_slabs(shading, monkeypatch):
    """The rows skipped for opacity are read from snapshots every skip.SNAPSHOT slices that the compositing thread
    has surely reached: the same bits at three slab budgets and one to three FFT threads."""
    scene, volume = blob_scene(0.99, shading, walls=True)
    camera = CameraSpec(azimuth=0, elevation=0, zoom=2)
    base = prepare(scene, volume)
    plan = pipeline.plan_view(base, scene, camera)
    fixed, per_slice = pipeline.slab_costs(base, scene, plan)
    frames = []
    with determinism.deterministic():
        for extra in (1, 13, 10**6):
            prepared = prepare(scene, volume, memory_limit=fixed + extra * per_slice)
            frames.append(render(prepared, scene, camera, "prune", monkeypatch))
        for threads in (1, 3):
            monkeypatch.setattr(fft, "THREADS", threads)
            frames.append(render(base, scene, camera, "prune", monkeypatch))
    assert frames[0][1]["opaque"] > 0
    for frame, counts in frames[1:]:
        np.testing.assert_array_equal(frame, frames[0][0])


def test_a_pruning_frame_keeps_the_compositing_thread_one_batch_behind(monkeypatch):
    """Where rows are pruned for opacity, the snapshot a slice is pruned with must be one the compositing thread
    has taken: one batch waits for it, not pipeline.QUEUED_BATCHES (the same frame without skipping queues more)."""
    scene, volume = blob_scene(0.99, False, walls=True)
    camera = CameraSpec(azimuth=0, elevation=0, zoom=2)
    prepared = prepare(scene, volume)
    queued = []
    real = pipeline._Compositor.__init__

    def recording(self, composite_batch, queued_batches=None):
        queued.append(queued_batches)
        real(self, composite_batch, queued_batches)

    monkeypatch.setattr(pipeline._Compositor, "__init__", recording)
    _, counts = render(prepared, scene, camera, "prune", monkeypatch)
    render(prepared, scene, camera, "off", monkeypatch)
    assert counts["opaque"] > 0 and queued[0] == 1 and queued[1] > 1


def test_what_does_not_skip(monkeypatch):
    """Pre-integrated segments (each needs its ray's previous sample), gradient-weighted opacity, the spatial
    methods and the other modes compute whole slices; skip.MODE "off" (the frames' default) turns it off for
    composite frames too."""
    monkeypatch.setattr(skip, "MODE", "prune")
    monkeypatch.setattr(skip, "PAYS_BELOW", 1.01)  # whatever the frame's share (it has no windows here)
    scene, volume = blob_scene(0.02, False)
    prepared = prepare(scene, volume)
    plan = pipeline.plan_view(prepared, scene, CameraSpec(azimuth=30, elevation=20, zoom=2))
    assert skip.pruning(prepared, scene, plan, []) is not None
    tf = scene.transfer_function
    for changed in (replace(scene, transfer_function=replace(tf, integration="preintegrated")),
                    replace(scene, transfer_function=replace(tf, gradient_weight=(0.0, 1.0))),
                    replace(scene, render=replace(scene.render, method="cubic")),
                    replace(scene, render=replace(scene.render, mode="mip"))):
        assert skip.pruning(prepared, changed, plan, []) is None
    monkeypatch.setattr(skip, "MODE", "off")
    assert skip.pruning(prepared, scene, plan, []) is None


def test_frames_prune_only_where_it_pays(monkeypatch):
    """Where the bounds prove less than 1 - skip.PAYS_BELOW of a frame's zoomed rows unneeded, the frame keeps the
    whole slices' transforms: the same bits as with skipping off. These blobs fill only part of the volume: about
    half of the rows are proved invisible, and the frame prunes (skip.MODE "prune": frames default to "off")."""
    monkeypatch.setattr(skip, "MODE", "prune")
    scene, volume = blob_scene(0.02, False)
    camera = CameraSpec(azimuth=30, elevation=20, zoom=2)
    prepared = prepare(scene, volume)
    plan = pipeline.plan_view(prepared, scene, camera)
    windows = list(zip(*(view.slice_windows(grid, slope, plan.positions, plan.cells, plan.k_ref)
                         for grid, slope in zip(plan.grids, plan.fact.slope, strict=True)), strict=True))
    share = skip.Pruning(prepared, scene, plan, windows).predicted_share()
    assert 0.3 < share < skip.PAYS_BELOW
    assert skip.pruning(prepared, scene, plan, windows) is not None
    monkeypatch.setattr(skip, "PAYS_BELOW", share - 0.01)
    assert skip.pruning(prepared, scene, plan, windows) is None
    kept = pipeline.render_frame(prepared, scene, camera).rgba
    monkeypatch.setattr(skip, "MODE", "off")
    np.testing.assert_array_equal(kept, pipeline.render_frame(prepared, scene, camera).rgba)


def test_frames_by_default_make_no_bounds_and_compute_whole_slices():
    """skip.MODE's default, "off": a frame that could prune (these blobs leave half of the rows provably invisible)
    makes neither the forecast nor the bounds (a spectrum's worth of inverse FFTs each) and computes whole slices,
    the frame of skipping off."""
    assert skip.MODE == "off"
    scene, volume = blob_scene(0.02, False)
    prepared = prepare(scene, volume)
    skip.COUNTS.update(dict.fromkeys(skip.COUNTS, 0))
    frame = pipeline.render_frame(prepared, scene, CameraSpec(azimuth=30, elevation=20, zoom=2))
    assert frame.rgba[..., 3].max() > 0.1 and not any(skip.COUNTS.values())
    assert not any(name.startswith("skip") and entry[0]() is prepared.spectrum
                   for name, entry in spectrum._KEPT.items())
