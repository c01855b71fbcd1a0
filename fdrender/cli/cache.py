"""`fdrender cache info|clear`: the on-disk spectrum cache listed, or emptied by age and size."""

from __future__ import annotations

import time
from pathlib import Path

import click

from fdrender.cli.helpers import cache_from
from fdrender.cli.options import cache_dir_opt, parse_age, parse_size
from fdrender.errors import OutputError


@click.group("cache")
def cache() -> None:
    """Inspect or clear the on-disk spectrum cache."""


@cache.command("info")
@cache_dir_opt
def info(cache_dir: Path | None) -> None:
    """List the cached spectra: size, last use and the volume each belongs to."""
    from fdrender.config import format_size  # noqa: PLC0415

    spectra = _usable(cache_dir)
    entries = spectra.entries()
    click.echo(f"{spectra.directory}: {len(entries)} entries, {format_size(sum(e.size for e in entries))}")
    for entry in entries:
        m = entry.material or {}
        source = m.get("source") if isinstance(m.get("source"), dict) else {}
        what = source.get("file") or (f"phantom {source['phantom']}" if "phantom" in source else "unreadable header")
        shape = "x".join(str(n) for n in m["shape"]) if m.get("shape") else ""
        used = time.strftime("%Y-%m-%d %H:%M", time.localtime(entry.modified))
        boundary = m.get("boundary")
        boundary = "/".join(map(str, boundary)) if isinstance(boundary, list) else boundary
        details = ", ".join(x for x in (shape, boundary, m.get("precision")) if x)
        click.echo(f"  {entry.path.name}  {format_size(entry.size):>10}  used {used}  {what}"
                   + (f" ({details})" if details else ""))


@cache.command("clear")
@cache_dir_opt
@click.option("--older-than", metavar="AGE", callback=parse_age, help="Only entries unused for AGE (e.g. 7d, 12h).")
@click.option("--max-size", metavar="SIZE", callback=parse_size,
              help="Remove the least recently used entries until the total is at most SIZE.")
def clear(cache_dir: Path | None, older_than: float | None, max_size: int | None) -> None:
    """Remove cached spectra: all, or by age and total size."""
    from fdrender.config import format_size  # noqa: PLC0415

    spectra = _usable(cache_dir)
    removed = spectra.clear(older_than=older_than, max_total=max_size)
    click.echo(f"removed {len(removed)} entries, {format_size(sum(e.size for e in removed))} from {spectra.directory}")


def _usable(cache_dir: Path | None):
    spectra = cache_from(cache_dir)
    if spectra.directory.exists() and not spectra.directory.is_dir():
        raise OutputError(f"{spectra.directory}: the cache directory is not a directory")
    return spectra
