"""fdrender.verify.paper: the paper's Figures 5, 6 and 7 (zoom and shift of a rho_ml slice, iso-surface normals; every method)."""

import csv
import math

import numpy as np
import pytest
from cli_support import run

from fdrender.verify import paper

N = 41


def _trig(rows, cols):
    """A real periodic signal band-limited at N samples (highest frequency 7 < N/2), at any positions."""
    i, j = np.asarray(rows)[:, None], np.asarray(cols)[None, :]
    return (np.cos(2 * np.pi * (3 * i + 2 * j) / N + 0.4) + 0.5 * np.sin(2 * np.pi * 7 * j / N)
            + 0.25 * np.cos(2 * np.pi * 5 * i / N))


@pytest.mark.parametrize(("factor", "shift"), [(1, 0.3), (3, 0.0), (4, 0.37)])
def test_band_limited_signal_exact_in_fourier_only(factor, shift):
    """A periodic signal band-limited at 41 samples, zoomed and shifted, is reproduced to 1e-13 RMS (against its
    closed form) by the frequency-domain method only; every spatial filter is off by more than 1e-4."""
    samples = _trig(np.arange(N), np.arange(N))
    m = N * factor
    rows, cols = np.arange(m) / factor, (np.arange(m) + shift * factor) / factor
    truth = _trig(rows, cols)
    errors = {method: math.sqrt(np.mean((paper.resample(samples, method, (m, m), (0.0, shift * factor))
                                          - truth) ** 2)) for method in paper.METHODS}
    assert errors["fourier"] < 1e-13, errors
    for method in paper.METHODS[1:]:
        assert errors[method] > 1e-4, (method, errors)


def test_masked_rms_counts_only_the_centre():
    """masked_rms leaves out the border samples: errors just outside the kept square [7, 33] count nothing, one on
    its edge counts as 1 of 27² samples."""
    positions = np.arange(N, dtype=float)
    reference = np.zeros((N, N))
    result = reference.copy()
    result[6, 20] = result[20, 34] = 1.0  # just outside [7, 33]
    assert paper.masked_rms(result, reference, positions, positions, 7) == 0.0
    result[7, 33] = 1.0  # on the edge of the kept square: counted
    assert paper.masked_rms(result, reference, positions, positions, 7) == pytest.approx(math.sqrt(1 / 27**2))


def test_unknown_method_is_refused():
    """paper.resample refuses a method name it does not know with a ValueError naming it."""
    with pytest.raises(ValueError, match="unknown method 'sinc'"):
        paper.resample(np.zeros((4, 4)), "sinc", (4, 4), (0.0, 0.0))


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    result = run("bench", "paper", "--quick", "--out", str(out))
    assert result.exit_code == 0, result.output
    return out, result.output


def _table(path):
    with open(path, newline="") as file:
        rows = list(csv.DictReader(file))
    table = {}
    for row in rows:
        key = next(k for k in row if k not in ("method", "rms"))
        table[(row["method"], float(row[key]))] = float(row["rms"])
    return list(rows[0]), table


def test_cli_writes_csvs_and_charts(written):
    """`bench paper --quick` writes and names each CSV and PNG chart (PNG signature); each CSV has the method, factor
    or shift and rms columns, one row per method and setting, all errors finite and in (0, 0.1)."""
    out, output = written
    names = ("paper_fig5.csv", "paper_fig5_output_border.csv", "paper_fig6.csv", "paper_fig5.png", "paper_fig6.png")
    for name in names:
        assert f"wrote {out / name}" in output
        assert (out / name).stat().st_size > 0
    for name in names[3:]:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for name, column, values in (("paper_fig5.csv", "factor", paper.ZOOMS),
                                 ("paper_fig5_output_border.csv", "factor", paper.ZOOMS),
                                 ("paper_fig6.csv", "shift", paper.SHIFTS)):
        header, table = _table(out / name)
        assert header == ["method", column, "rms"]
        assert sorted(table) == sorted((m, float(v)) for m in paper.METHODS for v in values)
        assert all(math.isfinite(v) and 0 < v < 0.1 for v in table.values())


def _ranked(table, x):
    return sorted(paper.METHODS, key=lambda m: table[(m, float(x))])


def test_figure6_fourier_lowest_at_every_shift(written):
    """Figure 6 (shifts of a rho_ml slice): the ranking fourier < cubic < d0c3-4ef < catmull-rom < linear < bspline
    at every shift, d0c3-4ef at 0.6 to 0.95 of Catmull-Rom's error, fourier's error symmetric in s and 1 - s and
    growing towards half a sample."""
    _, table = _table(written[0] / "paper_fig6.csv")
    for s in paper.SHIFTS:
        assert _ranked(table, s) == ["fourier", "cubic", "d0c3-4ef", "catmull-rom", "linear", "bspline"], s
        # the paper's "D0 C3 4EF, close to Catmull-Rom": measured 0.73 (s = 0.1) to 0.87 (s = 0.5) of its error
        assert 0.6 * table[("catmull-rom", s)] < table[("d0c3-4ef", s)] < 0.95 * table[("catmull-rom", s)], s
        # a shift by s and by 1 - s are mirror images of each other on this slice (rho_ml is even in x)
        assert table[("fourier", s)] == pytest.approx(table[("fourier", round(1 - s, 1))], rel=1e-5)
    # the error grows towards half a sample, where the interpolating filters are furthest from a sample
    assert table[("fourier", 0.5)] > 3 * table[("fourier", 0.1)]


def test_figure5_ranking_depends_on_the_mask(written):
    """Figure 5 (zooms): with 15 input samples masked the cubic B-spline beats the sinc in the smooth centre; with 15
    output samples masked, as in the paper, fourier is lowest at every factor, below 0.6 of cubic's error, with the
    full ranking fixed."""
    out = written[0]
    _, inner = _table(out / "paper_fig5.csv")
    _, outer = _table(out / "paper_fig5_output_border.csv")
    for f in paper.ZOOMS:
        # 15 input samples masked: only the smooth centre is left, where the local cubic B-spline beats the
        # sinc, whose error there is ringing from the rest of the slice (rings near Nyquist, the wrap-around)
        # d0c3-4ef is fourth order too but lands just above the sinc (9.2e-4 to 9.4e-4 against 7.9e-4 to 8.2e-4):
        # its error constant is 5x the cubic spline's (x^4 comes back -21/64 off half-way, against -1/16)
        assert _ranked(inner, f) == ["cubic", "fourier", "d0c3-4ef", "catmull-rom", "linear", "bspline"], f
        # 15 output samples masked: the paper's claim, the frequency domain lowest at every factor
        assert _ranked(outer, f)[0] == "fourier", f
        assert outer[("fourier", f)] < 0.6 * outer[("cubic", f)], f
        assert _ranked(outer, f) == ["fourier", "cubic", "d0c3-4ef", "catmull-rom", "linear", "bspline"], f


def test_figure7_frequency_domain_best_and_rho_ml_ext_better_than_rho_ml(written):
    """The paper's claims on Figure 7, in the mean angular error of the normals at az 30, el 25 (measured,
    degrees; iso hits solved on each pixel's ray): mirror (rho_ml_ext) fourier 15.8 < cubic 18.0 < standard 46.3;
    periodic (rho_ml) fourier 46.8,
    whose false surfaces at the z faces (the jump of the sin term at the wrap) count as hits."""
    out = written[0]
    with open(out / "paper_fig7.csv", newline="") as file:
        rows = {(r["boundary"], r["method"], int(r["azimuth"]), int(r["elevation"])): float(r["mean_deg"])
                for r in csv.DictReader(file)}
    assert set(rows) == {(b, m, 30, 25) for b in ("periodic", "mirror") for m in paper.QUICK_METHODS}
    mirror = {m: rows[("mirror", m, 30, 25)] for m in paper.QUICK_METHODS}
    assert mirror["fourier"] < 0.95 * mirror["cubic"] < 0.5 * mirror["standard"], mirror
    assert mirror["fourier"] == pytest.approx(15.8, abs=1.0)
    assert rows[("mirror", "fourier", 30, 25)] < 0.5 * rows[("periodic", "fourier", 30, 25)]
    assert (out / "paper_fig7.png").stat().st_size > 10_000
