"""fdrender.testing.assert_matches_golden: what a check leaves behind, and when baselines are written.

A passing check leaves nothing, a failing one its three images, a missing baseline fails, and baselines
are written only when asked."""

import pytest
from cli_support import PHANTOM_VOLUME, scene_text

from fdrender import testing
from fdrender.io import image
from fdrender.testing import assert_matches_golden


@pytest.fixture
def scene(tmp_path, monkeypatch):
    monkeypatch.delenv(testing.REGENERATE_ENV, raising=False)
    monkeypatch.setattr(testing, "_regenerate_requested", False)
    path = tmp_path / "scene.toml"
    path.write_text(scene_text(PHANTOM_VOLUME))
    return path


def test_missing_baseline_fails_and_says_how_to_create_it(scene, tmp_path, capsys):
    """A missing baseline fails the assertion with the path and the --fdrender-regenerate hint, writes no baseline,
    and leaves the render in the results folder for inspection."""
    baseline = tmp_path / "golden" / "view.exr"
    with pytest.raises(AssertionError, match=r"missing baseline .*view\.exr .*pytest --fdrender-regenerate"):
        assert_matches_golden(scene, baseline, results_dir=tmp_path / "results")
    assert not baseline.exists() and (tmp_path / "results" / "view-result.exr").exists()
    assert "missing baseline" in capsys.readouterr().out


def test_regenerate_only_when_asked(scene, tmp_path, monkeypatch):
    """regenerate=True or the environment variable set writes (and rewrites) the baseline, deterministic; values such
    as '0', 'false', 'No', ' off ' or empty do not ask for it."""
    baseline = tmp_path / "golden" / "view.exr"
    assert_matches_golden(scene, baseline, regenerate=True)
    written = baseline.read_bytes()
    assert image.read_metadata(baseline)["deterministic"] == "true"
    monkeypatch.setenv(testing.REGENERATE_ENV, "1")
    assert_matches_golden(scene, baseline, overrides=["camera.azimuth=35"])
    assert baseline.read_bytes() != written
    for off in ("0", "false", "No", " off ", ""):
        monkeypatch.setenv(testing.REGENERATE_ENV, off)
        assert not testing.regenerate_requested(), off


def test_pass_leaves_nothing_behind(scene, tmp_path):
    """A render matching its baseline returns the baseline's path and leaves the results folder empty."""
    baseline = tmp_path / "view.exr"
    assert_matches_golden(scene, baseline, regenerate=True)
    results = tmp_path / "results"
    assert assert_matches_golden(scene, baseline, results_dir=results) == baseline
    assert list(results.iterdir()) == []


def test_failure_leaves_three_images_and_prints_their_paths(scene, tmp_path, capsys):
    """A mismatch (azimuth 45 against a baseline at 30) warns which settings differ, fails naming the RMS, and leaves
    result, expected (the baseline's bytes) and diff images whose paths are in the message and on stdout; a looser
    rule then passes and clears them."""
    baseline = tmp_path / "view.png"
    assert_matches_golden(scene, baseline, regenerate=True)
    results = tmp_path / "results"
    with pytest.warns(UserWarning, match="different settings: scene_hash .* azimuth \\(45 vs 30\\)"), \
            pytest.raises(AssertionError) as failure:
        assert_matches_golden(scene, baseline, overrides=["camera.azimuth=45"], results_dir=results)
    paths = {kind: results / f"view-{kind}.png" for kind in ("result", "expected", "diff")}
    assert all(p.exists() for p in paths.values())
    assert paths["expected"].read_bytes() == baseline.read_bytes()
    printed = capsys.readouterr().out
    for kind, path in paths.items():
        assert f"{kind}: {path}" in str(failure.value) and f"{kind}: {path}" in printed
    assert "R: RMS" in str(failure.value)
    # a looser rule passes the same pair, and clears the failure's images
    with pytest.warns(UserWarning, match="different settings"):
        assert_matches_golden(scene, baseline, overrides=["camera.azimuth=45"], results_dir=results, rms=None, max=None)
    assert list(results.iterdir()) == []
