"""`mapgpt sweep [SPEC]`: a grid of run configurations in one process, one budget; its table with intervals.

The command takes every run flag of `mapgpt run` but the per-run ones (generated from the config
fields as run's are, so a flag added to the config is a sweep flag too) as a fixed value for all cells, `--grid FLAG=V1,V2` for the
gridded ones and `--baseline FLAG=V,...` for the cell the others are compared with.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer
from rich.console import Console

from mapgpt_cli.cli.config_options import options_of, takes_options
from mapgpt_cli.cli.progress import counting_bar
from mapgpt_cli.config import AgentConfig, ClientConfig, RunConfig
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.eval.stats import DEFAULT_RESAMPLES, DEFAULT_SEED, Bootstrap
from mapgpt_cli.records import EpisodeRecord
from mapgpt_cli.runs.runner import RunProgress
from mapgpt_cli.sweep.sweep_spec import (
    SPEC_FILE,
    SWEEP_WIDE,
    SweepCell,
    SweepSpec,
    build_spec,
    read_spec_file,
    recorded_spec,
)

# Run flags a sweep has no use for: the Batch API is per run (as are run's own --retry-failed, --name, ...).
_NOT_SWEEP_FLAGS = ("batch", "batch_poll_s")
TABLE_FORMATS = ("table", "markdown", "csv", "json", "latex")
_TABLE_WIDTH = 220


# What these run flags mean for a sweep as a whole.
_SWEEP_HELP = {
    "out": "The sweep's folder: one run directory per cell, named by its grid values.",
    "shard": "Run part I of N of every cell's episodes (in OUT/shards/IofN; combine with --merge).",
    "max_concurrency": "Episodes (and so requests) in flight at once, across all cells.",
    "cost_limit_usd": "Stop starting new episodes once the sweep has spent this many USD.",
}


# `mapgpt run`'s config flags, in the same help panels; the sweep-wide ones with the help above.
SWEEP_OPTIONS = options_of(ClientConfig, AgentConfig, RunConfig, panels=True, skip=_NOT_SWEEP_FLAGS, help=_SWEEP_HELP)
RUN_FLAGS = tuple(o.name for o in SWEEP_OPTIONS)


def _given(ctx: typer.Context, name: str) -> bool:
    # Typer vendors Click in recent releases: compare its ParameterSource by name, not by class.
    source = ctx.get_parameter_source(name)
    return source is not None and source.name not in ("DEFAULT", "DEFAULT_MAP")


@takes_options(SWEEP_OPTIONS, "run_flags")
def sweep_command(
    ctx: typer.Context,
    run_flags: dict[str, Any],
    spec_file: Path | None = typer.Argument(
        None, metavar="[SPEC]", help="A TOML spec: fixed run flags, a grid table of lists, a baseline."
    ),
    grid: list[str] = typer.Option(
        [], "--grid", metavar="FLAG=V1,V2", help="A gridded run flag and its values (repeat per flag)."
    ),
    baseline: str | None = typer.Option(
        None, "--baseline", metavar="FLAG=V,...", help="The cell the others are compared with, by its grid values."
    ),
    table: bool = typer.Option(False, "--table", help="Print the grid's table (intervals, paired deltas) and exit."),
    fmt: str = typer.Option(
        "table",
        "--format",
        help="With --table: table, markdown, csv, json or latex; with --status or --dry-run: table or json.",
    ),
    metrics: str = typer.Option("ne,osr,sr,spl", "--metrics", help="With --table: the metric columns, in order."),
    delta: str = typer.Option("sr", "--delta", help="With --table: the metric whose paired delta is shown."),
    html: Path | None = typer.Option(None, "--html", help="With --table: also write an HTML page of the table."),
    resamples: int = typer.Option(DEFAULT_RESAMPLES, "--resamples", help="Bootstrap resamples of the intervals."),
    ci_seed: int = typer.Option(DEFAULT_SEED, "--ci-seed", help="Random seed of the bootstrap."),
    status: bool = typer.Option(False, "--status", help="Show how far each cell is and exit."),
    merge: bool = typer.Option(False, "--merge", help="Combine the --shard runs into whole cells and exit."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Price every cell and the sweep; send nothing."),
    like: Path | None = typer.Option(None, "--like", help="With --dry-run: a finished run of a similar setup."),
    latency_guess: float | None = typer.Option(None, "--latency-guess", help="With --dry-run: seconds per call."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Run a grid of configurations at once (one budget, one cache); --table prints it as a paper's ablation."""
    # Only what the command line says: a default must not override the spec file's value.
    run_flags = {name: value for name, value in run_flags.items() if _given(ctx, name)}
    data = read_spec_file(spec_file) if spec_file is not None else None
    where = str(spec_file) if spec_file is not None else "command line"
    reading = table or status or merge
    if data is None and not grid and "out" in run_flags:
        # `sweep --out DIR --table` (or a resume with only sweep-wide flags) means the sweep already
        # in DIR, not a new one-cell grid: read the spec it recorded.
        recorded = recorded_spec(Path(run_flags["out"]))
        if recorded is not None and (reading or set(run_flags) <= set(SWEEP_WIDE)):
            data, where = recorded, str(Path(run_flags["out"]) / SPEC_FILE)
        elif reading:
            raise ConfigError(
                f"{run_flags['out']} holds no sweep ({SPEC_FILE} is missing); give the spec or --grid it was run with"
            )
    spec = build_spec(data, run_flags, grid, baseline, where=where)
    modes = [
        name
        for name, on in (("--table", table), ("--status", status), ("--merge", merge), ("--dry-run", dry_run))
        if on
    ]
    if len(modes) > 1:
        raise ConfigError(f"{' and '.join(modes)} do not combine; give one")
    allowed = TABLE_FORMATS if table else ("table", "json")
    if fmt not in allowed:
        raise ConfigError(
            f"--format must be one of {', '.join(allowed)}{' with ' + modes[0] if modes else ''}, got {fmt!r}"
        )
    if (like is not None or latency_guess is not None) and not dry_run:
        raise ConfigError("--like and --latency-guess only go with --dry-run")
    if html is not None and not table:
        raise ConfigError("--html goes with --table")
    out = Console(highlight=False, width=None if Console().is_terminal else _TABLE_WIDTH)
    if table:
        _print_table(spec, fmt, metrics, delta, Bootstrap(resamples, ci_seed), html, out)
    elif status:
        from mapgpt_cli.sweep.status import render_status, status_json, sweep_status

        statuses = sweep_status(spec)
        _emit(out, status_json(statuses) if fmt == "json" else render_status(statuses))
    elif merge:
        from mapgpt_cli.sweep.merging import merge_sweep

        for merged in merge_sweep(spec):
            typer.echo(f"{merged.cell.run_dir}: {merged.episodes} episodes from {merged.shards} shards")
    elif dry_run:
        from mapgpt_cli.sweep.estimate import estimate_sweep, render_sweep_estimate, sweep_estimate_json

        estimate = estimate_sweep(spec, like=like, latency_guess_s=latency_guess)
        _emit(out, sweep_estimate_json(estimate) if fmt == "json" else render_sweep_estimate(estimate))
    else:
        _run(spec, quiet)


def _emit(out: Console, output: Any) -> None:
    if isinstance(output, str):
        typer.echo(output, nl=False)
    else:
        out.print(output)


def _print_table(
    spec: SweepSpec, fmt: str, metrics: str, delta: str, bootstrap: Bootstrap, html: Path | None, out: Console
) -> None:
    from mapgpt_cli.sweep.table import SweepCellRun, build_sweep_table, render_sweep

    cells = spec.cells()
    base = spec.baseline_cell(cells)
    runs = [SweepCellRun(c.name, c.values, c.run_dir) for c in cells]
    built = build_sweep_table(
        runs,
        baseline=base.name if base else None,
        metrics=[m.strip() for m in metrics.split(",") if m.strip()],
        bootstrap=bootstrap,
        data_dir=cells[0].config.data_dir if cells else None,
        delta=delta,
    )
    _emit(out, render_sweep(built, fmt))
    if html is not None:
        from mapgpt_cli.report.html import write_report
        from mapgpt_cli.sweep.page import build_sweep_report

        page = build_sweep_report(built, html, title=f"mapgpt sweep: {spec.out}")
        size = write_report(page, html)
        typer.echo(f"wrote {html} ({size / 1e3:.0f} kB, {page.runs} cells)", err=True)


def _run(spec: SweepSpec, quiet: bool) -> None:
    from mapgpt_cli.sweep.scheduling import execute_sweep

    console = Console(stderr=True)
    progress = None
    if not quiet and console.is_terminal:
        progress = counting_bar(console, "sweep")
    task: list[Any] = []
    done: list[int] = []

    def on_start(cells: list[SweepCell], counters: list[RunProgress]) -> None:
        done[:] = [0] * len(cells)
        if progress is not None:
            task.append(progress.add_task("sweep", total=sum(c.total for c in counters), stats=""))

    def on_episode(index: int, line: EpisodeRecord, p: RunProgress) -> None:
        done[index] = p.done
        if progress is not None and task:
            progress.update(task[0], completed=sum(done), stats=f"cells {min(done)}..{max(done)} done")

    try:
        if progress is not None:
            with progress:
                result = execute_sweep(spec, on_start=on_start, on_episode=on_episode)
        else:
            result = execute_sweep(spec, on_start=on_start, on_episode=on_episode)
    except KeyboardInterrupt:
        typer.secho(
            f"interrupted: finished episodes are saved in the cells under {spec.out}; run the same command to resume",
            err=True,
            fg="yellow",
        )
        raise typer.Exit(130) from None
    from mapgpt_cli.sweep.status import render_status, sweep_status

    Console(highlight=False, width=None if console.is_terminal else _TABLE_WIDTH).print(
        render_status(sweep_status(spec))
    )
    skipped = sum(c.progress.skipped for c in result.cells)
    notes = [f"sweep directory: {spec.out} ({len(result.cells)} cells)"]
    if skipped:
        notes.append(f"resumed: {skipped} episodes were already finished")
    if result.shared_answers:
        notes.append(f"{result.shared_answers} requests asked by several cells at once were sent once")
    if result.stopped_by_cost_limit:
        notes.append("stopped starting episodes at the cost limit; the same command continues")
    notes.append("next: the same command with --table (add --format latex for a paper)")
    for note in notes:
        console.print(note, soft_wrap=True, markup=False, highlight=False)


def register(app: typer.Typer) -> None:
    app.command("sweep")(sweep_command)
