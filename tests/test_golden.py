"""Golden images of the default scene, through fdrender.testing as users' suites use it.

Baselines live in tests/baseline_images/golden/ and are written only on request:
`.venv/bin/pytest tests/test_golden.py --fdrender-regenerate` (or FDRENDER_REGENERATE_GOLDEN=1). A missing
baseline is a failure. On failure the result, the expected image and the amplified difference are left
in tests/result_images/golden/ and their paths printed. The tolerance is fdrender.testing's default
(RMS 2e-5, max 5e-4 per channel): FFTW's codelets and BLAS kernels differ between CPUs in the last
bits; the renders are float32.
"""

from pathlib import Path

import pytest

from fdrender.testing import assert_matches_golden

HERE = Path(__file__).parent
BASELINES = HERE / "baseline_images" / "golden"
RESULTS = HERE / "result_images" / "golden"
DEFAULT_SCENE = HERE.parent / "scenes" / "marschner_lobb.toml"

CASES = {
    "default-composite": ["camera.zoom=2"],
    "default-composite-top-roll": ["camera.zoom=2", "camera.elevation=90", "camera.roll=30"],
    "default-xray": ["camera.zoom=2", 'render.mode="xray"', "camera.azimuth=45", "camera.elevation=0"],
    "default-mip": ["camera.zoom=2", 'render.mode="mip"', "camera.azimuth=-60", "camera.elevation=-20"],
    "default-iso": ["camera.zoom=2", 'render.mode="iso"', "render.iso_value=0.5"],
    "default-shaded": ["camera.zoom=2", "render.shading=true"],
}


# the default scene sets a composite background, which the other modes warn that they ignore
@pytest.mark.filterwarnings("ignore:.*ignored with render.mode")
@pytest.mark.parametrize("name", sorted(CASES))
def test_default_scene_matches_golden(name):
    """Each mode and view of the default scene renders within fdrender.testing's default tolerance (RMS 2e-5, max
    5e-4 per channel) of its committed golden EXR: a check of the whole pipeline against recorded frames, made the
    way users' suites make it."""
    assert_matches_golden(DEFAULT_SCENE, BASELINES / f"{name}.exr", overrides=CASES[name], results_dir=RESULTS)
