#!/bin/sh
# A 36-frame orbit (10 degrees apart) of scenes/ct_head_skin.toml: out/ct_head_skin/frame_000.png .. frame_035.png.
# The spectrum is computed once and cached, so each frame costs only its view. Extra arguments go to
# fdrender, e.g. --frames 0:4 for the first four, or --set camera.zoom=2.
set -e
cd "$(dirname "$0")/.."
# fdrender: $FDRENDER if set, else this checkout's (`make render` puts it in .venv), else the one on PATH
if [ -z "${FDRENDER:-}" ]; then
    if [ -x .venv/bin/fdrender ]; then FDRENDER=.venv/bin/fdrender
    elif command -v fdrender >/dev/null 2>&1; then FDRENDER=fdrender
    else echo "$0: fdrender not found: run 'make render' in the checkout, or install it (pip install .)" >&2; exit 127
    fi
fi
exec "$FDRENDER" render scenes/ct_head_skin.toml --set orbit.frames=36 \
    -o "out/ct_head_skin/frame_{frame:03d}.png" "$@"
