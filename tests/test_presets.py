"""Transfer-function presets (CT in HU, MRI over a range) and ParaView colour-map import."""

import json

import numpy as np
import pytest

from fdrender.errors import SceneError
from fdrender.renderer import optics
from fdrender.run.load import parse_scene
from fdrender.scene import presets


def tf_of(table, source=None):
    return parse_scene({"volume": {"phantom": "marschner-lobb", "shape": [4, 4, 4]}, "transfer_function": table},
                       source).transfer_function


def opacity_at(tf, values):
    _, opacity = optics.classify(np.asarray(values, dtype=np.float32), tf)
    return np.asarray(opacity)


def test_ct_presets_show_what_they_name_in_hounsfield_units():
    """Classified at typical Hounsfield values, ct-bone hides air, water and muscle and shows cortical bone; ct-skin
    shows fat and water but not air; ct-soft-tissue shows muscle faintly and bone strongly."""
    bone = tf_of({"preset": "ct-bone"})
    air, water, muscle, cortical = opacity_at(bone, [-1000, 0, 60, 1200])
    assert air == water == muscle == 0 and cortical > 0.8
    skin = tf_of({"preset": "ct-skin"})
    air, fat, water = opacity_at(skin, [-1000, -100, 0])
    assert air == 0 and fat > 0.8 and water > 0.8  # the face's surface is the air-skin boundary
    soft = tf_of({"preset": "ct-soft-tissue"})
    air, muscle, bone = opacity_at(soft, [-1000, 60, 1000])
    assert air == 0 and 0 < muscle < 0.1 < 0.5 < bone


def test_mri_presets_span_the_given_range():
    """An MRI preset's points are its unit-range points stretched over the scene's range (100 to 300), opacity 0 at
    the bottom and 0.9 at the top."""
    tf = tf_of({"preset": "mri-head", "range": [100, 300]})
    assert [p.value for p in tf.points] == pytest.approx([100 + v * 200 for v, _, _ in presets.MRI_PRESETS["mri-head"]])
    assert opacity_at(tf, [100])[0] == 0 and opacity_at(tf, [300])[0] == pytest.approx(0.9)


def test_paraview_json_export_is_imported(tmp_path):
    """A ParaView colour-map export, found relative to the scene's folder, becomes points at the union of its colour
    and opacity positions, colours and opacities interpolated linearly between them (at 500: opacity 0.6, colour
    (0.75, 0, 0.25))."""
    export = [{"ColorSpace": "RGB", "Name": "test", "RGBPoints": [-1000, 0, 0, 1, 1000, 1, 0, 0],
               "Points": [-1000, 0.0, 0.5, 0.0, 0, 0.2, 0.5, 0.0, 1000, 1.0, 0.5, 0.0]}]
    (tmp_path / "cmap.json").write_text(json.dumps(export))
    tf = tf_of({"paraview": "cmap.json"}, source=tmp_path / "scene.toml")  # relative to the scene's folder
    assert [p.value for p in tf.points] == [-1000, 0, 1000]
    assert tf.points[1].color == pytest.approx((0.5, 0.0, 0.5)) and tf.points[1].opacity == pytest.approx(0.2)
    rgb, opacity = optics.classify(np.asarray([500.0], dtype=np.float32), tf)
    assert float(np.asarray(opacity)[0]) == pytest.approx(0.6)
    assert np.asarray(rgb)[:, 0] == pytest.approx([0.75, 0.0, 0.25])  # colour (3, ...)


@pytest.mark.parametrize("content, fragment", [
    ("not json", "not JSON"),
    (json.dumps({"Points": [0, 0, 0.5, 0]}), 'no "RGBPoints"'),
    (json.dumps({"RGBPoints": [0, 0, 0], "Points": [0, 0, 0.5, 0]}), '"RGBPoints" is not a list of groups of 4 numbers'),
    (json.dumps({"RGBPoints": [1, 0, 0, 0, 0, 1, 1, 1], "Points": [0, 0, 0.5, 0]}), '"RGBPoints" is not sorted by x (got 0 after 1'),
])
def test_paraview_json_problems_are_named(tmp_path, content, fragment):
    """A ParaView file that is not JSON, lacks RGBPoints, has a malformed or unsorted RGBPoints list is a SceneError
    naming the key, the file and the problem."""
    (tmp_path / "bad.json").write_text(content)
    with pytest.raises(SceneError) as info:
        tf_of({"paraview": str(tmp_path / "bad.json")})
    assert f"transfer_function.paraview: {tmp_path / 'bad.json'}: {fragment}" in str(info.value)
