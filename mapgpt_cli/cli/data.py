"""`mapgpt data check` and `mapgpt data download`: inventory and fetch the data folder."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TaskID, TextColumn, TimeElapsedColumn
from rich.table import Table

from mapgpt_cli.cli.options import DataDirOption, QuietOption
from mapgpt_cli.data.check import DataReport, SplitReport, check_data
from mapgpt_cli.data.checksums import load_manifest
from mapgpt_cli.data.download import DownloadReport, download_data
from mapgpt_cli.data.paths import resolve_data_dir
from mapgpt_cli.data.sources import GROUPS, MIRROR_ENV, parse_selection, plan_download, resolve_mirror
from mapgpt_cli.data.transfer import ProgressEvent
from mapgpt_cli.errors import ConfigError, DataError

data_app = typer.Typer(
    name="data",
    help="Check the data folder, or download the public connectivity graphs and R2R / REVERIE annotations.",
    no_args_is_help=True,
)


# -- check ---------------------------------------------------------------------------


def _split_status(report: SplitReport) -> str:
    if not report.present:
        return "[dim]absent[/dim]"
    if not report.readable:
        return "[red]corrupt[/red]"
    notes = []
    if report.missing_graphs:
        notes.append(f"{len(report.missing_graphs)} scan(s) lack graphs")
    if report.missing_bbox:
        notes.append(f"{len(report.missing_bbox)} scan(s) lack objects")
    return f"[red]{'; '.join(notes)}[/red]" if notes else "[green]ok[/green]"


def _print_check(console: Console, report: DataReport) -> None:
    table = Table(title=f"Data folder {report.data_dir}", title_justify="left")
    for name, justify in (
        ("dataset", "left"),
        ("split", "left"),
        ("paths", "right"),
        ("instructions", "right"),
        ("scans", "right"),
        ("status", "left"),
    ):
        table.add_column(name, justify=justify)  # type: ignore[arg-type]
    for s in report.splits:
        numbers = (
            (str(s.paths), str(s.instructions), str(len(s.scans))) if s.present and s.readable else ("-", "-", "-")
        )
        table.add_row(s.dataset, s.split, *numbers, _split_status(s))
    console.print(table)
    scans = report.scans
    of_listed = f" of {len(scans.listed)} listed in scans.txt" if scans.listed else ""
    console.print(
        f"connectivity graphs: {len(scans.graphs)}{of_listed}; REVERIE object files: {len(scans.bbox)}", soft_wrap=True
    )
    for finding in report.problems:
        console.print(f"[red]problem:[/red] {finding.path} {finding.message}", highlight=False, soft_wrap=True)
    for finding in report.warnings:
        console.print(f"[yellow]warning:[/yellow] {finding.path} {finding.message}", highlight=False, soft_wrap=True)
    if report.ok:
        console.print("[green]data folder OK[/green]")


@data_app.command("check")
def check_command(
    data_dir: Path | None = DataDirOption,
    fmt: str = typer.Option("table", "--format", help="table or json."),
    strict: bool = typer.Option(
        False, "--strict", help="Also require every published file, with its published checksum."
    ),
) -> None:
    """Count episodes and instructions per split, check graphs and object files per scan; exit 1 on a problem.

    A problem is a corrupt or unreadable file, a split whose scans lack a connectivity graph
    (or, for REVERIE, an object file), or a folder without any annotation file. Absent splits
    are only listed; with --strict every file of the published layout must be there unchanged.
    """
    if fmt not in ("table", "json"):
        raise ConfigError(f"--format must be table or json, got {fmt!r}")
    report = check_data(resolve_data_dir(data_dir), strict=strict)
    if fmt == "json":
        typer.echo(json.dumps(report.to_dict(), indent=2))
    else:
        _print_check(Console(), report)
    if not report.ok:
        first = report.problems[0]
        more = f" (and {len(report.problems) - 1} more)" if len(report.problems) > 1 else ""
        raise DataError(f"{report.data_dir}: {first.path} {first.message}{more}")


# -- download ------------------------------------------------------------------------


class _RichProgress:
    """Turns download events into one overall bar (files) and one bar for the current file."""

    def __init__(self, progress: Progress, total_files: int) -> None:
        self.progress = progress
        self.overall: TaskID = progress.add_task("files", total=total_files, detail="")
        self.current: TaskID = progress.add_task("", total=None, detail="")

    @staticmethod
    def _detail(event: ProgressEvent) -> str:
        if event.unit == "B":
            total = f"/{event.total / 1e6:.1f}" if event.total else ""
            return f"{event.completed / 1e6:.1f}{total} MB"
        return f"{event.completed}/{event.total} {event.unit}"

    def __call__(self, event: ProgressEvent) -> None:
        if event.kind == "finish":
            self.progress.advance(self.overall)  # failures are listed once the bars are gone
            return
        self.progress.update(
            self.current,
            description=event.rel_path,
            completed=event.completed,
            total=event.total,
            detail=self._detail(event),
        )


def _print_download(console: Console, report: DownloadReport) -> None:
    counts = {status: len(report.with_status(status)) for status in ("downloaded", "resumed", "skipped", "failed")}
    summary = ", ".join(f"{n} {status}" for status, n in counts.items() if n) or "nothing to do"
    source = report.mirror or "upstream sources"
    console.print(
        f"{report.dest}: {summary} ({report.bytes_fetched / 1e6:.1f} MB fetched from {source})",
        highlight=False,
        soft_wrap=True,
    )
    for outcome in report.failed[:10]:
        console.print(f"[red]failed:[/red] {outcome.rel_path}: {outcome.message}", highlight=False, soft_wrap=True)
    if report.ok:
        console.print(f"check it with: mapgpt data check --data-dir {report.dest}", highlight=False, soft_wrap=True)


@data_app.command("download")
def download_command(
    dest: Path | None = typer.Option(
        None, "--dest", help="Data folder to fill (default: $MAPGPT_DATA, else the per-user data folder)."
    ),
    mirror: str | None = typer.Option(
        None,
        "--mirror",
        help=f"Base URL of a mirror holding Matterport3DSimulator/ and REVERIE/ in the upstream layout (default: ${MIRROR_ENV}, else upstream).",
    ),
    only: str | None = typer.Option(
        None,
        "--only",
        help=f"Comma-separated subset of {', '.join(GROUPS)} (default: all); reverie, reverie-v2 and bbox bring the graphs and object files they need.",
    ),
    scans: str | None = typer.Option(
        None, "--scans", help="Comma-separated scan ids: fetch graphs and object files of these scans only."
    ),
    workers: int = typer.Option(8, "--workers", help="Parallel requests for the per-viewpoint REVERIE object files."),
    quiet: bool = QuietOption,
) -> None:
    """Fetch the public data files, verify each against its published sha256, resume interrupted transfers."""
    if workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {workers}")
    target = resolve_data_dir(dest, must_exist=False)
    groups, scan_ids = parse_selection(only), parse_selection(scans)
    resolve_mirror(mirror)  # a bad --mirror fails before any progress output
    total_files = len(plan_download(load_manifest(), groups, scan_ids))
    console = Console(stderr=True)
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[detail]}"),
        TimeElapsedColumn(),
        console=console,
        disable=quiet or not console.is_terminal,
        transient=True,
    ) as progress:
        report = download_data(
            target,
            only=groups,
            scans=scan_ids,
            mirror=mirror,
            progress=_RichProgress(progress, total_files),
            workers=workers,
        )
    _print_download(Console(), report)
    if not report.ok:
        raise DataError(report.failure_message())


def register(app: typer.Typer) -> None:
    """Add the `data` command group."""
    app.add_typer(data_app, name="data")
