"""The progress bar of the long commands (`run`, `views render`, `views caption`): one layout for all."""

from __future__ import annotations

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


def counting_bar(console: Console, title: str, *, extra: str = "stats") -> Progress:
    """Title, bar, done/total, the task's `extra` field (a live figure), elapsed and remaining time."""
    return Progress(
        TextColumn(f"[bold]{title}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn(f"{{task.fields[{extra}]}}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    )
