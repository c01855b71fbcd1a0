"""The documentation cannot drift from the code: docs/scene.md lists exactly the keys, vocabularies and
defaults of the scene model, every relative link in README.md and docs/ resolves, and every citation of
docs/design.md names a section it has."""

import re
import shutil
import subprocess
from dataclasses import MISSING, fields
from pathlib import Path

import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from fdrender.errors import SceneError
from fdrender.scene import (
    BOUNDARIES,
    METHODS,
    MODES,
    PHANTOMS,
    PNG_BIT_DEPTHS,
    PRECISIONS,
    WARP_FILTERS,
    WINDOWS,
    CameraSpec,
    ClipPlane,
    Keyframe,
    LightingSpec,
    LightSpec,
    OrbitSpec,
    OutputSpec,
    RenderSpec,
    TFPoint,
    TransferFunction,
    VolumeSpec,
    parse_scene,
)

REPO = Path(__file__).resolve().parent.parent
DOCS = REPO / "docs"

# docs/scene.md's headings, `[section]` or `[[section.table]]`, and the dataclass each documents
SECTIONS = {
    "volume": VolumeSpec, "camera": CameraSpec, "render": RenderSpec, "transfer_function": TransferFunction,
    "transfer_function.points": TFPoint, "lighting": LightingSpec, "lighting.lights": LightSpec,
    "output": OutputSpec, "orbit": OrbitSpec, "camera.keyframes": Keyframe, "render.clip": ClipPlane,
}
# arrays of tables: (section, key) of the array, and what each table needs besides the key checked
TABLES = {"transfer_function.points": ("transfer_function", "points", {"value": 0.5}),
          "lighting.lights": ("lighting", "lights", {"direction": [0, 0, 1]}),
          "camera.keyframes": ("camera", "keyframes", {"frame": 0}),
          "render.clip": ("render", "clip", {"normal": [0, 0, 1]})}
# TOML keys that are no field: the parser turns each into transfer_function.points
SOURCES_OF_POINTS = {"transfer_function": {"preset", "range", "paraview"}}
# "one of" lists checked against the model's own tuple; the rest against the parser's message
VOCABULARIES = {
    "volume.phantom": PHANTOMS, "volume.boundary": BOUNDARIES, "volume.window": WINDOWS,
    "render.method": METHODS, "render.mode": MODES, "render.precision": PRECISIONS,
    "render.warp": WARP_FILTERS, "output.bit_depth": PNG_BIT_DEPTHS,
}
# a scene every documented default can be added to without another error
BASE = {"volume": {"phantom": "marschner-lobb", "shape": [8, 8, 8]},
        "transfer_function": {"points": [{"value": 0.5}]}}


def scene_reference() -> dict[str, dict[str, list[str]]]:
    """{section: {key: [type, default, meaning]}} from docs/scene.md's tables."""
    sections, current = {}, None
    for line in (DOCS / "scene.md").read_text().splitlines():
        heading = re.match(r"^#{2,3} `\[{1,2}([a-z_.]+)\]{1,2}`", line)
        if heading:
            current = sections.setdefault(heading.group(1), {})
        elif line.startswith("#"):  # any other heading ends the section's table
            current = None
        elif line.startswith("| `") and current is not None:
            cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
            key = cells[0].strip("`")
            assert key not in current, f"docs/scene.md documents {key} twice"
            current[key] = cells[1:]
    return sections


def parser_message(data: dict, key: str) -> str:
    """What the parser says about `key` in the scene `data` (the line naming it)."""
    with pytest.raises(SceneError) as raised:
        parse_scene(data)
    lines = [line for line in str(raised.value).splitlines() if f": {key}: " in line]
    assert lines, f"the parser said nothing about {key}: {raised.value}"
    return lines[0]


def accepted_keys(section: str) -> set[str]:
    """The keys the parser accepts in `section`, from its message about an unknown key there."""
    bogus = {"bogus_key": 1}
    data = {**BASE}
    if section in TABLES:
        home, array, needs = TABLES[section]
        data[home] = {**data.get(home, {}), array: [{**needs, **bogus}]}
        key = f"{section}[0].bogus_key"
    else:
        data[section] = {**data.get(section, {}), **bogus}
        key = f"{section}.bogus_key"
    listed = re.search(r"expected one of: ([^)]*)\)", parser_message(data, key)).group(1)
    return set(listed.split(", "))


@pytest.fixture(scope="module")
def reference():
    return scene_reference()


def test_every_section_of_the_model_has_its_page_section(reference):
    """docs/scene.md has a table for each section of the scene and each array of tables in one, and no other."""
    assert set(reference) == set(SECTIONS)


@pytest.mark.parametrize("section", SECTIONS)
def test_scene_page_lists_exactly_the_fields_of_each_section(reference, section):
    """Every field of the section's dataclass is documented under it and nothing else is, but the TOML
    keys the parser turns into a field (the transfer function's sources of points); and the parser
    accepts exactly the keys documented."""
    documented = set(reference[section])
    model = {f.name for f in fields(SECTIONS[section])}
    extra = SOURCES_OF_POINTS.get(section, set())
    assert documented - model - extra == set(), f"docs/scene.md [{section}] documents keys the model lacks"
    assert model - documented == set(), f"docs/scene.md [{section}] misses fields of {SECTIONS[section].__name__}"
    assert extra <= documented
    assert accepted_keys(section) == documented


def listed_values(cell: str) -> tuple:
    """The values a "one of" cell lists: `"a"` as a string, `8` as an int."""
    values = re.findall(r"`([^`]*)`", cell.split(", or ")[0])
    return tuple(tomllib.loads(f"v = {value}")["v"] for value in values)


def test_every_one_of_list_is_the_models_vocabulary(reference):
    """Each vocabulary the page lists equals the model's tuple (order included), or where the model keeps
    none (dtype, byte_order, preset) what the parser lists when it refuses a value."""
    checked = set()
    for section, keys in reference.items():
        for key, (type_cell, _, _) in keys.items():
            if not type_cell.startswith("one of"):
                continue
            name = f"{section}.{key}"
            listed = listed_values(type_cell)
            if name in VOCABULARIES:
                assert listed == tuple(VOCABULARIES[name]), f"docs/scene.md: {name}"
            else:
                message = parser_message({**BASE, section: {key: "no-such-value"}}, name)
                expected = re.search(r"expected one of ([^)]*)\)", message).group(1)
                assert ", ".join(f'"{v}"' for v in listed) == expected, f"docs/scene.md: {name}"
            checked.add(name)
    assert set(VOCABULARIES) <= checked, "a vocabulary of the model is not listed as one of ... in docs/scene.md"


def test_documented_defaults_are_the_models(reference):
    """A default written as one TOML value is what the key means when it is left out: the scene with the
    value written parses to the model's default."""
    checked = 0
    for section, keys in reference.items():
        cls = SECTIONS[section]
        for key, (_, default_cell, _) in keys.items():
            literal = re.fullmatch(r"`([^`]*)`", default_cell)
            if literal is None:
                continue
            value = tomllib.loads(f"v = {literal.group(1)}")["v"]
            data = {name: dict(table) for name, table in BASE.items()}
            if section in TABLES:
                home, array, needs = TABLES[section]
                data[home] = {**data.get(home, {}), array: [{**needs, key: value}]}
                parsed = getattr(getattr(parse_scene(data), home), array)[0]
            else:
                data.setdefault(section, {})[key] = value
                parsed = getattr(parse_scene(data), section)
            field = next(f for f in fields(cls) if f.name == key)
            default = field.default if field.default is not MISSING else field.default_factory()
            assert getattr(parsed, key) == default, f"docs/scene.md: {section}.{key} defaults to {default!r}"
            checked += 1
    assert checked >= 25


def pages() -> list[Path]:
    return [REPO / "README.md", *sorted(DOCS.glob("*.md"))]


def heading_anchors(page: Path) -> set[str]:
    """GitHub's anchors for a page's headings: lower case, punctuation dropped, spaces to hyphens."""
    anchors = set()
    for line in page.read_text().splitlines():
        if line.startswith("#"):
            text = line.lstrip("#").strip().lower()
            anchors.add(re.sub(r"[^\w\- ]", "", text).replace(" ", "-"))
    return anchors


def relative_links(page: Path) -> list[str]:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)  # code is not links
    targets = re.findall(r"\]\(([^)\s]+)\)", text)
    return [t for t in targets if not re.match(r"^[a-z]+:", t)]


@pytest.mark.parametrize("page", pages(), ids=lambda p: str(p.relative_to(REPO)))
def test_relative_links_resolve_to_files_of_the_repository(page):
    """Every relative link (and image) names a file in the repository; an anchor names a heading there."""
    missing = []
    for target in relative_links(page):
        path, _, anchor = target.partition("#")
        resolved = (page.parent / path).resolve() if path else page
        if not resolved.is_file() or REPO not in resolved.parents:
            missing.append(target)
        elif anchor and resolved.suffix == ".md" and anchor not in heading_anchors(resolved):
            missing.append(target)
    assert missing == [], f"{page.relative_to(REPO)}: links to nothing"


def design_sections() -> set[str]:
    return set(re.findall(r"^## (\d+)\. ", (DOCS / "design.md").read_text(), flags=re.M))


def test_design_citations_name_sections_it_has():
    """Code and tests cite docs/design.md by section (§1 conventions, §2 pipeline, §3 model no more than a
    scene needs, §4 layout); each section cited is there."""
    sections = design_sections()
    assert sections == {"1", "2", "3", "4"}
    for folder in ("fdrender", "tests", "bench"):
        for path in (REPO / folder).rglob("*.py"):
            for cited in re.findall(r"docs/design\.md §(\d+)", path.read_text()):
                assert cited in sections, f"{path.relative_to(REPO)} cites docs/design.md §{cited}"


SCRIPTS = sorted(REPO.glob("scenes/*.sh")) + sorted(REPO.glob("examples/scale/*.sh"))


@pytest.fixture
def checkout(tmp_path):
    """A copy of the scripts where they sit in a checkout, and a PATH with sh and its tools but no fdrender."""
    for script in SCRIPTS:
        copy = tmp_path / script.relative_to(REPO)
        copy.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(script, copy)
    tools = tmp_path / "tools"
    tools.mkdir()
    for tool in ("sh", "seq", "dirname"):
        (tools / tool).symlink_to(shutil.which(tool))
    env = {"PATH": str(tools), "SLURM_ARRAY_TASK_ID": "0", "SLURM_SUBMIT_DIR": str(tmp_path), "FRAMES": "1"}
    return tmp_path, env


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: str(p.relative_to(REPO)))
def test_example_scripts_run_the_checkouts_fdrender_without_path(checkout, script):
    """After `make render` the scripts run .venv/bin/fdrender of their checkout with nothing on PATH;
    without it and with no fdrender on PATH they stop with exit 127 and say what to do."""
    root, env = checkout
    copy = root / script.relative_to(REPO)
    missing = subprocess.run(["sh", str(copy), "--frames", "0:1"], env=env, capture_output=True, text=True,
                             timeout=60)
    assert missing.returncode == 127
    assert missing.stderr == f"{copy}: fdrender not found: run 'make render' in the checkout, or install it (pip install .)\n"
    fake = root / ".venv" / "bin" / "fdrender"
    fake.parent.mkdir(parents=True)
    fake.write_text('#!/bin/sh\necho "ran in $PWD:" "$@"\n')
    fake.chmod(0o755)
    found = subprocess.run(["sh", str(copy), "--frames", "0:1"], env=env, capture_output=True, text=True, timeout=60)
    assert found.returncode == 0, found.stderr
    assert found.stdout.startswith(f"ran in {copy.parent.parent if copy.parent.name == 'scenes' else copy.parent}:")
    assert found.stdout.rstrip().endswith("--frames 0:1")
