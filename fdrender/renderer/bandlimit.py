"""Whether a volume is band-limited enough for the sinc interpolant, read off its spectrum's top octaves.

The sinc interpolant of data that is not band-limited (binary masks, label volumes, hard edges) rings between
samples; docs/scene.md's "Windows against ringing" names the remedy. The measure comes from the spectrum the
renderer computes anyway (docs/design.md §2, step 2): per axis, the energy at n/4 < |k| <= n/2 (the top octave)
against the octave below it. An edge's spectrum falls as 1/k (its energy per octave halves: ratio ~0.65 on a
binary sphere, ~1 on labels, whatever the size); smooth data falls much faster (a Gaussian blob, Marschner-Lobb,
the CT head and the MRI brains of docs/real-volumes.md: 0.1-0.4). A top octave holding almost none of the
energy (below MIN_SHARE: float32's noise floor under a smooth signal) is band-limited whatever its ratio.
"""

from __future__ import annotations

import numpy as np

RINGING_RATIO = 0.5  # top octave over the octave below, above which an axis is said not band-limited
MIN_SHARE = 1e-3  # of the energy (the mean left out) in the top octave, below which nothing rings visibly


def octave_energies(data: np.ndarray, padded_shape: tuple[int, int, int]) -> tuple[tuple[float, float], ...]:
    """Per axis (x, y, z): (share of the energy in the top octave, top octave over the octave below), from the
    half spectrum `data` ((n'z, n'y, n'x // 2 + 1), as spectrum.compute_spectrum gives it for `padded_shape`)."""
    nz, ny, nx = padded_shape
    power = np.abs(np.asarray(data)) ** 2
    weight_x = np.full(power.shape[2], 2.0)  # the half axis: bins but 0 and an even Nyquist stand for two
    weight_x[0] = 1.0
    if nx % 2 == 0:
        weight_x[-1] = 1.0
    power = power * weight_x
    power[0, 0, 0] = 0.0  # the mean is no detail
    total = float(power.sum())
    out = []
    for axis, n in ((2, nx), (1, ny), (0, nz)):
        k = np.arange(power.shape[2]) if axis == 2 else np.abs(np.fft.fftfreq(n) * n)
        top = float(np.take(power, np.flatnonzero(k > n / 4), axis=axis).sum())
        below = float(np.take(power, np.flatnonzero((k > n / 8) & (k <= n / 4)), axis=axis).sum())
        out.append((top / total if total > 0 else 0.0, top / below if below > 0 else 0.0))
    return tuple(out)


def ringing_axes(energies) -> list[str]:
    """The axes ('x', 'y', 'z') whose top octave says the data is not band-limited."""
    return [axis for axis, (share, ratio) in zip("xyz", energies, strict=True)
            if share > MIN_SHARE and ratio > RINGING_RATIO]


def ringing_warning(energies, where: str) -> str | None:
    """The warning for a volume that is not band-limited along some axis, else None."""
    axes = ringing_axes(energies)
    if not axes:
        return None
    ratios = ", ".join(f"{axis} {energies['xyz'.index(axis)][1]:.2f}" for axis in axes)
    return (f"{where}: not band-limited (its spectrum's top octave holds {ratios} of the octave below; smooth data "
            f"under {RINGING_RATIO:g}): hard edges, labels, a binary mask or detail at the sampling rate, where the sinc "
            'interpolant rings between samples; set volume.window = "hann" (or "tukey"), or a spatial render.method such as "cubic"')
