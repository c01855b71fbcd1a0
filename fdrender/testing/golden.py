"""Golden images as files: render a scene's frame with its metadata, compare two image files, leave the artifacts.

What `fdrender diff`, `fdrender check` and fdrender.testing share. The artifacts of a check named NAME
(the golden's file name without its extension, unless given) are written to one folder:
NAME-result.EXT (always: the render, as written), and when the comparison fails NAME-expected.EXT (a
copy of the golden) and NAME-diff.png (the amplified difference, compare.difference_image); a passing
check removes the last two from an earlier run. NAME-report.json (the numbers) is written on request.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fdrender.errors import FdrenderError
from fdrender.io import provenance
from fdrender.scene import Scene
from fdrender.testing import compare


@dataclass(frozen=True)
class FileComparison:
    """Two image files compared: the numbers, the settings their metadata disagree on, and the pixels."""

    result: Path
    expected: Path
    comparison: compare.Comparison
    settings_differ: dict[str, tuple[str | None, str | None]]
    result_pixels: np.ndarray
    expected_pixels: np.ndarray
    channels: list[str]

    def settings_warning(self) -> str | None:
        """A line naming the recorded settings that differ, or None."""
        if not self.settings_differ:
            return None
        for path, side in ((self.result, 0), (self.expected, 1)):
            if all(values[side] is None for values in self.settings_differ.values()):
                return f"{path} records no fdrender settings (was it written by fdrender?); not compared"
        listed = ", ".join(f"{key} ({_short(a)} vs {_short(b)})" for key, (a, b) in self.settings_differ.items())
        return f"{self.result} and {self.expected} were made with different settings: {listed}"


@dataclass(frozen=True)
class Outcome:
    """What a check left: the render, and on failure the golden's copy and the difference image."""

    result: Path
    expected: Path | None
    diff: Path | None
    report: Path | None
    compared: FileComparison | None  # None: the golden does not exist


def compare_files(result: Path, expected: Path, rule: compare.Rule | None = None) -> FileComparison:
    """Read two image files (fdrender.io.image.read_image) and compare them under `rule`.

    Raises FdrenderError if a file cannot be read, compare.ComparisonError if sizes or channels differ.
    """
    from fdrender.io import image  # noqa: PLC0415 - OpenImageIO loads only when files are compared

    result, expected = Path(result), Path(expected)
    a, a_channels, a_meta = image.read_image(result)
    b, b_channels, b_meta = image.read_image(expected)
    try:
        comparison = compare.compare_images(a, a_channels, b, b_channels, rule)
    except compare.ComparisonError as err:
        raise compare.ComparisonError(f"{result}: cannot be compared with {expected}: {err}") from err
    differ = provenance.differing_settings(_recorded(a_meta), _recorded(b_meta))
    return FileComparison(result=result, expected=expected, comparison=comparison, settings_differ=differ,
                          result_pixels=a, expected_pixels=b, channels=a_channels)


def write_difference(path: Path, compared: FileComparison) -> float:
    """Write the amplified difference image of a comparison (any fdrender output format); returns its gain."""
    from fdrender.io import image  # noqa: PLC0415
    from fdrender.renderer import pipeline  # noqa: PLC0415

    picture, gain = compare.difference_image(compared.result_pixels, compared.expected_pixels, compared.channels)
    image.write_frame(Path(path), pipeline.Frame(rgba=picture, mode="composite"), bit_depth=8,
                      background=None, encoding="linear")  # the amplified numbers, not a picture
    return gain


def render_to_file(scene: Scene, frame: int, path: Path, *, deterministic: bool = True, cache=None,
                   memory_limit: int | None = None) -> Path:
    """Render orbit frame `frame` of `scene` to `path` (atomically), with provenance.frame_metadata: as
    every frame is written (frames.render_to_file), in deterministic mode unless asked otherwise."""
    from fdrender.backend import determinism  # noqa: PLC0415
    from fdrender.run import frames  # noqa: PLC0415
    from fdrender.run.prepare import prepare  # noqa: PLC0415

    with determinism.deterministic() if deterministic else contextlib.nullcontext():
        prepared = prepare(scene, cache=cache, memory_limit=memory_limit)
        return frames.render_to_file(scene, prepared, frame, deterministic=deterministic, path=path)


def artifact_paths(folder: Path, name: str, suffix: str) -> dict[str, Path]:
    """{'result', 'expected', 'diff', 'report'} -> the artifact files of check `name` in `folder`."""
    folder = Path(folder)
    return {"result": folder / f"{name}-result{suffix}", "expected": folder / f"{name}-expected{suffix}",
            "diff": folder / f"{name}-diff.png", "report": folder / f"{name}-report.json"}


def check(scene: Scene, frame: int, golden: Path, folder: Path, rule: compare.Rule | None = None, *,
          name: str | None = None, report: bool = False, deterministic: bool = True, cache=None,
          memory_limit: int | None = None) -> Outcome:
    """Render frame `frame` of `scene` into `folder` and compare it with the image file `golden`.

    The artifacts are those of the module docstring. A missing golden is not an error here: the
    Outcome's `compared` is None and the caller says how to create it.
    """
    golden = Path(golden)
    paths = artifact_paths(folder, name or golden.stem, golden.suffix)
    _make_folder(Path(folder))
    render_to_file(scene, frame, paths["result"], deterministic=deterministic, cache=cache,
                   memory_limit=memory_limit)
    for stale in ("expected", "diff", "report"):
        with contextlib.suppress(FileNotFoundError):
            paths[stale].unlink()
    if not golden.exists():
        return Outcome(result=paths["result"], expected=None, diff=None, report=None, compared=None)
    compared = compare_files(paths["result"], golden, rule)
    expected = diff = gain = None
    if not compared.comparison.passed:
        expected, diff = paths["expected"], paths["diff"]
        _copy(golden, expected)
        gain = write_difference(diff, compared)
    if report:
        compare.write_report(paths["report"], compare.report(
            compared.comparison, paths["result"], golden, settings_differ=compared.settings_differ,
            diff_image=diff, gain=gain))
    return Outcome(result=paths["result"], expected=expected, diff=diff,
                   report=paths["report"] if report else None, compared=compared)


def regenerate(scene: Scene, frame: int, golden: Path, *, cache=None, memory_limit: int | None = None) -> Path:
    """Write frame `frame` of `scene` as the golden image `golden`, deterministically."""
    golden = Path(golden)
    _make_folder(golden.parent)
    return render_to_file(scene, frame, golden, deterministic=True, cache=cache, memory_limit=memory_limit)


def _short(value: str | None) -> str:
    return "none" if value is None else value if len(value) <= 16 else value[:12] + "..."


def _recorded(metadata: dict) -> dict[str, str]:
    from fdrender.io.image import METADATA_PREFIX  # noqa: PLC0415

    return {k[len(METADATA_PREFIX):]: str(v) for k, v in metadata.items() if k.startswith(METADATA_PREFIX)}


def _make_folder(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise FdrenderError(f"{folder}: cannot create the folder ({err.strerror or err})") from err


def _copy(source: Path, destination: Path) -> None:
    tmp = destination.with_name(f".{destination.name}.{secrets.token_hex(6)}.tmp")
    try:
        shutil.copyfile(source, tmp)
        os.replace(tmp, destination)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise FdrenderError(f"{destination}: cannot copy the golden image there ({err.strerror or err})") from err
