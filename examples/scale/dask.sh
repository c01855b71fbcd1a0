#!/bin/sh
# The orbit on a local Dask cluster of two worker processes (pip install 'fdrender[cluster]'). The spectrum
# is computed once by this process and mapped by each worker; the cores are shared out (FFTW and BLAS
# threads = cores / workers). Extra arguments go to fdrender, e.g. --scheduler tcp://host:8786 instead of
# a local cluster (then --cache-dir must be on a filesystem every worker mounts).
set -e
cd "$(dirname "$0")"
exec "${FDRENDER:-fdrender}" scene.toml --workers 2 --skip-existing "$@"
