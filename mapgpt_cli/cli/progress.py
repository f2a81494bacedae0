"""The progress bar of the long commands (`run`, `views render`, `views caption`): one layout for all."""

from __future__ import annotations

from collections.abc import Callable

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    Task,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text


class LiveTextColumn(ProgressColumn):
    """Text read afresh at every refresh (e.g. how long the model server has been thinking)."""

    def __init__(self, text: Callable[[], str]) -> None:
        super().__init__()
        self._text = text

    def render(self, task: Task) -> Text:
        return Text(self._text(), style="dim")


def counting_bar(
    console: Console, title: str, *, extra: str = "stats", live: Callable[[], str] | None = None
) -> Progress:
    """Title, bar, done/total, the task's `extra` field (a live figure), `live` text, elapsed and remaining time."""
    columns: list[ProgressColumn] = [
        TextColumn(f"[bold]{title}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn(f"{{task.fields[{extra}]}}"),
    ]
    if live is not None:
        columns.append(LiveTextColumn(live))
    return Progress(*columns, TimeElapsedColumn(), TimeRemainingColumn(), console=console, transient=False)


def waiting_text(pending: tuple[int, float], *, after_s: float = 5.0) -> str:
    """`waiting for 2 replies (oldest 47 s)` once a reply takes longer than `after_s`, else nothing."""
    count, oldest_s = pending
    if not count or oldest_s < after_s:
        return ""
    return f"waiting for {count} repl{'y' if count == 1 else 'ies'} (oldest {oldest_s:.0f} s)"
