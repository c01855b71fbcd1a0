"""Golden-image tests of scenes for pytest suites (users' and fdrender's own), and the pytest plugin that regenerates them.

    from fdrender.testing import assert_matches_golden

    def test_head_scene():
        assert_matches_golden("scenes/head.toml", "tests/golden/head.exr", overrides=["camera.zoom=2"])

The scene is rendered in deterministic mode (fdrender.backend.determinism) and compared with the baseline by
fdrender.testing.compare's rule (default: RMS 2e-5 and max 5e-4 per channel, what different machines agree
within). On failure NAME-result, NAME-expected and NAME-diff.png are left in the results folder and
their paths printed and put in the assertion message (NAME: the baseline's file name without its
extension). A missing baseline fails. Baselines are written only on an explicit request:
``pytest --fdrender-regenerate`` (this module is a pytest plugin, registered by fdrender's ``pytest11``
entry point; load it with ``-p fdrender.testing`` where fdrender is not installed) or the environment
variable FDRENDER_REGENERATE_GOLDEN=1. The results folder is `results_dir`, else $FDRENDER_RESULTS_DIR,
else ``fdrender-results`` in the current folder.

Nothing here imports pytest, numpy or the renderer until a test calls it, so loading the plugin is free.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Sequence
from pathlib import Path

from fdrender.config import DEFAULT_THRESHOLD, MAX_TOLERANCE, RMS_TOLERANCE
from fdrender.errors import FdrenderWarning

REGENERATE_ENV = "FDRENDER_REGENERATE_GOLDEN"
RESULTS_ENV = "FDRENDER_RESULTS_DIR"
REGENERATE_OPTION = "--fdrender-regenerate"
_regenerate_requested = False  # set by the plugin from --fdrender-regenerate


def assert_matches_golden(scene: str | os.PathLike, baseline: str | os.PathLike, *, overrides: Sequence[str] = (),
                          frame: int = 0, rms: float | None = RMS_TOLERANCE, max: float | None = MAX_TOLERANCE,
                          pixels: float | None = None, threshold: float = DEFAULT_THRESHOLD,
                          results_dir: str | os.PathLike | None = None, regenerate: bool | None = None) -> Path:
    """Render frame `frame` of the scene file `scene` and assert that it matches the image `baseline`.

    Parameters
    ----------
    scene : path of a TOML scene file; overrides : ``--set`` style ``"key=VALUE"`` strings applied to it.
    baseline : the golden image, ``.exr`` (float, the format for goldens) or ``.png``.
    rms, max, pixels : the pass rule per channel (fdrender.testing.compare.Rule); None drops a limit.
    threshold : the difference a pixel must exceed to count in `pixels`.
    results_dir : where the artifacts go (see the module).
    regenerate : True writes the baseline instead of comparing; None (default): only if pytest was
        given --fdrender-regenerate or FDRENDER_REGENERATE_GOLDEN=1 is set.

    Returns the baseline's path. Raises AssertionError when the baseline is missing or does not match.
    """
    from fdrender.run.load import load_scene  # noqa: PLC0415
    from fdrender.testing import compare, golden  # noqa: PLC0415 - numpy and the renderer load when a test runs

    baseline = Path(baseline)
    loaded = load_scene(Path(scene), tuple(overrides))
    if regenerate if regenerate is not None else regenerate_requested():
        golden.regenerate(loaded, frame, baseline)
        print(f"fdrender: wrote baseline {baseline}")
        return baseline
    folder = Path(results_dir) if results_dir is not None else Path(os.environ.get(RESULTS_ENV) or "fdrender-results")
    rule = compare.Rule(rms=rms, max=max, pixels=pixels, threshold=threshold)
    outcome = golden.check(loaded, frame, baseline, folder, rule)
    if outcome.compared is None:
        message = (f"missing baseline {baseline} (the render is in {outcome.result}; check it by eye, then create "
                   f"the baseline with `pytest {REGENERATE_OPTION}` or {REGENERATE_ENV}=1)")
        print(f"fdrender: {message}")
        raise AssertionError(message)
    compared = outcome.compared
    warning = compared.settings_warning()
    if warning:
        warnings.warn(warning, FdrenderWarning, stacklevel=2)
    if compared.comparison.passed:
        with contextlib.suppress(FileNotFoundError):
            outcome.result.unlink()  # only failures leave files
        return baseline
    paths = {"result": outcome.result, "expected": outcome.expected, "diff": outcome.diff}
    listed = "\n".join(f"  {kind}: {path}" for kind, path in paths.items())
    print(f"fdrender: {baseline.name} does not match; artifacts:\n{listed}")
    raise AssertionError("\n".join([f"{Path(scene).name} does not match the baseline {baseline}:",
                                    *compared.comparison.failures, *compare.summary(compared.comparison),
                                    *([warning] if warning else []), listed]))


def regenerate_requested() -> bool:
    """Whether baselines are to be written: pytest's --fdrender-regenerate, or FDRENDER_REGENERATE_GOLDEN set
    to anything but "", "0", "false", "no" or "off" (any case)."""
    return _regenerate_requested or os.environ.get(REGENERATE_ENV, "").strip().lower() not in ("", "0", "false", "no", "off")


# --- the pytest plugin (entry point pytest11: fdrender.testing) --------------------------------------


def pytest_addoption(parser) -> None:
    parser.getgroup("fdrender").addoption(
        REGENERATE_OPTION, action="store_true", default=False,
        help="Write the baselines of fdrender.testing.assert_matches_golden instead of comparing.")


def pytest_configure(config) -> None:
    global _regenerate_requested
    _regenerate_requested = bool(config.getoption(REGENERATE_OPTION))
