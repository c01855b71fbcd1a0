"""fdrender diff, check and info from the command line: exit codes, messages, artifacts, the metadata round trip."""

import json

import numpy as np
import pytest
from cli_support import PHANTOM_VOLUME, run, scene_text

from fdrender.io import image, provenance
from fdrender.renderer import pipeline
from fdrender.run.load import load_scene


@pytest.fixture
def scene(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "scene.toml"
    path.write_text(scene_text(PHANTOM_VOLUME))
    return path


def write(path, rgba, aovs=None, mode="composite", metadata=None):
    image.write_frame(path, pipeline.Frame(rgba=np.asarray(rgba, np.float32), mode=mode, aovs=aovs or {}),
                      metadata=metadata)
    return path


def pair(tmp_path, offset=0.0):
    rgba = np.full((8, 6, 4), 0.5, np.float32)
    changed = rgba.copy()
    changed[0, 0, 0] += offset
    return write(tmp_path / "a.exr", changed), write(tmp_path / "b.exr", rgba)


def test_diff_exit_codes(tmp_path):
    """diff exits 0 on identical images and 1 when one value is 0.01 off, printing the failing RMS (0.00144, worked
    from one value in 48) and max against the default limits; --rms, --max, --pixels and --threshold loosen or
    tighten the verdict as their arithmetic says."""
    a, b = pair(tmp_path, offset=0.01)
    same = run("diff", str(b), str(b))
    assert same.exit_code == 0 and same.output.splitlines()[-1] == "pass"
    differ = run("diff", str(a), str(b))
    assert differ.exit_code == 1
    assert "fail: R: RMS 0.00144 > 2e-05" in differ.output and "fail: R: max 0.01 > 0.0005" in differ.output
    assert run("diff", str(a), str(b), "--rms", "0.002", "--max", "0.011").exit_code == 0
    assert run("diff", str(a), str(b), "--pixels", "0.03").exit_code == 0  # 1 pixel in 48 over 1/255
    assert run("diff", str(a), str(b), "--pixels", "0.01").exit_code == 1
    assert run("diff", str(a), str(b), "--pixels", "0", "--threshold", "0.02").exit_code == 0


def test_diff_of_files_that_cannot_be_compared(tmp_path):
    """A missing file and an unsupported --diff-image extension are usage errors (exit 2); an unreadable file and
    images of different sizes are exit 1 with the reason, so a comparison that cannot be made never passes."""
    a, b = pair(tmp_path)
    missing = run("diff", str(a), str(tmp_path / "none.exr"))
    assert missing.exit_code == 2 and "does not exist" in missing.stderr
    text = tmp_path / "text.exr"
    text.write_text("not an image")
    unreadable = run("diff", str(a), str(text))
    assert unreadable.exit_code == 1 and unreadable.stderr.startswith(f"fdrender: error: {text}: cannot read image")
    small = write(tmp_path / "small.exr", np.zeros((4, 6, 4)))
    sizes = run("diff", str(a), str(small))
    assert sizes.exit_code == 1 and "cannot be compared" in sizes.stderr and "sizes differ (got 6x8; expected 6x4)" in sizes.stderr
    assert run("diff", str(a), str(b), "--diff-image", str(tmp_path / "d.tif")).exit_code == 2


def test_diff_writes_the_difference_image_and_report(tmp_path):
    """--diff-image writes a PNG where only the one differing pixel is lit, amplified to 1, and --report writes JSON
    with the verdict, the gain (100 = 1 / 0.01) and the channel's max difference."""
    a, b = pair(tmp_path, offset=0.01)
    result = run("diff", str(a), str(b), "--diff-image", str(tmp_path / "out" / "d.png"),
                 "--report", str(tmp_path / "out" / "r.json"))
    assert result.exit_code == 1
    picture, channels, _ = image.read_image(tmp_path / "out" / "d.png")
    assert channels == ["R", "G", "B", "A"] and picture[0, 0].tolist() == [1, 0, 0, 1]
    assert np.count_nonzero(picture[..., :3]) == 1
    report = json.loads((tmp_path / "out" / "r.json").read_text())
    assert report["passed"] is False and report["diff_gain"] == pytest.approx(100, rel=1e-3)
    assert report["channels"]["R"]["max"] == pytest.approx(0.01, rel=1e-4)


def test_diff_warns_when_recorded_settings_differ(tmp_path):
    """Images recorded with different settings (zoom 2 vs 3) are compared with a warning naming the setting, not a
    failure; an image without fdrender metadata is said to record none."""
    rgba = np.full((4, 4, 4), 0.5, np.float32)
    a = write(tmp_path / "a.exr", rgba, metadata={"mode": "composite", "zoom": "2", "version": "0.1.0"})
    b = write(tmp_path / "b.exr", rgba, metadata={"mode": "composite", "zoom": "3", "version": "0.1.0"})
    result = run("diff", str(a), str(b))
    assert result.exit_code == 0  # a warning, not a failure
    assert f"fdrender: warning: {a} and {b} were made with different settings: zoom (2 vs 3)" in result.stderr
    bare = write(tmp_path / "bare.exr", rgba)
    assert "bare.exr records no fdrender settings" in run("diff", str(a), str(bare)).stderr


def test_metadata_round_trip_through_info(scene):
    """info on a rendered EXR prints the recorded settings and a scene hash equal to provenance.scene_hash of the
    loaded scene; --json is read_metadata's dictionary; a PNG of another scene records a different hash."""
    rendered = run("render", str(scene), "-q", "--set", "camera.zoom=1.5", "--set", 'render.mode="mip"',
                   "--deterministic", "-o", "out/mip.exr")
    assert rendered.exit_code == 0, rendered.stderr
    shown = run("info", "out/mip.exr")
    assert shown.exit_code == 0
    lines = dict(line.split(": ", 1) for line in shown.output.splitlines())
    loaded = load_scene(scene, ["camera.zoom=1.5", 'render.mode="mip"'])
    assert lines["scene_hash"] == provenance.scene_hash(loaded, loaded.frame_camera(0))
    assert lines["version"] == "0.1.0" and lines["mode"] == "mip" and lines["method"] == "fourier"
    assert lines["zoom"] == "1.5" and lines["size"] == "16x16" and lines["deterministic"] == "true"
    assert lines["azimuth"] == "30" and lines["sampling_distance"] == "0.5" and lines["warp"] == "bspline5"
    as_json = json.loads(run("info", "out/mip.exr", "--json").output)
    assert as_json == image.read_metadata("out/mip.exr") and as_json["frame"] == "0"
    png = run("render", str(scene), "-q", "-o", "out/f.png")
    assert png.exit_code == 0 and image.read_metadata("out/f.png")["scene_hash"] != lines["scene_hash"]


def test_info_of_other_files(scene, tmp_path):
    """info says when an EXR carries no fdrender metadata, describes a volume file by its shape instead, and refuses
    --json for a volume (exit 2)."""
    write(tmp_path / "bare.exr", np.zeros((2, 2, 4)))
    assert run("info", str(tmp_path / "bare.exr")).output == f"{tmp_path / 'bare.exr'}: no fdrender metadata (not written by fdrender)\n"
    volume = tmp_path / "v.npy"
    np.save(volume, np.zeros((2, 2, 2)))
    result = run("info", str(volume))  # a volume file: info describes the volume, not image metadata
    assert result.exit_code == 0 and "shape     2 x 2 x 2 (x, y, z)" in result.output
    result = run("info", str(volume), "--json")
    assert result.exit_code == 2 and "--json describes images only" in result.stderr


def test_check_missing_regenerate_pass_fail(scene, tmp_path):
    """check without a golden fails saying where the render went and how to regenerate; --regenerate writes a
    deterministic golden; the same scene then passes; a changed azimuth fails, warns which settings differ, and
    leaves result, expected, diff and report in --results."""
    golden = tmp_path / "golden" / "g.exr"
    missing = run("check", str(scene), "--golden", str(golden))
    assert missing.exit_code == 1
    assert f"{golden}: golden image missing (the render is in fdrender-results/g-result.exr" in missing.stderr
    assert "--regenerate" in missing.stderr and (tmp_path / "fdrender-results" / "g-result.exr").exists()
    made = run("check", str(scene), "--golden", str(golden), "--regenerate")
    assert made.exit_code == 0 and golden.exists() and image.read_metadata(golden)["deterministic"] == "true"
    same = run("check", str(scene), "--golden", str(golden))
    assert same.exit_code == 0 and same.output.splitlines()[-1] == "pass"
    assert sorted(p.name for p in (tmp_path / "fdrender-results").iterdir()) == ["g-report.json", "g-result.exr"]
    moved = run("check", str(scene), "--golden", str(golden), "--set", "camera.azimuth=40", "--results", "res")
    assert moved.exit_code == 1 and "fail: R: RMS" in moved.output
    assert "were made with different settings: scene_hash" in moved.stderr and "azimuth (40 vs 30)" in moved.stderr
    assert sorted(p.name for p in (tmp_path / "res").iterdir()) == ["g-diff.png", "g-expected.exr", "g-report.json",
                                                                   "g-result.exr"]
    assert (tmp_path / "res" / "g-expected.exr").read_bytes() == golden.read_bytes()
    assert json.loads((tmp_path / "res" / "g-report.json").read_text())["passed"] is False
    assert run("check", str(scene), "--golden", str(golden), "--set", "camera.azimuth=40", "--rms", "1",
               "--max", "1").exit_code == 0


def test_check_usage_errors(scene, tmp_path):
    """check refuses (exit 2) an unsupported golden extension, a frame the scene does not have, and --regenerate with
    --fast."""
    assert run("check", str(scene), "--golden", "g.tif").exit_code == 2
    frame = run("check", str(scene), "--golden", "g.exr", "--frame", "1")
    assert frame.exit_code == 2 and "1 is not a frame of the scene's 1" in frame.stderr
    assert run("check", str(scene), "--golden", "g.exr", "--regenerate", "--fast").exit_code == 2
