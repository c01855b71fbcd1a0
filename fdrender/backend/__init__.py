"""Numerical backends: FFTW plans and threads (fft), and the settings that make renders bit-reproducible."""
