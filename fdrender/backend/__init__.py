"""Numerical backends: the FFTs (fft), the worker threads of split work (parallel), and the settings that make
renders bit-reproducible (determinism)."""
