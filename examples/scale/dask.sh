#!/bin/sh
# The orbit on a Dask cluster (pip install 'fdrender[cluster]'): a local one of two worker processes, or,
# with FDRENDER_SCHEDULER=tcp://host:8786, the running cluster there (then pass --cache-dir on a filesystem
# every worker mounts at the same path). The spectrum is computed once by this process and mapped by each
# worker; a local cluster shares the cores out (FFTW and BLAS threads = cores / workers). Extra arguments go
# to fdrender, except --workers and --scheduler (they exclude each other: the variable picks one).
set -e
cd "$(dirname "$0")"
# fdrender: $FDRENDER if set, else this checkout's (`make render` puts it in .venv), else the one on PATH
if [ -z "${FDRENDER:-}" ]; then
    if [ -x ../../.venv/bin/fdrender ]; then FDRENDER=../../.venv/bin/fdrender
    elif command -v fdrender >/dev/null 2>&1; then FDRENDER=fdrender
    else echo "$0: fdrender not found: run 'make render' in the checkout, or install it (pip install .)" >&2; exit 127
    fi
fi
if [ -n "${FDRENDER_SCHEDULER:-}" ]; then
    exec "$FDRENDER" scene.toml --scheduler "$FDRENDER_SCHEDULER" --skip-existing "$@"
fi
exec "$FDRENDER" scene.toml --workers 2 --skip-existing "$@"
