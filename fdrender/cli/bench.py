"""`fdrender bench paper|accuracy|stability`: fdrender.verify's measurements, written as CSV files and images."""

from __future__ import annotations

from pathlib import Path

import click

from fdrender.cli.helpers import Failure


@click.group("bench")
def bench() -> None:
    """Measure fdrender: the paper's experiments, accuracy against speed per method, and stability where methods fail."""


out_dir_opt = click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
                           default=Path("bench/results"), show_default=True, help="Folder for CSV files and images.")


@bench.command("paper")
@out_dir_opt
@click.option("--quick", is_flag=True, help="Figure 7 for three methods and one view only (for tests).")
def paper(out_dir: Path, quick: bool) -> None:
    """The paper's Figures 5, 6 and 7 (zoom and shift of a rho_ml slice, iso-surface normals; every method): CSV and images."""
    from fdrender.verify import paper as experiments  # noqa: PLC0415
    for path in experiments.run(out_dir, quick):
        click.echo(f"wrote {path}")


@bench.command("accuracy")
@out_dir_opt
@click.option("--quick", is_flag=True, help="A small grid of settings (for tests).")
def accuracy(out_dir: Path, quick: bool) -> None:
    """Error against seconds per frame for every method: x-ray of Gaussian blobs, composite of blobs under a sharp transfer function, iso of rho_ml; against analytic references."""
    from fdrender.verify import accuracy as chart  # noqa: PLC0415
    for path in chart.run(out_dir, quick=quick):
        click.echo(f"wrote {path}")


@bench.command("stability")
@out_dir_opt
@click.option("--quick", is_flag=True, help="Small volumes and fewer settings (for tests).")
def stability(out_dir: Path, quick: bool) -> None:
    """Every method where methods fail: ringing, wrap-around, axis switch, special views, odd shapes, extremes."""
    from fdrender.verify import stability as cases  # noqa: PLC0415
    paths, outcomes = cases.run(out_dir, quick=quick)
    for path in paths:
        click.echo(f"wrote {path}")
    line = cases.summary(outcomes)
    if any(o.status == "fail" for o in outcomes):
        raise Failure(f"{line} (the failures are listed at the end of {paths[1]})")
    click.echo(line)
