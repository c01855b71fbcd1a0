"""fdrender.testing.compare: the per-channel numbers against hand-computed values, infinities, the pass rule, the difference image."""

import json
import math

import numpy as np
import pytest

from fdrender.testing import compare

RGBA = ["R", "G", "B", "A"]


def images(shape=(10, 20)):
    rng = np.random.default_rng(3)
    expected = rng.uniform(0.2, 0.8, shape + (4,)).astype(np.float32)
    return expected.copy(), expected


def test_numbers_of_a_known_difference():
    """For planted differences (half of R off by 0.01, one B pixel by 0.25) RMS, max, share over the threshold and
    PSNR equal the hand-computed values (0.01 / sqrt(2), 0.25 / sqrt(200), ...), identical G has PSNR inf, and the
    failures are listed in order."""
    result, expected = images()
    result[:5, :, 0] += 0.01  # half the pixels of R, 0.01 off
    result[0, 0, 2] -= 0.25  # one pixel of B
    c = compare.compare_images(result, RGBA, expected, RGBA)
    r, b = c.channels["R"], c.channels["B"]
    assert r.rms == pytest.approx(0.01 / math.sqrt(2), rel=1e-4)
    assert r.max == pytest.approx(0.01, rel=1e-4)
    assert r.over == pytest.approx(0.5)  # 0.01 > 1/255
    peak = float(np.abs(expected[..., 0]).max())
    assert r.psnr == pytest.approx(20 * math.log10(peak / r.rms), rel=1e-6)
    assert b.rms == pytest.approx(0.25 / math.sqrt(200), rel=1e-4) and b.over == pytest.approx(1 / 200)
    assert c.channels["G"].rms == 0 and math.isinf(c.channels["G"].psnr)
    assert not c.passed
    assert c.failures == ["R: RMS 0.00707 > 2e-05", "R: max 0.01 > 0.0005", "B: RMS 0.0177 > 2e-05",
                          "B: max 0.25 > 0.0005"]


def test_rule_limits_apply_each_and_none_drops_one():
    """Each of a Rule's limits (rms, max, pixels) can fail a comparison on its own, None disables a limit, a higher
    threshold stops small differences counting, and identical images pass even all-zero limits."""
    result, expected = images()
    result[:5, :, 0] += 0.01
    passes = compare.Rule(rms=0.008, max=0.011, pixels=0.5)
    assert compare.compare_images(result, RGBA, expected, RGBA, passes).passed
    assert not compare.compare_images(result, RGBA, expected, RGBA, compare.Rule(rms=None, max=None, pixels=0.4)).passed
    loose = compare.Rule(rms=None, max=None, pixels=0.4, threshold=0.02)  # 0.01 no longer counts
    assert compare.compare_images(result, RGBA, expected, RGBA, loose).passed
    assert compare.compare_images(expected, RGBA, expected, RGBA, compare.Rule(rms=0, max=0, pixels=0)).passed


def test_infinities_must_match():
    """Depths of +inf (no hit) compare equal to +inf; a finite value or -inf against +inf counts as a mismatched
    pixel that fails even with rms and max disabled, while RMS is taken over pixels finite in both."""
    channels = RGBA + ["Z"]
    expected = np.ones((4, 4, 5), dtype=np.float32)
    expected[0, :, 4] = np.inf  # no hit: depth +inf
    result = expected.copy()
    assert compare.compare_images(result, channels, expected, channels, compare.Rule(rms=0, max=0)).passed
    result[0, 1, 4] = 3.0  # a hit where the baseline has none
    result[1, 1, 4] = -np.inf  # and another sign of infinity
    c = compare.compare_images(result, channels, expected, channels, compare.Rule(rms=None, max=None))
    assert c.channels["Z"].mismatched == 2 and c.channels["Z"].over == pytest.approx(2 / 16)
    assert c.channels["Z"].rms == 0  # over the pixels finite in both
    assert c.failures == ["Z: 2 pixels infinite or NaN in only one file (or of other sign)"]


def test_images_that_cannot_be_compared():
    """Images with different channel names or sizes raise ComparisonError naming what differs, instead of being
    compared."""
    result, expected = images()
    with pytest.raises(compare.ComparisonError, match=r"channels differ \(got R, G, B, A; expected R, G, B, Z\)"):
        compare.compare_images(result, RGBA, expected, ["R", "G", "B", "Z"])
    with pytest.raises(compare.ComparisonError, match=r"sizes differ \(got 20x9; expected 20x10\)"):
        compare.compare_images(result[1:], RGBA, expected, RGBA)


def test_difference_image_amplifies_the_largest_difference_to_one():
    """The difference image scales the largest difference to 1 (gain 1 / 0.004), keeps alpha at 1, shows a colour
    channel's difference in that channel and an alpha difference in all three colours at its share of the gain."""
    result, expected = images()
    result[2, 3, 1] += 0.004
    result[5, 6, 3] -= 0.002  # alpha shows in all three colours
    picture, gain = compare.difference_image(result, expected, RGBA)
    assert gain == pytest.approx(1 / 0.004, rel=1e-3)
    assert picture.shape == (10, 20, 4) and np.all(picture[..., 3] == 1)
    assert picture[2, 3].tolist() == pytest.approx([0, 1, 0, 1], abs=1e-6)
    assert picture[5, 6, :3] == pytest.approx([0.5] * 3, rel=1e-3)
    assert np.count_nonzero(picture[..., :3]) == 4


def test_report_is_json_with_null_for_identical_psnr(tmp_path):
    """The written report is valid JSON: the infinite PSNR of identical channels becomes null, and the verdict, rule
    and differing settings survive the round trip."""
    result, expected = images()
    c = compare.compare_images(result, RGBA, expected, RGBA)
    data = compare.report(c, tmp_path / "a.exr", tmp_path / "b.exr", settings_differ={"mode": ("iso", "mip")})
    path = tmp_path / "r.json"
    compare.write_report(path, data)
    back = json.loads(path.read_text())
    assert back["passed"] is True and back["channels"]["R"]["psnr"] is None
    assert back["settings_differ"] == {"mode": ["iso", "mip"]} and back["rule"]["rms"] == 2e-5
