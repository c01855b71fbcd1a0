#!/bin/sh
# A 36-frame orbit (10 degrees apart) of scenes/ct_head_skin.toml: out/ct_head_skin/frame_000.png .. frame_035.png.
# The spectrum is computed once and cached, so each frame costs only its view. Extra arguments go to
# fdrender, e.g. --frames 0:4 for the first four, or --set camera.zoom=2.
set -e
cd "$(dirname "$0")/.."
exec "${FDRENDER:-fdrender}" render scenes/ct_head_skin.toml --set orbit.frames=36 \
    -o "out/ct_head_skin/frame_{frame:03d}.png" "$@"
