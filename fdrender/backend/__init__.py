"""Numerical backends: the FFTs (fft), the worker threads of split work (parallel), the settings that make
renders bit-reproducible (determinism), and the C heap's (heap)."""
