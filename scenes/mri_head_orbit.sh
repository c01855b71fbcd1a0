#!/bin/sh
# A 36-frame orbit (10 degrees apart) of scenes/mri_head.toml: out/mri_head/frame_000.png .. frame_035.png.
# The spectrum is computed once and cached, so each frame costs only its view. Extra arguments go to
# fdrender, e.g. --frames 0:4 for the first four, or --set camera.zoom=2.
set -e
cd "$(dirname "$0")/.."
exec "${FDRENDER:-fdrender}" render scenes/mri_head.toml --set orbit.frames=36 \
    -o "out/mri_head/frame_{frame:03d}.png" "$@"
