from pathlib import Path

from fdrender.testing import assert_matches_golden

HERE = Path(__file__).parent


def test_scene_matches_golden():
    assert_matches_golden(HERE / "scene.toml", HERE / "golden" / "scene.exr")


def test_top_view_matches_golden():
    assert_matches_golden(HERE / "scene.toml", HERE / "golden" / "scene-top.exr",
                          overrides=["camera.elevation=90"])
