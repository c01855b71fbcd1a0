#!/bin/sh
# A Slurm array job: task i renders frames i*4 .. i*4+3 of the 36-frame orbit (9 tasks).
#   sbatch examples/scale/slurm.sh             (from the checkout, on a filesystem every node mounts)
# The cache must be shared by the nodes: fill it first with one frame, so the tasks only map the spectrum
# (otherwise the first task computes it and the others wait on the cache's lock, which needs working
# locks on NFS):
#   fdrender examples/scale/scene.toml --frames 0:1 --cache-dir "$PWD/.fdrender-cache"
# --skip-existing makes a resubmitted array (after a node failure, a time limit) render only what is missing.
#SBATCH --job-name=fdrender-orbit
#SBATCH --array=0-8
#SBATCH --cpus-per-task=2
#SBATCH --time=00:30:00
set -e
cd "${SLURM_SUBMIT_DIR:-$(dirname "$0")/../..}/examples/scale"
# fdrender: $FDRENDER if set, else this checkout's (`make render` puts it in .venv), else the one on PATH
if [ -z "${FDRENDER:-}" ]; then
    if [ -x ../../.venv/bin/fdrender ]; then FDRENDER=../../.venv/bin/fdrender
    elif command -v fdrender >/dev/null 2>&1; then FDRENDER=fdrender
    else echo "$0: fdrender not found: run 'make render' in the checkout, or install it (pip install .)" >&2; exit 127
    fi
fi
PER_TASK=4
first=$((SLURM_ARRAY_TASK_ID * PER_TASK))
# FFTW's threads: the cores Slurm gave this task
export FDRENDER_FFT_THREADS="${SLURM_CPUS_PER_TASK:-2}"
"$FDRENDER" scene.toml --frames "$first:$((first + PER_TASK))" --skip-existing \
    --cache-dir "${FDRENDER_CACHE_DIR:-../../.fdrender-cache}" "$@"
