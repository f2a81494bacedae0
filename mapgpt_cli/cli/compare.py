"""`mapgpt compare BASELINE RUN...`: paired differences, their bootstrap intervals and McNemar's test."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from mapgpt_cli.cli.options import DataDirOption
from mapgpt_cli.cli.score import labelled_paths
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.eval.metrics import REVERIE_SPL_MODES
from mapgpt_cli.eval.stats import DEFAULT_RESAMPLES, DEFAULT_SEED, Bootstrap
from mapgpt_cli.report.compare import FORMATS, compare_reports, render_compare
from mapgpt_cli.runs.scoring import ScoreOptions, score_path

_TABLE_WIDTH = 160


def register(app: typer.Typer) -> None:
    @app.command("compare")
    def compare(
        baseline: Path = typer.Argument(
            ..., metavar="BASELINE", help="Run directory or submission file to compare against (NAME=PATH shows NAME)."
        ),
        runs: list[Path] = typer.Argument(..., metavar="RUN...", help="Run directories or submission files."),
        dataset: str | None = typer.Option(None, "--dataset", help="For submission files: r2r, reverie or reverie-v2."),
        split: str | None = typer.Option(None, "--split", help="For submission files: the split (default val_unseen)."),
        data_dir: Path | None = DataDirOption,
        fmt: str = typer.Option("table", "--format", help="table, json, markdown or csv."),
        list_ids: bool = typer.Option(False, "--list", help="List the ids of the episodes where success differs."),
        resamples: int = typer.Option(DEFAULT_RESAMPLES, "--resamples", help="Paired bootstrap resamples."),
        seed: int = typer.Option(DEFAULT_SEED, "--seed", help="Random seed of the bootstrap."),
        reverie_spl: str = typer.Option(
            "annotated", "--reverie-spl", help="REVERIE SPL reference: annotated or shortest."
        ),
    ) -> None:
        """Compare runs with a baseline episode by episode: deltas with paired 95 % intervals, exact McNemar on success."""
        if fmt not in FORMATS:
            raise ConfigError(f"unknown --format {fmt!r}; choose one of {', '.join(FORMATS)}")
        bootstrap = Bootstrap(resamples, seed)
        if reverie_spl not in REVERIE_SPL_MODES:
            raise ConfigError(f"unknown --reverie-spl {reverie_spl!r}; choose one of {', '.join(REVERIE_SPL_MODES)}")
        paths, names = labelled_paths([baseline, *runs])
        # Partial runs are compared on the episodes both have; the output says how many only one side has.
        options = ScoreOptions(dataset, split, data_dir, allow_partial=True, reverie_spl=reverie_spl)
        reports = [score_path(path, options, name=name) for path, name in zip(paths, names, strict=True)]
        comparisons = compare_reports(reports[0], reports[1:], bootstrap)
        output = render_compare(comparisons, fmt, list_ids)
        if isinstance(output, str):
            typer.echo(output, nl=False)
            return
        out = Console(highlight=False)
        if not out.is_terminal:
            out = Console(highlight=False, width=_TABLE_WIDTH)
        out.print(output)
