"""`mapgpt score PATH...`: official metrics of submission files or run directories."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console, RenderableType
from rich.text import Text

from mapgpt_cli.cli.options import DataDirOption, FormatOption
from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.eval.metrics import REVERIE_SPL_MODES
from mapgpt_cli.eval.stats import DEFAULT_RESAMPLES, DEFAULT_SEED, Bootstrap
from mapgpt_cli.eval.submission import ScoreReport
from mapgpt_cli.eval.summary import GROUP_KEYS
from mapgpt_cli.report.tables import FORMATS, render, render_table
from mapgpt_cli.report.usage_lines import usage_lines
from mapgpt_cli.runs.merge import load_shard_runs, merge_runs
from mapgpt_cli.runs.run_usage import RunUsage
from mapgpt_cli.runs.scoring import ScoreOptions, score_path, score_run
from mapgpt_cli.runs.store import LoadedRun, load_run

_TABLE_WIDTH = 200  # wide enough for every column when stdout is not a terminal
_CI_TABLE_WIDTH = 260  # the same with "47.7 [41.2, 54.2]" cells


def display_names(paths: list[Path]) -> list[str]:
    """Display names: the file or folder name, the full path where two names would clash."""
    short = [p.resolve().name or str(p) for p in paths]
    return [s if short.count(s) == 1 else str(p) for s, p in zip(short, paths, strict=False)]


def labelled_paths(args: list[Path]) -> tuple[list[Path], list[str]]:
    """`NAME=RUN` arguments split into paths and the names to show (display_names for those without NAME=)."""
    paths: list[Path] = []
    given: list[str | None] = []
    for arg in args:
        text = str(arg)
        name, sep, rest = text.partition("=")
        # A path that exists as typed wins, so a folder whose name holds "=" still works.
        if sep and name and rest and "/" not in name and not arg.exists():
            paths.append(Path(rest))
            given.append(name)
        else:
            paths.append(arg)
            given.append(None)
    names = [g if g is not None else d for g, d in zip(given, display_names(paths), strict=True)]
    twice = next((n for n in names if names.count(n) > 1 and n in given), None)
    if twice is not None:
        raise ConfigError(f"the name {twice!r} is given to two runs; give each NAME=RUN its own name")
    return paths, names


def _warn(console: Console, report: ScoreReport) -> None:
    for note in report.notes:
        console.print(f"warning: {note}")
    if report.duplicate_ids:
        console.print(
            f"warning: {report.name}: {len(report.duplicate_ids)} instruction id(s) appear more than once; only the first entry counts"
        )
    # Episodes left out because their line is unreadable are named by that note already.
    if len(report.missing_ids) > len(report.unreadable_ids) or report.unknown_ids:
        console.print(
            f"warning: {report.name}: scored {len(report.metrics)} of {report.split_size} episodes "
            f"({len(report.missing_ids)} missing, {len(report.unknown_ids)} ids not in {report.dataset} {report.split} ignored)"
        )


def render_run_summary(run: LoadedRun | Path, *, reverie_spl: str = "annotated") -> RenderableType:
    """The score table of a run's episodes (in memory, or a run directory), as `mapgpt score RUN` prints it."""
    try:
        loaded = run if isinstance(run, LoadedRun) else load_run(run)
        report = score_run(loaded, ScoreOptions(allow_partial=True, reverie_spl=reverie_spl))
    except DataError as exc:
        # A test split has no ground truth; an empty run has nothing to score yet.
        return Text(f"no scores: {exc}")
    return render_table([report])


def register(app: typer.Typer) -> None:
    @app.command("score")
    def score(
        paths: list[Path] = typer.Argument(
            ..., metavar="PATH", help="Submission JSON files or run directories; NAME=PATH shows NAME."
        ),
        dataset: str | None = typer.Option(
            None, "--dataset", help="r2r, reverie or reverie-v2 (default: the run's, else r2r)."
        ),
        split: str | None = typer.Option(
            None, "--split", help="Split to score against (default: the run's, else val_unseen)."
        ),
        data_dir: Path | None = DataDirOption,
        by: str | None = typer.Option(None, "--by", help="Also break the summary down by: scan."),
        fmt: str = FormatOption,
        allow_partial: bool = typer.Option(
            False, "--allow-partial", help="Score the episodes present instead of failing on missing or unknown ids."
        ),
        reverie_spl: str = typer.Option(
            "annotated",
            "--reverie-spl",
            help="REVERIE SPL reference: annotated path length (DUET) or shortest distance to a goal viewpoint.",
        ),
        merge: bool = typer.Option(
            False, "--merge", help="Score the run directories as one run (the shards of a --shard run)."
        ),
        ci: bool = typer.Option(
            False, "--ci", help="Add 95 % percentile bootstrap intervals (resampling episodes) to every metric."
        ),
        resamples: int = typer.Option(DEFAULT_RESAMPLES, "--resamples", help="Bootstrap resamples for --ci."),
        seed: int = typer.Option(DEFAULT_SEED, "--seed", help="Random seed of the bootstrap for --ci."),
    ) -> None:
        """Score trajectories with the official R2R / REVERIE metrics (NE, OSR, SR, SPL, nDTW, sDTW, CLS) and backtracking."""
        if fmt not in FORMATS:
            raise ConfigError(f"unknown --format {fmt!r}; choose one of {', '.join(FORMATS)}")
        if by is not None and by not in GROUP_KEYS:
            raise ConfigError(f"unknown --by {by!r}; choose one of {', '.join(GROUP_KEYS)}")
        if reverie_spl not in REVERIE_SPL_MODES:
            raise ConfigError(f"unknown --reverie-spl {reverie_spl!r}; choose one of {', '.join(REVERIE_SPL_MODES)}")
        bootstrap = Bootstrap(resamples, seed)  # checked even without --ci: a bad value is never silently ignored
        err = Console(stderr=True, highlight=False, markup=False, soft_wrap=True)
        reports = []
        options = ScoreOptions(dataset, split, data_dir, allow_partial, reverie_spl)
        paths, names = labelled_paths(paths)
        if merge:
            merged = merge_runs(load_shard_runs(paths), allow_partial=allow_partial)
            report = score_run(merged, options, name=f"{names[0]} (+{len(paths) - 1} shards)")
            _warn(err, report)
            reports.append(report)
            paths = []
        for path, name in zip(paths, names, strict=False):
            report = score_path(path, options, name=name)
            _warn(err, report)
            reports.append(report)
        output = render(reports, fmt, by, bootstrap if ci else None)
        if isinstance(output, str):
            typer.echo(output, nl=False)
            return
        out = Console(highlight=False)
        if not out.is_terminal:
            out = Console(highlight=False, width=_CI_TABLE_WIDTH if ci else _TABLE_WIDTH)
        out.print(output)
        with_usage = [r for r in reports if r.usage is not None]
        for report in with_usage:
            lead = f"{report.name}: " if len(reports) > 1 else ""
            for line in usage_lines(RunUsage(**report.usage or {})):
                out.print(f"{lead}{line}", soft_wrap=True, markup=False)
