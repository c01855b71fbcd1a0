"""`fdrender bench accuracy --quick`: its CSV, its chart, and where the frequency-domain method stands."""

import csv
import math

import numpy as np
import pytest
from cli_support import run

from fdrender.scene import METHODS
from fdrender.verify import accuracy


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """One quick run through the CLI, shared by the tests below (four panels, every method; 40 s on the loaded
    2-core machine)."""
    out = tmp_path_factory.mktemp("accuracy")
    result = run("bench", "accuracy", "--quick", "--out", str(out))
    return out, result


def test_cli_writes_the_csv_and_the_chart(quick):
    """The quick run exits 0 and names both files it wrote, so a user's log says where the results are."""
    out, result = quick
    assert result.exit_code == 0
    assert f"wrote {out / 'accuracy.csv'}" in result.output
    assert f"wrote {out / 'accuracy_chart.png'}" in result.output


def rows_of(out):
    with (out / "accuracy.csv").open(newline="") as file:
        return list(csv.DictReader(file))


def test_csv_has_a_row_per_setting_with_finite_positive_values(quick):
    """The CSV's header is accuracy.COLUMNS and it has exactly one row per panel, method, sampling distance, zoom and
    (sharp panel) integration of the quick settings ('standard' once per zoom and integration); every time and
    error is finite and positive, normal errors only for iso and below 90 degrees."""
    out, _ = quick
    rows = rows_of(out)
    assert list(rows[0]) == list(accuracy.COLUMNS)
    settings = accuracy.QUICK

    def distances(panel, method):
        if method == "standard":
            return [accuracy.SLICE]
        return [f"{sd:g}" for sd in (settings.sharp_distances if panel == "sharp" else settings.sampling_distances)]

    expected = {(p, m, sd, z, i) for p in accuracy.PANELS for m in METHODS for sd in distances(p, m)
                for z in settings.zooms for i in (accuracy.INTEGRATIONS if p == "sharp" else ("",))
                if not (p == "perspective" and m == "standard")}  # classic shear-warp has no perspective
    keys = [(r["panel"], r["method"], r["sampling_distance"], float(r["zoom"]), r["integration"]) for r in rows]
    assert sorted(keys) == sorted(expected)  # each exactly once; 'standard' once per zoom, sd "slice"
    for r in rows:
        columns = ("seconds", "error", "normal_error") if r["panel"] == "iso" else ("seconds", "error")
        for column in columns:
            value = float(r[column])
            assert math.isfinite(value) and value > 0, (r, column)
        if r["panel"] != "iso":
            assert r["normal_error"] == ""
        else:
            assert float(r["normal_error"]) < 90


def test_fourier_has_the_lowest_xray_error_at_every_setting(quick):
    """On the x-ray panel, whose reference is the Gaussians' closed-form integral, fourier's error stays below 2e-5,
    five times below the best spatial filter and a hundred times below 'standard' at every setting (margins from the
    measured errors in the comment)."""
    out, _ = quick
    by_setting, standard = {}, {}
    for r in rows_of(out):
        if r["panel"] != "xray":
            continue
        if r["method"] == "standard":
            standard[r["zoom"]] = float(r["error"])
            continue
        by_setting.setdefault((r["sampling_distance"], r["zoom"]), {})[r["method"]] = float(r["error"])
    for setting, errors in by_setting.items():
        best_spatial = min(e for m, e in errors.items() if m != "fourier")
        # quick (24^3): fourier 4e-6 to 7e-6, the best spatial filter (cubic) 8e-5; standard (bilinear) 2e-2
        assert errors["fourier"] * 5 < best_spatial, (setting, errors)
        assert errors["fourier"] < 2e-5, (setting, errors)
        assert errors["fourier"] * 100 < standard[setting[1]], (setting, errors, standard)


def test_perspective_panel_keeps_fourier_ahead(quick):
    """On the perspective x-ray panel (the eye 1.5 radii away, the closed form along each pixel's ray) fourier's
    error stays below 2e-5 and five times below the best spatial filter at every setting, as orthographic."""
    out, _ = quick
    by_setting = {}
    for r in rows_of(out):
        if r["panel"] == "perspective":
            by_setting.setdefault((r["sampling_distance"], r["zoom"]), {})[r["method"]] = float(r["error"])
    assert by_setting and all("standard" not in errors for errors in by_setting.values())
    for setting, errors in by_setting.items():
        assert errors["fourier"] < 2e-5, (setting, errors)
        assert errors["fourier"] * 5 < min(e for m, e in errors.items() if m != "fourier"), (setting, errors)


def test_iso_panel_measures_the_whole_error_against_the_analytic_field(quick):
    """rho_ml on 17^3 (quick) is mostly aliasing: every method is far from the analytic field (measured
    relative RMS 0.47 to 0.59 iso; normals 55 to 76 degrees off), but not at random: the approximating
    B-spline, which blurs, is the worst of the shear-warp filters."""
    out, _ = quick
    rows = [r for r in rows_of(out) if r["panel"] == "iso"]
    for r in rows:
        assert 0.1 < float(r["error"]) < 1, r
    for zoom in ("1", "2"):
        errors = {r["method"]: float(r["error"]) for r in rows if r["zoom"] == zoom and r["sampling_distance"] == "0.5"}
        assert max(errors, key=errors.get) == "bspline", (zoom, errors)


def test_sharp_panel_pre_integration_beats_point_sampling_for_every_method(quick):
    """Under the sharp peak the point rule misses what lies between samples: every method's pre-integrated frame
    is closer to the converged ray integral than its point-sampled one at each setting. At zoom 2 (on the final
    rays) the interpolating filters gain at least 4x (quick, 24^3 blobs of sigma 2 to 3.5: 6x to 8.7x; fourier
    0.46 point against 0.053 pre-integrated at sd 0.5), the blurring ones less (bspline 1.75x to 2.4x, linear
    2.4x to 3.1x, 'standard' 1.4x): their own interpolation error is most of theirs; and fourier's error halves
    from sd 1 to sd 0.5 (0.118 to 0.053). At zoom 1 the slices are zoomed to final_rays.MIN_RATE and composited on
    the final rays too: every method but 'standard' (classic shear-warp, warped) within 12 % of its error at zoom 2
    (fourier 0.125 and 0.054; warped, as before, every method was at 0.50 to 0.53)."""
    out, _ = quick
    rows = [r for r in rows_of(out) if r["panel"] == "sharp"]
    by = {(r["method"], r["sampling_distance"], r["zoom"], r["integration"]): float(r["error"]) for r in rows}
    for (method, distance, zoom, integration), error in by.items():
        if integration == "preintegrated":
            gain = 1.2 if method in ("bspline", "linear", "standard") else 4
            assert gain * error < by[(method, distance, zoom, "point")], (method, distance, zoom, error)
            if zoom == "1" and method != "standard":
                assert error < 1.2 * by[(method, distance, "2", integration)], (method, distance, error)
    assert 2 * by[("fourier", "0.5", "2", "preintegrated")] < by[("fourier", "1", "2", "preintegrated")]


def test_equal_error_speedups_take_each_methods_fastest_setting_that_reaches_the_error():
    """For each level, each method's fastest row at or below it (any sampling distance or integration), or None."""
    Row = accuracy.Row
    rows = [Row("fourier", 1.0, 1.0, 0.1, 0.3, "sharp", integration="point"),
            Row("fourier", 0.5, 1.0, 0.2, 0.05, "sharp", integration="preintegrated"),
            Row("fourier", 0.25, 1.0, 0.4, 0.01, "sharp", integration="preintegrated"),
            Row("linear", 0.5, 1.0, 0.15, 0.04, "sharp", integration="preintegrated"),
            Row("linear", 0.25, 1.0, 0.3, 0.03, "sharp", integration="point")]
    (zoom, level, fourier, others), = accuracy.equal_error_speedups(rows, (0.05,))
    assert (zoom, level, fourier) == (1.0, 0.05, rows[1])
    assert others["linear"] == rows[3]
    assert others["cubic"] is None


def test_chart_is_a_png(quick):
    """The chart carries the PNG signature and is over 30 kB, so panels were drawn rather than an empty canvas saved."""
    out, _ = quick
    data = (out / "accuracy_chart.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 30_000  # three rows of two panels of lines and labels, not an empty canvas


def test_normal_angles_compare_only_the_same_surface():
    """Pixels count where both frames cover them fully and their depths agree within a voxel unit."""
    shape = (2, 3)
    normal = {"N.X": np.zeros(shape), "N.Y": np.zeros(shape), "N.Z": np.ones(shape)}
    tilted = dict(normal, **{"N.X": np.full(shape, np.sin(0.1)), "N.Z": np.full(shape, np.cos(0.1))})
    rgba = np.ones(shape + (4,))
    ref = accuracy.pipeline.Frame(rgba=rgba, mode="iso", aovs={"Z": np.zeros(shape), **normal})
    depth = np.array([[0.0, 0.5, 3.0], [np.inf, 0.2, 0.0]])
    coverage = rgba.copy()
    coverage[1, 2, 3] = 0.5  # a silhouette pixel
    frame = accuracy.pipeline.Frame(rgba=coverage, mode="iso", aovs={"Z": depth, **tilted})
    angles = accuracy.normal_angles(frame, ref)
    assert len(angles) == 3  # not the one 3 voxels off, the one with no hit, nor the silhouette
    np.testing.assert_allclose(angles, np.degrees(0.1))


def test_pareto_front_keeps_only_rows_nothing_beats_on_both():
    """pareto_front keeps, in order of seconds, the rows no other row beats in both seconds and error: a five-row
    example worked by hand ('c' is beaten by 'b' and 'd')."""
    def row(method, seconds, error):
        return accuracy.Row(method, 1.0, 1.0, seconds, error)

    rows = [row("a", 1.0, 1e-2), row("b", 2.0, 1e-3), row("c", 3.0, 1e-2), row("d", 2.5, 1e-5), row("e", 0.5, 1e-1)]
    assert [r.method for r in accuracy.pareto_front(rows)] == ["e", "a", "b", "d"]


@pytest.mark.parametrize("n", [accuracy.QUICK.n, accuracy.FULL.n])
def test_blobs_are_wide_and_well_inside_the_box(n):
    """sigma >= 2 voxels and 4 sigma inside the box: the sampled field is band-limited, so the closed
    form is the reference every method should reach."""
    for centre, sigma, _ in accuracy.blobs(n):
        assert sigma >= 2
        assert np.all(np.abs(centre) + 4 * sigma <= n / 2)
