"""Scene files: TOML -> frozen dataclasses, and every problem reported with its file and key path."""

from __future__ import annotations

from pathlib import Path

import pytest

from fdrender.errors import FdrenderWarning, SceneError
from fdrender.run.load import load_scene, parse_scene
from fdrender.scene import (
    CameraSpec,
    LightingSpec,
    LightSpec,
    OutputSpec,
    RenderSpec,
    Scene,
    TFPoint,
    TransferFunction,
    split_override,
)

TF = {"points": [{"value": 0.0, "opacity": 0.0}, {"value": 1.0, "color": [1, 0.5, 0], "opacity": 0.5}]}


def scene_dict(**sections) -> dict:
    """A valid phantom scene, with `sections` merged in (a value None removes the key)."""
    data = {"volume": {"phantom": "marschner-lobb", "shape": [12, 12, 12]}, "transfer_function": TF}
    for name, table in sections.items():
        merged = {**data.get(name, {}), **table}
        data[name] = {k: v for k, v in merged.items() if v is not None}
    return data


def problems(data: dict, source: Path | None = Path("s.toml")) -> list[str]:
    with pytest.raises(SceneError) as info:
        parse_scene(data, source)
    return str(info.value).splitlines()


def one_problem(data: dict) -> str:
    lines = problems(data)
    assert len(lines) == 1, lines
    return lines[0]


def write(tmp_path: Path, text: str, name: str = "scene.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# --- what a valid scene becomes ---------------------------------------------------------------


def test_minimal_scene_takes_the_defaults():
    """A scene giving only a volume and transfer-function points gets the dataclasses' defaults for camera, render
    and output, spacing 1, and its points with defaults filled in."""
    scene = parse_scene(scene_dict(), Path("s.toml"))
    assert scene.camera == CameraSpec()
    assert scene.render == RenderSpec()
    assert scene.output == OutputSpec()
    assert scene.volume.shape == (12, 12, 12) and scene.volume.spacing == (1.0, 1.0, 1.0)
    assert scene.transfer_function.points == (TFPoint(0.0), TFPoint(1.0, (1.0, 0.5, 0.0), 0.5))


def test_values_are_converted_to_the_dataclass_types():
    """TOML integers become floats, a 3-colour background becomes opaque RGBA, a single spacing number becomes
    isotropic, and the output path's {frame} format and the orbit's azimuth step work as written."""
    scene = parse_scene(scene_dict(
        camera={"azimuth": 10, "elevation": -90, "zoom": 64, "size": [16, 8], "target": [1, 2, 3]},
        render={"sampling_distance": 8, "background": [0, 0.5, 1]},
        volume={"spacing": 2},
        output={"path": "o/f_{frame:04d}.PNG", "bit_depth": 16, "range": [0, 2]},
        orbit={"frames": 5, "degrees": 90},
    ))
    assert scene.camera == CameraSpec(10.0, -90.0, 0.0, 64.0, (16, 8), (1.0, 2.0, 3.0))
    assert isinstance(scene.camera.azimuth, float)
    assert scene.render.background == (0.0, 0.5, 1.0, 1.0)  # [r, g, b] is opaque
    assert scene.volume.spacing == (2.0, 2.0, 2.0)  # a single number is isotropic
    assert scene.output.range == (0.0, 2.0) and scene.output.bit_depth == 16
    assert scene.output.frame_path(7) == Path("o/f_0007.PNG")
    assert scene.frame_camera(1).azimuth == pytest.approx(10 + 90 / 5)


def test_volume_path_is_relative_to_the_scene_folder(tmp_path):
    """A relative volume.path is resolved against the scene file's folder, not the current folder, and stored
    absolute."""
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "v.npy").write_bytes(b"")
    scene = load_scene(write(tmp_path, '[volume]\npath = "data/v.npy"\n[render]\nmode = "mip"\n'))
    assert scene.volume.path == tmp_path / "data" / "v.npy"
    assert scene.volume.path.is_absolute()


def test_mip_needs_no_transfer_function():
    """A scene in x-ray mode, which has no colour classification, parses without a transfer function and has no
    points."""
    scene = parse_scene({"volume": {"phantom": "marschner-lobb", "shape": [4, 4, 4]}, "render": {"mode": "xray"}})
    assert scene.transfer_function.points == ()


def test_scene_is_frozen():
    """The parsed Scene and its sections are frozen dataclasses: assigning a field raises AttributeError, so a scene
    cannot change under a render."""
    scene = parse_scene(scene_dict())
    with pytest.raises(AttributeError):
        scene.camera.zoom = 2  # type: ignore[misc]
    assert isinstance(scene, Scene)


# --- one problem, one line, with file, key, value and rule --------------------------------------


@pytest.mark.parametrize(("section", "key", "value", "expected"), [
    ("camera", "zoom", 0, "camera.zoom: out of range (got 0; expected a number in (0, 64])"),
    ("camera", "zoom", 64.5, "camera.zoom: out of range (got 64.5; expected a number in (0, 64])"),
    ("camera", "zoom", "2", 'camera.zoom: not a number (got "2"; expected a number in (0, 64])'),
    ("camera", "zoom", True, "camera.zoom: not a number (got true;"),
    ("camera", "elevation", 91, "camera.elevation: out of range (got 91; expected a number in [-90, 90])"),
    ("camera", "azimuth", float("nan"), "camera.azimuth: not a finite number (got nan"),
    ("camera", "size", [0, 16], "camera.size: out of range (got [0, 16]; expected [W, H], each an integer in 1..16384)"),
    ("camera", "size", [16, 16384 + 1], "camera.size: out of range"),
    ("camera", "size", [16.0, 16], "camera.size: not an integer (got [16.0, 16]"),
    ("camera", "size", [16], "camera.size: wrong length (1) (got [16]; expected a list [W, H])"),
    ("camera", "target", [0, 0], "camera.target: wrong length (2)"),
    ("render", "sampling_distance", 0, "render.sampling_distance: out of range (got 0; expected a number in (0, 8])"),
    ("render", "sampling_distance", 9, "render.sampling_distance: out of range (got 9;"),
    ("render", "mode", "mpi", 'render.mode: unknown value, did you mean "mip"? (got "mpi"; expected one of "composite", "mip", "xray", "iso")'),
    ("render", "method", "spatial", 'render.method: unknown value (got "spatial"; expected one of "fourier", "linear", "catmull-rom", "bspline", "cubic", "d0c3-4ef", "standard")'),
    ("render", "precision", "float16", "render.precision: unknown value"),
    ("render", "warp", "cubic", "render.warp: unknown value"),
    ("render", "background", [0, 0, 0, 0, 0], "render.background: wrong length (5)"),
    ("render", "background", [0, 0, 1.5], "render.background: out of range (got [0, 0, 1.5]; expected [r, g, b] or [r, g, b, a], each a number in [0, 1])"),
    ("render", "shading", 1, "render.shading: not a boolean (got 1; expected true or false)"),
    ("render", "shading", "yes", 'render.shading: not a boolean (got "yes"; expected true or false)'),
    ("transfer_function", "gradient_weight", [-1, 1], "transfer_function.gradient_weight: out of range (got [-1, 1]; expected [lo, hi], each a number >= 0)"),
    ("transfer_function", "gradient_weight", [2, 2], "transfer_function.gradient_weight: empty range (got [2, 2]; expected [lo, hi] with 0 <= lo < hi)"),
    ("transfer_function", "gradient_weight", [0, float("inf")], "transfer_function.gradient_weight: not a finite number (got [0, inf];"),
    ("transfer_function", "gradient_weight", [1], "transfer_function.gradient_weight: wrong length (1) (got [1]; expected a list [lo, hi])"),
    ("transfer_function", "gradient_weight", 1, "transfer_function.gradient_weight: not a list"),
    ("lighting", "ambient", 4.5, "lighting.ambient: out of range (got 4.5; expected a number in [0, 4])"),
    ("lighting", "diffuse", -0.1, "lighting.diffuse: out of range (got -0.1; expected a number in [0, 4])"),
    ("lighting", "specular", True, "lighting.specular: not a number (got true;"),
    ("lighting", "shininess", 0.5, "lighting.shininess: out of range (got 0.5; expected a number in [1, 1024])"),
    ("lighting", "shininess", 2000, "lighting.shininess: out of range (got 2000;"),
    ("lighting", "lights", "headlight", 'lighting.lights: not an array of tables (got "headlight"; expected [[lighting.lights]] tables with direction, color, intensity)'),
    ("lighting", "lights", [], "lighting.lights: no lights (got []; expected at least one [[lighting.lights]] table, or no lights key for the headlight)"),
    ("volume", "boundary", "clamp", 'volume.boundary: unknown value (got "clamp"; expected one of "zero", "periodic", "mirror", or a list [x, y, z] of them)'),
    ("volume", "spacing", [1, 1, 0], "volume.spacing: out of range (got [1, 1, 0]; expected [x, y, z], each a number in [1e-06, 1e+06])"),
    ("volume", "spacing", -1, "volume.spacing: out of range (got -1; expected a number in [1e-06, 1e+06], or a list [x, y, z] of them)"),
    ("volume", "spacing", 1e300, "volume.spacing: out of range (got 1e+300; expected a number in [1e-06, 1e+06]"),
    ("volume", "spacing", 1e-300, "volume.spacing: out of range (got 1e-300; expected a number in [1e-06, 1e+06]"),
    ("volume", "spacing", [1, 1, 1001], "volume.spacing: too anisotropic (got [1, 1, 1001]; expected max(spacing) / min(spacing) <= 1000)"),
    ("volume", "shape", [1, 12, 12], "volume.shape: too small for a phantom (got [1, 12, 12]; expected [nx, ny, nz], each an integer >= 2 for a phantom)"),
    ("volume", "pad_value", "air", 'volume.pad_value: not a number (got "air"; expected a number)'),
    ("volume", "index", 2, "volume.index: a phantom has no 4-D data to index (got 2; expected volume.index only with a 4-D volume file)"),
    ("volume", "shape", [12, 12, 0], "volume.shape: out of range (got [12, 12, 0]; expected [nx, ny, nz], each an integer >= 1)"),
    ("volume", "phantom", "blob", 'volume.phantom: unknown value (got "blob"; expected one of "marschner-lobb")'),
    ("output", "path", "out/a.jpg", 'output.path: unsupported file extension (got "out/a.jpg"; expected a file name ending in .exr or .png)'),
    ("output", "path", "out/{i}.exr", "output.path: unknown placeholder {i}"),
    ("output", "path", "out/{frame.real}.exr", "output.path: unknown placeholder {frame.real}"),
    ("output", "path", "out/{frame:q}.exr", "output.path: bad placeholder"),
    ("output", "path", "out/{frame.exr", "output.path: bad placeholder"),
    ("output", "bit_depth", 12, "output.bit_depth: unknown value (got 12; expected one of 8, 16)"),
    ("output", "bit_depth", 8.0, "output.bit_depth: wrong type (got 8.0;"),
    ("output", "range", [1, 1], "output.range: empty range (got [1, 1]; expected [lo, hi] with lo < hi)"),
    ("orbit", "frames", 0, "orbit.frames: out of range (got 0; expected an integer in 1..100000)"),
    ("orbit", "frames", 2.0, "orbit.frames: not an integer (got 2.0;"),
    ("orbit", "degrees", "360", "orbit.degrees: not a number"),
])
def test_bad_value_is_one_line_with_key_value_and_rule(section, key, value, expected):
    """Each bad value (out of range, wrong type, wrong length, unknown value, non-finite, bad placeholder) is one
    's.toml: <key>: <what is wrong> (got <value>; expected <rule>)' line with the text given."""
    line = one_problem(scene_dict(**{section: {key: value}}))
    assert line.startswith("s.toml: ")
    assert expected in line


def test_extension_is_case_insensitive_and_literal_braces_are_kept():
    """An output path ending in .EXR is accepted, and doubled braces stay literal braces when {frame} is filled in."""
    scene = parse_scene(scene_dict(output={"path": "out/{{x}}_{frame}.EXR"}, orbit={"frames": 2}))
    assert scene.output.frame_path(1) == Path("out/{x}_1.EXR")


def test_orbit_needs_a_frame_placeholder():
    """An orbit of several frames whose output path lacks {frame} is refused, since every frame would overwrite the
    same file."""
    line = one_problem(scene_dict(orbit={"frames": 3}, output={"path": "out/a.exr"}))
    assert 'output.path: no {frame} placeholder with orbit.frames = 3 (got "out/a.exr";' in line


def test_composite_needs_transfer_function_points():
    """Composite mode without transfer-function points is one problem saying the points are required for that mode."""
    data = scene_dict()
    del data["transfer_function"]
    line = one_problem(data)
    assert 'transfer_function.points: missing, required when render.mode = "composite"' in line


def test_transfer_function_points_are_checked_one_by_one():
    """Each bad transfer-function point is reported with its index (bad opacity, short colour, missing value,
    misspelt key), four lines for four points."""
    lines = problems(scene_dict(transfer_function={"points": [
        {"value": 0, "opacity": 1.5},
        {"value": 1, "color": [1, 1]},
        {"opacity": 0.5},
        {"value": 2, "colour": [1, 0, 0]},
    ]}))
    assert any("transfer_function.points[0].opacity: out of range (got 1.5; expected a number in [0, 1])" in l for l in lines)
    assert any("transfer_function.points[1].color: wrong length (2)" in l for l in lines)
    assert any("transfer_function.points[2].value: missing (expected a number)" in l for l in lines)
    assert any('transfer_function.points[3].colour: unknown key, did you mean "color"?' in l for l in lines)
    assert len(lines) == 4


def test_unsorted_points_name_the_index():
    """Points not strictly sorted by value are reported at the first offending index with the value it must exceed."""
    line = one_problem(scene_dict(transfer_function={"points": [{"value": 0}, {"value": 2}, {"value": 2}]}))
    assert "transfer_function.points[2].value: points must be sorted by value (got 2; expected a value > 2" in line


def test_empty_points_is_an_error():
    """An empty points list is one problem, 'no points', instead of an empty classification."""
    assert "transfer_function.points: no points" in one_problem(scene_dict(transfer_function={"points": []}))


def test_unknown_keys_and_sections_suggest_a_spelling():
    """Unknown keys and sections are reported with the nearest valid name, a top-level key that belongs in a section
    with its dotted path."""
    lines = problems({**scene_dict(camera={"azimth": 3}), "rendr": {}, "zoom": 2})
    assert any('s.toml: camera.azimth: unknown key, did you mean "azimuth"?' in l for l in lines)
    assert any('s.toml: rendr: unknown section, did you mean "render"?' in l for l in lines)
    assert any('s.toml: zoom: unknown section, did you mean "camera.zoom"?' in l for l in lines)
    assert len(lines) == 3


def test_volume_needs_exactly_one_source():
    """A volume with no source, or with both path and phantom, is refused saying exactly one is needed; a phantom
    without shape is missing its shape."""
    assert "volume: no volume given" in one_problem({"volume": {}, "transfer_function": TF})
    lines = problems(scene_dict(volume={"path": "x.npy"}))
    assert "s.toml: volume: both path and phantom given (expected exactly one of volume.path, volume.phantom)" in lines
    assert "volume.shape: missing" in one_problem(scene_dict(volume={"shape": None}))


def test_spacing_limits_are_inclusive():
    """Spacings at the limits (1e-6 and 1e6) and at the largest anisotropy allowed are accepted."""
    assert parse_scene(scene_dict(volume={"spacing": [1e-6, 1e-6, 1e-3]})).volume.spacing == (1e-6, 1e-6, 1e-3)
    assert parse_scene(scene_dict(volume={"spacing": 1e6})).volume.spacing == (1e6,) * 3


def test_pad_value_defaults_to_zero_and_takes_a_number():
    """pad_value defaults to 0 and takes a number, such as CT air's -1000."""
    assert parse_scene(scene_dict()).volume.pad_value == 0.0
    assert parse_scene(scene_dict(volume={"pad_value": -1000})).volume.pad_value == -1000.0


def test_raw_volume_shape_may_be_one_sample_thick(tmp_path):
    """A raw volume file may have an axis of one sample; only phantoms need two."""
    (tmp_path / "v.raw").write_bytes(bytes(4))
    data = {"volume": {"path": "v.raw", "shape": [1, 2, 2], "dtype": "uint8"}, "render": {"mode": "mip"}}
    assert parse_scene(data, tmp_path / "s.toml").volume.shape == (1, 2, 2)  # only phantoms need >= 2


def test_raw_volume_needs_shape_and_dtype(tmp_path):
    """A raw file without shape and dtype gets both reported missing; with them (and a byte order) it parses."""
    (tmp_path / "v.raw").write_bytes(bytes(8))
    data = {"volume": {"path": "v.raw"}, "render": {"mode": "mip"}}
    lines = problems(data, tmp_path / "s.toml")
    assert any("volume.shape: missing" in l for l in lines) and any("volume.dtype: missing" in l for l in lines)
    data["volume"].update(shape=[2, 2, 2], dtype="uint8", byte_order="big")
    assert parse_scene(data, tmp_path / "s.toml").volume.byte_order == "big"


def test_missing_volume_file_is_reported(tmp_path):
    """A missing volume file is one line naming the scene file, the key, the resolved path and that paths are
    relative to the scene's folder."""
    lines = problems({"volume": {"path": "nope.npy"}, "render": {"mode": "mip"}}, tmp_path / "s.toml")
    assert lines == [f's.toml: volume.path: file not found: {tmp_path / "nope.npy"} '
                     "(got \"nope.npy\"; expected an existing file, relative to the scene file's folder)"
                     .replace("s.toml", str(tmp_path / "s.toml"), 1)]


def test_all_problems_are_reported_at_once():
    """Three bad values in two sections give three lines in one error, each starting with the file name."""
    lines = problems(scene_dict(camera={"zoom": -1, "roll": "x"}, render={"mode": "nope"}))
    assert len(lines) == 3
    assert all(l.startswith("s.toml: ") for l in lines)


def test_a_bad_value_does_not_cause_follow_up_errors():
    """An invalid mode or output path is reported once, not replaced by a default that then fails a cross-check
    (missing points, missing {frame})."""
    # an invalid mode or path must not be replaced by its default and then fail a cross-check
    data = scene_dict(render={"mode": 3}, orbit={"frames": 4}, output={"path": "a.jpg"})
    del data["transfer_function"]
    lines = problems(data)
    assert len(lines) == 2 and "render.mode" in lines[0] and "output.path" in lines[1]


def test_a_section_must_be_a_table():
    """A section given as a string is reported as not a table, with the value got."""
    assert 's.toml: camera: not a table (got "x"; expected a [camera] section)' in one_problem({**scene_dict(), "camera": "x"})


# --- iso mode, shading, gradient weighting, lighting ---------------------------------------------


ISO = {"mode": "iso", "iso_value": 0.5}


def test_iso_mode_needs_no_transfer_function():
    """Iso mode parses without a transfer function; shading keeps the user's value (false)."""
    data = scene_dict(render=ISO)
    del data["transfer_function"]
    scene = parse_scene(data)
    assert scene.render.mode == "iso" and scene.render.iso_value == 0.5
    assert scene.render.shading is False  # iso is shaded whatever this says; the key stays the user's
    assert scene.transfer_function.points == ()


def test_iso_mode_takes_a_transfer_function_and_shading():
    """Iso mode accepts a transfer function and shading, and an integer iso_value becomes a float."""
    scene = parse_scene(scene_dict(render={**ISO, "iso_value": 1, "shading": True}))
    assert isinstance(scene.render.iso_value, float) and scene.render.iso_value == 1.0
    assert scene.render.shading is True
    assert scene.transfer_function.points[1] == TFPoint(1.0, (1.0, 0.5, 0.0), 0.5)


def test_iso_mode_needs_an_iso_value():
    """Iso mode without iso_value is exactly one line saying it is required and what it means."""
    line = one_problem(scene_dict(render={"mode": "iso"}))
    assert line == 's.toml: render.iso_value: missing, required when render.mode = "iso" (expected a number, the value of the surface drawn)'


@pytest.mark.parametrize("value, expected", [
    (float("nan"), "render.iso_value: not a finite number (got nan; expected a number)"),
    (float("-inf"), "render.iso_value: not a finite number (got -inf;"),
    ("0.5", 'render.iso_value: not a number (got "0.5"; expected a number)'),
    (True, "render.iso_value: not a number (got true;"),
])
def test_a_bad_iso_value_is_reported_once(value, expected):
    """A non-finite or non-numeric iso_value (NaN, -inf, a string, a boolean) is reported once with the value got."""
    assert expected in one_problem(scene_dict(render={"mode": "iso", "iso_value": value}))


@pytest.mark.parametrize("mode", ["composite", "mip", "xray"])
def test_iso_value_outside_iso_mode_is_an_error(mode):
    """iso_value with composite, MIP or x-ray mode is exactly the one line saying it is only used by iso."""
    line = one_problem(scene_dict(render={"mode": mode, "iso_value": 0.5}))
    assert line == f's.toml: render.iso_value: only used by mode = "iso" (got 0.5; expected no iso_value with render.mode = "{mode}")'


def test_iso_value_with_the_default_mode_is_an_error():
    """iso_value without a mode (the default, composite) is reported as only used by iso."""
    assert 'render.iso_value: only used by mode = "iso"' in one_problem(scene_dict(render={"iso_value": 0.5}))


@pytest.mark.parametrize("mode", ["mip", "xray"])
def test_shading_applies_to_composite_only(mode):
    """shading = true with MIP or x-ray is refused with one exact line; shading = false is accepted."""
    line = one_problem(scene_dict(render={"mode": mode, "shading": True}))
    assert line == f's.toml: render.shading: applies to render.mode = "composite" only (got true; expected shading = false with render.mode = "{mode}")'
    assert parse_scene(scene_dict(render={"mode": mode, "shading": False})).render.shading is False


def test_composite_takes_shading():
    """Composite mode accepts shading = true."""
    assert parse_scene(scene_dict(render={"shading": True})).render.shading is True


def test_a_bad_mode_or_shading_does_not_cause_follow_up_errors():
    """An unknown mode is one problem, with no follow-up about iso_value or shading, and a bad shading or iso_value
    type is one problem too."""
    # with the mode unknown, neither iso_value nor shading can be judged against it
    line = one_problem(scene_dict(render={"mode": "isso", "iso_value": 0.5, "shading": True}))
    assert line.startswith('s.toml: render.mode: unknown value, did you mean "iso"?')
    line = one_problem(scene_dict(render={"mode": "mip", "shading": 1}))
    assert "render.shading: not a boolean" in line
    line = one_problem(scene_dict(render={"mode": "mip", "iso_value": "x"}))
    assert "render.iso_value: not a number" in line


def test_gradient_weight_is_a_range_of_gradient_magnitudes():
    """gradient_weight defaults to None and becomes a float pair, leaving the points as they are."""
    assert parse_scene(scene_dict()).transfer_function.gradient_weight is None
    tf = parse_scene(scene_dict(transfer_function={"gradient_weight": [0, 2]})).transfer_function
    assert tf.gradient_weight == (0.0, 2.0) and all(isinstance(g, float) for g in tf.gradient_weight)
    assert len(tf.points) == 2


def test_gradient_weight_without_points_still_needs_points_for_composite():
    """gradient_weight does not stand in for points in composite mode (one 'points: missing'); with MIP it is kept
    with a warning that it is ignored."""
    lines = problems(scene_dict(transfer_function={"points": None, "gradient_weight": [0, 1]}))
    assert len(lines) == 1 and "transfer_function.points: missing" in lines[0]
    with pytest.warns(FdrenderWarning, match='gradient_weight: ignored with render.mode = "mip"'):
        scene = parse_scene(scene_dict(render={"mode": "mip"},
                                       transfer_function={"points": None, "gradient_weight": [0, 1]}))
    assert scene.transfer_function == TransferFunction(gradient_weight=(0.0, 1.0))


def test_gradient_weight_is_checked_beside_bad_points():
    """Bad points, an empty gradient_weight range and a misspelt key are all reported, three lines, none hiding
    another."""
    lines = problems(scene_dict(transfer_function={"points": "x", "gradient_weight": [1, 0], "gradent_weight": 1}))
    assert any("transfer_function.points: not an array of tables" in l for l in lines)
    assert any("transfer_function.gradient_weight: empty range" in l for l in lines)
    assert any('transfer_function.gradent_weight: unknown key, did you mean "gradient_weight"? (expected one of: points, gradient_weight, preset, range, paraview, integration, colormap)' in l for l in lines)
    assert len(lines) == 3


def test_lighting_defaults_to_the_headlight():
    """Without a lighting section the scene gets the default LightingSpec and no lights, meaning the headlight."""
    lighting = parse_scene(scene_dict()).lighting
    assert lighting == LightingSpec() and lighting.lights == ()


def test_lighting_keys_and_lights_are_converted():
    """Lighting numbers become floats at their limits, light directions are normalised ((0, 3, 4) -> (0, 0.6, 0.8)),
    and colour and intensity default to white and 1."""
    lighting = parse_scene(scene_dict(lighting={
        "ambient": 0, "diffuse": 4, "specular": 1, "shininess": 1024,
        "lights": [{"direction": [0, 3, 4]}, {"direction": [-2, 0, 0], "color": [1, 0.5, 0], "intensity": 100}],
    })).lighting
    assert (lighting.ambient, lighting.diffuse, lighting.specular, lighting.shininess) == (0.0, 4.0, 1.0, 1024.0)
    assert lighting.lights[0] == LightSpec((0.0, 0.6, 0.8), (1.0, 1.0, 1.0), 1.0)  # white, intensity 1 by default
    assert lighting.lights[1] == LightSpec((-1.0, 0.0, 0.0), (1.0, 0.5, 0.0), 100.0)
    assert isinstance(lighting.lights[0].intensity, float)


def test_light_directions_are_normalised_without_overflow():
    """Directions of 1e300 and 1e-300 normalise to unit vectors without overflow or underflow."""
    lights = parse_scene(scene_dict(lighting={"lights": [
        {"direction": [1e300, 1e300, 0]}, {"direction": [0, 0, 1e-300]},
    ]})).lighting.lights
    assert lights[0].direction == pytest.approx((2 ** -0.5, 2 ** -0.5, 0.0), rel=1e-15)
    assert lights[1].direction == (0.0, 0.0, 1.0)


def test_lighting_without_shading_is_allowed():
    """A lighting section in an unshaded MIP scene is accepted and kept, and shading stays off."""
    scene = parse_scene(scene_dict(render={"mode": "mip"}, lighting={"ambient": 0.5, "lights": [{"direction": [0, 0, 1]}]}))
    assert scene.lighting.ambient == 0.5 and scene.render.shading is False


def test_light_tables_are_checked_one_by_one():
    """Each light's problems are reported with its index (zero direction, misspelt key, missing direction, colour or
    intensity out of range, short direction), seven lines."""
    lines = problems(scene_dict(lighting={"lights": [
        {"direction": [0, 0, 0]},
        {"colour": [1, 0, 0], "direction": [1, 0, 0]},
        {"color": [1, 1, 2]},
        {"direction": [1, 0], "intensity": -1},
        {"direction": [0, 0, 1], "intensity": 101},
    ]}))
    assert "s.toml: lighting.lights[0].direction: zero length (got [0, 0, 0]; expected [x, y, z], not all zero)" in lines
    assert ('s.toml: lighting.lights[1].colour: unknown key, did you mean "color"? '
            "(expected one of: direction, color, intensity)") in lines
    assert "s.toml: lighting.lights[2].direction: missing (expected [x, y, z], from the scene towards the light)" in lines
    assert "s.toml: lighting.lights[2].color: out of range (got [1, 1, 2]; expected [r, g, b], each a number in [0, 1])" in lines
    assert "s.toml: lighting.lights[3].direction: wrong length (2) (got [1, 0]; expected a list [x, y, z])" in lines
    assert "s.toml: lighting.lights[3].intensity: out of range (got -1; expected a number in [0, 100])" in lines
    assert "s.toml: lighting.lights[4].intensity: out of range (got 101; expected a number in [0, 100])" in lines
    assert len(lines) == 7


def test_at_most_eight_lights():
    """Eight lights are accepted; a ninth is refused as too many, and its own problem is still reported."""
    light = {"direction": [0, 0, 1]}
    assert len(parse_scene(scene_dict(lighting={"lights": [light] * 8})).lighting.lights) == 8
    lines = problems(scene_dict(lighting={"lights": [light] * 8 + [{"direction": [0, 0, 0]}]}))
    assert lines == ["s.toml: lighting.lights: too many lights (9) (expected at most 8 lights)",
                     "s.toml: lighting.lights[8].direction: zero length (got [0, 0, 0]; expected [x, y, z], not all zero)"]


def test_unknown_lighting_keys_suggest_a_spelling():
    """A misspelt lighting key and lighting keys at the top level are reported with the right spelling or section; so
    is a misspelt 'lighting' section."""
    lines = problems({**scene_dict(lighting={"shinyness": 8}), "ambient": 0.1, "lights": [{}]})
    assert 's.toml: lighting.shinyness: unknown key, did you mean "shininess"? (expected one of: ambient, diffuse, specular, shininess, lights)' in lines
    assert any('s.toml: ambient: unknown section, did you mean "lighting.ambient"?' in l for l in lines)
    assert any('s.toml: lights: unknown section, did you mean "lighting.lights"?' in l for l in lines)
    assert any('s.toml: lightning: unknown section, did you mean "lighting"?' in l
               for l in problems({**scene_dict(), "lightning": {}}))
    assert len(lines) == 3


def test_a_lighting_section_must_be_a_table():
    """A lighting section that is a number is one problem, not a table."""
    assert "s.toml: lighting: not a table (got 1; expected a [lighting] section)" in one_problem({**scene_dict(), "lighting": 1})


ISO_FILE = """\
[volume]
phantom = "marschner-lobb"
shape = [12, 12, 12]

[render]
mode = "iso"
iso_value = 0.5

[lighting]
specular = 0.5

[[lighting.lights]]
direction = [1, 0, 0]

[[lighting.lights]]
direction = [0, 0, 2]
color = [1, 0.9, 0.8]
intensity = 0.5
"""


def test_iso_scene_file_with_lights(tmp_path):
    """An iso scene file with a lighting section and two lights parses into the expected LightingSpec, the second
    direction normalised."""
    scene = load_scene(write(tmp_path, ISO_FILE))
    assert scene.render.mode == "iso" and scene.render.iso_value == 0.5
    assert scene.lighting == LightingSpec(specular=0.5, lights=(
        LightSpec((1.0, 0.0, 0.0)), LightSpec((0.0, 0.0, 1.0), (1.0, 0.9, 0.8), 0.5)))


def test_iso_and_lighting_overrides(tmp_path):
    """--set overrides replace iso_value, lighting keys and the whole lights array; bad overrides are blamed on the
    command line, and a file key left invalid by an overridden mode is blamed on the file."""
    path = write(tmp_path, ISO_FILE)
    scene = load_scene(path, ["render.iso_value=0.25", "lighting.ambient=0", "lighting.lights=[{direction=[0,1,0]}]"])
    assert scene.render.iso_value == 0.25 and scene.lighting.ambient == 0.0
    assert scene.lighting.lights == (LightSpec((0.0, 1.0, 0.0)),)  # the command line replaces the whole array
    scene = load_scene(write(tmp_path, PHANTOM, "mip.toml"), ["render.mode=iso", "render.iso_value=-1", "render.shading=true"])
    assert (scene.render.mode, scene.render.iso_value, scene.render.shading) == ("iso", -1.0, True)
    with pytest.raises(SceneError) as info:
        load_scene(path, ["render.shading=1", "lighting.lights=[{direction=[0,0,0]}]", "render.mode=xray"])
    lines = str(info.value).splitlines()
    assert "command line: render.shading: not a boolean (got 1; expected true or false)" in lines
    assert "command line: lighting.lights[0].direction: zero length (got [0, 0, 0]; expected [x, y, z], not all zero)" in lines
    # the file's iso_value is now in an xray scene: the file is blamed, since the command line never set it
    assert f'{path}: render.iso_value: only used by mode = "iso" (got 0.5; expected no iso_value with render.mode = "xray")' in lines
    assert len(lines) == 3


# --- files and overrides --------------------------------------------------------------------------


def test_toml_syntax_error_names_file_and_line(tmp_path):
    """A TOML syntax error is a SceneError naming the file and the line (3)."""
    path = write(tmp_path, '[camera]\nzoom = 2\nazimuth = \n')
    with pytest.raises(SceneError, match=r"scene\.toml: invalid TOML: .*line 3"):
        load_scene(path)


def test_missing_scene_file_is_a_scene_error(tmp_path):
    """A scene file that does not exist is a SceneError saying it cannot be read and why."""
    with pytest.raises(SceneError, match=r"nope\.toml: cannot read scene file \(No such file"):
        load_scene(tmp_path / "nope.toml")


def test_non_utf8_scene_file_is_a_scene_error(tmp_path):
    """A scene file that is not UTF-8 is a SceneError saying so, not a UnicodeDecodeError."""
    path = tmp_path / "s.toml"
    path.write_bytes(b"[camera]\nroll = 1 # \xff\n")
    with pytest.raises(SceneError, match="not UTF-8"):
        load_scene(path)


PHANTOM = '[volume]\nphantom = "marschner-lobb"\nshape = [12, 12, 12]\n[render]\nmode = "mip"\n'


def test_overrides_take_toml_values_or_strings(tmp_path):
    """--set values are TOML where they parse (numbers, lists, quoted strings) and plain strings otherwise; of
    several overrides of one key the last wins."""
    scene = load_scene(write(tmp_path, PHANTOM), [
        "camera.azimuth=30", "volume.spacing=[1,1,2]", 'output.path="out/a.png"', "render.mode=xray",
        "output.path=out/b.exr", "orbit.frames = 2", "output.path=o/{frame}.exr",
    ])
    assert scene.camera.azimuth == 30.0 and scene.volume.spacing == (1.0, 1.0, 2.0)
    assert scene.render.mode == "xray"  # not TOML: a string
    assert scene.output.path == Path("o/{frame}.exr")  # the last one wins
    assert scene.orbit.frames == 2


def test_override_beats_the_scene_file(tmp_path):
    """A --set value replaces the scene file's value for the same key."""
    path = write(tmp_path, PHANTOM + "[camera]\nzoom = 2\n")
    assert load_scene(path).camera.zoom == 2.0
    assert load_scene(path, ["camera.zoom=3"]).camera.zoom == 3.0


def test_bad_overrides_are_reported_with_the_file_problems(tmp_path):
    """Malformed and invalid overrides are reported with the command line as their source, beside the scene file's
    own problems, five lines in one error."""
    path = write(tmp_path, PHANTOM + "[camera]\nzoom = 0\n")
    with pytest.raises(SceneError) as info:
        load_scene(path, ["camera.roll=abc", "noequals", "volume.phantom.x=1", "camera.elevaton=3"])
    lines = str(info.value).splitlines()
    assert "command line: --set noequals: not KEY=VALUE (expected e.g. camera.azimuth=30)" in lines
    assert "command line: --set volume.phantom.x=1: volume.phantom is not a table" in lines
    assert 'command line: camera.roll: not a number (got "abc"; expected a number)' in lines
    assert any(l.startswith("command line: camera.elevaton: unknown key, did you mean") for l in lines)
    assert any(l.startswith(f"{path}: camera.zoom: out of range") for l in lines)
    assert len(lines) == 5


@pytest.mark.parametrize("item, parts, value", [
    ("camera.azimuth=30", ("camera", "azimuth"), 30),
    (" camera . zoom = 2", ("camera", "zoom"), 2),
    ("render.mode=mip", ("render", "mode"), "mip"),  # not TOML: a string
    ("volume.spacing=[1,1,2]", ("volume", "spacing"), [1, 1, 2]),
])
def test_split_override(item, parts, value):
    """split_override splits KEY=VALUE into the dotted key's parts and its value, trimming spaces, TOML where it
    parses and a string otherwise."""
    assert split_override(item) == (parts, value)


@pytest.mark.parametrize("item", ["noequals", "=3", "camera.=3", "camera..zoom=3"])
def test_split_override_refuses_bad_syntax(item):
    """An item without '=', or with an empty key or key part, is refused with the one message that shows the expected
    form."""
    with pytest.raises(ValueError, match=r"^not KEY=VALUE \(expected e\.g\. camera\.azimuth=30\)$"):
        split_override(item)


def test_overridden_volume_path_is_relative_to_the_current_folder(tmp_path, monkeypatch):
    """A volume.path given by --set is relative to the current folder, where the user typed it, not to the scene's
    folder."""
    (tmp_path / "here.npy").write_bytes(b"")
    sub = tmp_path / "scenes"
    sub.mkdir()
    monkeypatch.chdir(tmp_path)
    scene = load_scene(write(sub, '[volume]\npath = "x.npy"\n[render]\nmode = "mip"\n'), ["volume.path=here.npy"])
    assert scene.volume.path == tmp_path / "here.npy"


@pytest.mark.parametrize("key, value", [("sampling_distance", 0.25), ("warp", "linear"), ("warp_oversampling", 2),
                                        ("gradients", "spectral")])
def test_standard_method_warns_about_the_keys_it_ignores(key, value):
    """With method 'standard', setting sampling_distance, warp, warp_oversampling or gradients warns that the key is
    ignored, and the scene still parses."""
    with pytest.warns(FdrenderWarning, match=f'render.{key}: ignored with render.method = "standard"'):
        scene = parse_scene(scene_dict(render={"method": "standard", key: value}))
    assert scene.render.method == "standard"


def test_standard_method_alone_does_not_warn():
    """Method 'standard' with none of the keys it ignores parses without any warning."""
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parse_scene(scene_dict(render={"method": "standard"}))
