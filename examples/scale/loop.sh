#!/bin/sh
# One fdrender process per frame, one after another (or spread them over machines by hand). The first
# computes the spectrum into the cache; the others map it. --skip-existing: run it again after an
# interruption and it renders only the frames that are missing or were made from another scene.
# FRAMES must be the scene's orbit.frames; extra arguments go to fdrender.
set -e
cd "$(dirname "$0")"
# fdrender: $FDRENDER if set, else this checkout's (`make render` puts it in .venv), else the one on PATH
if [ -z "${FDRENDER:-}" ]; then
    if [ -x ../../.venv/bin/fdrender ]; then FDRENDER=../../.venv/bin/fdrender
    elif command -v fdrender >/dev/null 2>&1; then FDRENDER=fdrender
    else echo "$0: fdrender not found: run 'make render' in the checkout, or install it (pip install .)" >&2; exit 127
    fi
fi
FRAMES=${FRAMES:-36}
for f in $(seq 0 $((FRAMES - 1))); do
    "$FDRENDER" scene.toml --frames "$f:$((f + 1))" --skip-existing -q "$@"
done
