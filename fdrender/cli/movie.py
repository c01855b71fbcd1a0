"""`fdrender movie FRAMES... -o orbit.mp4`: PNG frames as one movie (fdrender.io.movie), written atomically."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("movie")
@click.argument("frames", metavar="FRAMES...", nargs=-1, required=True,
                type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("-o", "--output", "movie_path", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="The movie: .mp4 (H.264), .webm (VP9) or .gif.")
@click.option("--fps", type=click.FloatRange(0.1, 240), default=24.0, show_default=True, help="Frames per second.")
@click.option("--quality", type=click.IntRange(1, 10), default=8, show_default=True, help="1 smallest .. 10 best.")
@click.option("--loop/--once", default=True, show_default=True, help=".gif: play for ever, or once.")
def movie(frames: tuple[Path, ...], movie_path: Path, fps: float, quality: int, loop: bool) -> None:
    """Make a movie of PNG FRAMES, in the order given (a shell glob sorts numbered frames)."""
    from fdrender.scene import MOVIE_EXTENSIONS  # noqa: PLC0415

    if movie_path.suffix.lower() not in MOVIE_EXTENSIONS:
        raise click.BadParameter(f"{movie_path}: unknown movie format (got {movie_path.suffix or 'no extension'!r}; "
                                 f"expected one of {', '.join(MOVIE_EXTENSIONS)})", param_hint="--output")
    from fdrender.io import movie as movies  # noqa: PLC0415 - numpy, OpenImageIO, imageio-ffmpeg
    from fdrender.run.frames import make_parent  # noqa: PLC0415

    make_parent(movie_path)
    movies.write_movie(movie_path, movies.png_frames(frames), fps=fps, quality=quality, loop=loop)
    click.echo(f"wrote {movie_path} ({len(frames)} frames at {fps:g} fps)")
