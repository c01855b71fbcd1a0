"""Deterministic mode: the settings under which a scene renders to the same bits every time; the only threadpoolctl importer.

What decides the bits of a frame besides the scene, fdrender's version and the machine (measured on the
2-core development machine, OpenBLAS 0.3.30/0.3.31, FFTW 3 through pyFFTW 0.15):

- FFTW's planner. FFTW_MEASURE times candidate algorithms and may pick another one run to run
  (the default scene's frames then differ by up to 2e-6 in colour, 1e-4 in iso depth); FFTW_ESTIMATE picks by a fixed model. An
  estimate plan also reuses the wisdom a measuring planner left in the process, and then differs from a
  fresh one, so deterministic mode plans by estimate with no wisdom at all (planning by estimate takes
  milliseconds; the wisdom saved nothing there).
- BLAS threads. The k-resampling's matrix products (fourier.fourier_resample_axis below
  CZT_MIN_LENGTH) come out different in the last bits with one OpenBLAS thread than with several
  (measured on its earlier complex64 products, 8 x n times n x m: at n = 200 and 270, not at 40-135 or
  400; the same for 2 and 7 threads; the real products that replaced them are BLAS products too).
  Deterministic mode uses one BLAS thread, the count every machine can give.
- finufft's thread count. The iso mode's scattered-point transforms (backend/nufft.py) come out different
  in the last digits with one thread than with two; deterministic mode runs them on one.
- FFTW's thread count does not change the bits (1, 2 and 7 threads gave identical transforms of
  260^2 to 1080^2 slices and a 96x100x128 volume), so FFTW keeps its threads.
- Compositing: numpy's formulas and the compiled kernels give the same bits (the golden scenes in
  every mode, shaded and iso included), and which one runs is decided by sample counts, not by time.

Cost: none measurable on the default scene and on the speed benchmark's S1; a large product (8 x 270 by
270 x 36720, S2's size) took 49 ms on one thread against 34 ms on two (load 2.7). On a loaded machine one
thread can also be faster (8 x 135 products: 2 ms against 9 ms).

Outside deterministic mode `fdrender render` plans with FDRENDER_FFTW_PLANNER (FFTW_ESTIMATE unless set)
and gives BLAS all but one of the process's threads in composite and iso frames (the compositing thread
keeps one core: pipeline.intermediate_image; one BLAS thread on two cores, as here). That is as
deterministic unless the planner variable asks for measuring or the thread environment
(FDRENDER_FFT_THREADS, OPENBLAS_NUM_THREADS, OMP_NUM_THREADS) changes between runs.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator

from fdrender.backend import fft, nufft

PLANNER = "FFTW_ESTIMATE"
BLAS_THREADS = 1
NUFFT_THREADS = 1


@contextlib.contextmanager
def deterministic() -> Iterator[None]:
    """Render inside this block to get the same bits from the same scene, version and machine.

    FFTW plans by estimate with no wisdom, BLAS runs one thread; both are restored afterwards (the
    wisdom the process had is not: it is forgotten).
    """
    from threadpoolctl import threadpool_limits  # noqa: PLC0415 - only deterministic renders pay for it

    previous = fft.pin_planner(PLANNER)
    nufft.pin_threads(NUFFT_THREADS)
    try:
        with threadpool_limits(limits=BLAS_THREADS, user_api="blas"):
            yield
    finally:
        nufft.pin_threads(None)
        if previous != PLANNER:
            fft.pin_planner(previous)


@functools.cache
def _loaded_blas():
    """The BLAS libraries loaded in this process, found once: finding them walks every loaded library (2-7 ms,
    a tenth of a small frame), and numpy's, which the k-resampling's products use, is loaded before any frame."""
    from threadpoolctl import ThreadpoolController  # noqa: PLC0415

    return ThreadpoolController().select(user_api="blas")


@contextlib.contextmanager
def blas_thread_limit(threads: int) -> Iterator[None]:
    """At most `threads` BLAS threads inside, never more than are in force (deterministic mode's one stays one)."""
    blas = _loaded_blas()
    in_force = min((lib["num_threads"] for lib in blas.info()), default=threads)
    with blas.limit(limits=max(1, min(in_force, int(threads)))):
        yield
