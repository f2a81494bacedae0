"""`mapgpt report RUN...`: write one self-contained HTML page with the scores, the comparison and every episode."""

from __future__ import annotations

from pathlib import Path

import typer

from mapgpt_cli.cli.options import DataDirOption
from mapgpt_cli.cli.score import labelled_paths
from mapgpt_cli.eval.stats import DEFAULT_RESAMPLES, DEFAULT_SEED, Bootstrap


def register(app: typer.Typer) -> None:
    @app.command("report")
    def report(
        runs: list[Path] = typer.Argument(
            ...,
            metavar="RUN...",
            help="Run directories (NAME=RUN shows NAME); the first is the baseline the others are paired "
            "against, as in `mapgpt compare`, and its episodes are listed.",
        ),
        out: Path = typer.Option(Path("report.html"), "--out", help="The HTML file to write."),
        data_dir: Path | None = DataDirOption,
        embed_images: bool = typer.Option(
            False, "--embed-images", help="Inline thumbnails of the step images (default: links relative to the page)."
        ),
        resamples: int = typer.Option(DEFAULT_RESAMPLES, "--resamples", help="Bootstrap resamples of the intervals."),
        seed: int = typer.Option(DEFAULT_SEED, "--seed", help="Random seed of the bootstrap."),
    ) -> None:
        """Write an HTML report that opens from disk: scores with intervals, paired comparison, episode browser.

        With several runs, the first is the baseline: every other run is paired against it.
        """
        bootstrap = Bootstrap(resamples, seed)
        runs, names = labelled_paths(runs)
        from mapgpt_cli.report.html import build_report, write_report  # jinja2 and the page builder only when asked

        built = build_report(
            runs,
            out,
            data_dir=data_dir,
            embed_images=embed_images,
            bootstrap=bootstrap,
            names=names,
        )
        size_bytes = write_report(built, out)
        for note in built.notes:
            typer.secho(f"warning: {note}", err=True, fg="yellow")
        episodes = f"{built.episodes} episode{'' if built.episodes == 1 else 's'}"
        typer.echo(
            f"wrote {out} ({size_bytes / 1e6:.1f} MB, {episodes}, {built.runs} run{'' if built.runs == 1 else 's'})"
        )
