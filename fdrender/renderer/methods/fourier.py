"""render.method = "fourier": the band-limited (sinc) interpolant, resampled in the frequency domain."""

from __future__ import annotations

import numpy as np

from fdrender.renderer.methods import Method, register


class Fourier(Method):
    name = "fourier"
    summary = "the band-limited (sinc) interpolant, resampled in the frequency domain (the paper's method)"
    position = 1
    cached = True

    def prepare(self, volume, spec, precision):
        # pyfftw loads when a spectrum is computed, not when a scene names the method
        from fdrender.backend import fft  # noqa: PLC0415
        from fdrender.renderer import spectrum  # noqa: PLC0415

        with fft.ONE_AT_A_TIME:
            return spectrum.compute_spectrum(volume, spec.boundary, precision, spec.pad_value, window=spec.window,
                                             window_alpha=spec.window_alpha)

    def resample_chunk(self, padded_k: int) -> int:
        # the uniform grid of a frame's slices is resampled in chunks aligned to the grid: matrix products of
        # fourier.GRID_ROWS rows, and from CZT_MIN_LENGTH on chirp-z transforms
        from fdrender.renderer import fourier  # noqa: PLC0415

        return fourier.resample_chunk(padded_k)

    def slice_spacing(self, spec, k_array, spacing):
        from fdrender.renderer import fourier  # noqa: PLC0415

        n = spec.padded_shape[k_array]
        length = fourier.grid_length(n, spacing)
        # only where a stream's M samples may be kept for the frame's passes (fourier.GRID_SAMPLES_BYTES, counted
        # from the spectrum's own lines: at most what the slices' half spectra take): one FFT a frame, not one a
        # pass. Larger volumes (a 384^3 one already) keep the product at the exact spacing
        if length is None or length * (spec.data.nbytes // spec.data.shape[k_array]) > fourier.GRID_SAMPLES_BYTES:
            return spacing
        return n / length

    def resample_along_k(self, spec, k_array, ks, n_j, grid, derivative, keep_lines=None):
        """Half spectra along j: what the inverse rFFTs read (a k = x slab would otherwise be full (z, y)
        spectra)."""
        from fdrender.renderer import fourier  # noqa: PLC0415

        return fourier.fourier_resample_axis(spec.data, k_array, ks, spec.padded_shape[k_array], half=(k_array == 2),
                                             derivative=derivative, grid=grid, columns=n_j // 2 + 1,
                                             keep_lines=keep_lines)

    def zoom_shift(self, slices, n, out_shape, shifts, derivative=None) -> np.ndarray:
        from fdrender.renderer import fourier  # noqa: PLC0415

        return fourier.fourier_zoom_shift(slices, n, out_shape, shifts, derivative)

    def sample_slice(self, slice_, n, rows, cols, derivative=None, spacing=(1.0, 1.0)) -> np.ndarray:
        from fdrender.renderer import fourier  # noqa: PLC0415

        return fourier.fourier_sample_slice(slice_, n, rows, cols, derivative, spacing)

    def sample_slice_gradient(self, slice_, along_k, n, rows, cols, spacing=(1.0, 1.0)):
        from fdrender.renderer import fourier  # noqa: PLC0415

        return fourier.fourier_sample_slice(slice_, n, rows, cols, spacing=spacing, gradient=along_k)


register(Fourier())
