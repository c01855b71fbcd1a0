#!/bin/sh
# The orbit on a Dask cluster (pip install 'fdrender[cluster]'): a local one of two worker processes, or,
# with FDRENDER_SCHEDULER=tcp://host:8786, the running cluster there (then pass --cache-dir on a filesystem
# every worker mounts at the same path). The spectrum is computed once by this process and mapped by each
# worker; a local cluster shares the cores out (FFTW and BLAS threads = cores / workers). Extra arguments go
# to fdrender, except --workers and --scheduler (they exclude each other: the variable picks one).
set -e
cd "$(dirname "$0")"
if [ -n "${FDRENDER_SCHEDULER:-}" ]; then
    exec "${FDRENDER:-fdrender}" scene.toml --scheduler "$FDRENDER_SCHEDULER" --skip-existing "$@"
fi
exec "${FDRENDER:-fdrender}" scene.toml --workers 2 --skip-existing "$@"
