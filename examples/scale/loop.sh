#!/bin/sh
# One fdrender process per frame, one after another (or spread them over machines by hand). The first
# computes the spectrum into the cache; the others map it. --skip-existing: run it again after an
# interruption and it renders only the frames that are missing or were made from another scene.
# FRAMES must be the scene's orbit.frames; extra arguments go to fdrender.
set -e
cd "$(dirname "$0")"
FRAMES=${FRAMES:-36}
for f in $(seq 0 $((FRAMES - 1))); do
    "${FDRENDER:-fdrender}" scene.toml --frames "$f:$((f + 1))" --skip-existing -q "$@"
done
