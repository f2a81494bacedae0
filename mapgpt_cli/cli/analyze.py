"""`mapgpt analyze RUN...`: why episodes fail, as outcome classes, and how runs move between them."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from mapgpt_cli.cli.options import DataDirOption
from mapgpt_cli.cli.score import labelled_paths
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.eval.stats import DEFAULT_RESAMPLES, DEFAULT_SEED, Bootstrap
from mapgpt_cli.report.analysis import analyze_paths
from mapgpt_cli.report.analysis_render import FORMATS, render_analysis

_TABLE_WIDTH = 160  # wide enough for the class table when stdout is not a terminal


def register(app: typer.Typer) -> None:
    @app.command("analyze")
    def analyze(
        runs: list[Path] = typer.Argument(
            ...,
            metavar="RUN...",
            help="Run directories (NAME=RUN shows NAME). The first is the baseline: the transition matrix "
            "and the fixed / broke lists compare every other run with it, over the same episodes.",
        ),
        fmt: str = typer.Option("table", "--format", help=f"{', '.join(FORMATS[:-1])} or {FORMATS[-1]}."),
        data_dir: Path | None = DataDirOption,
        resamples: int = typer.Option(DEFAULT_RESAMPLES, "--resamples", help="Bootstrap resamples of the shares."),
        seed: int = typer.Option(DEFAULT_SEED, "--seed", help="Random seed of the bootstrap."),
    ) -> None:
        """Sort every episode into one outcome class (error, success, passed_goal, no_stop, stopped_early, lost).

        Also counts the revisit / fallback / backtrack tags. With several runs, the first is the
        baseline: the transition matrix (baseline class -> run class) and the episodes each run fixed
        and broke, with the step at which the two runs first differ (see `mapgpt replay EP --run RUN
        --against RUN2`). docs/analysis.md defines the classes.
        """
        if fmt not in FORMATS:
            raise ConfigError(f"unknown --format {fmt!r}; choose one of {', '.join(FORMATS)}")
        bootstrap = Bootstrap(resamples, seed)
        paths, names = labelled_paths(runs)
        analysis = analyze_paths(paths, names, data_dir=data_dir, bootstrap=bootstrap)
        err = Console(stderr=True, highlight=False, markup=False, soft_wrap=True)
        for run in analysis.runs:
            for note in run.notes:
                err.print(f"warning: {note}")
        output = render_analysis(analysis, fmt)
        if isinstance(output, str):
            typer.echo(output, nl=False)
            return
        out = Console(highlight=False)
        if not out.is_terminal:
            out = Console(highlight=False, width=_TABLE_WIDTH)
        out.print(output)
