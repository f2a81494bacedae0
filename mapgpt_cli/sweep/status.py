"""A sweep's progress per cell (`--status`, and after a sweep): read from the cells' run directories, rendered."""

from __future__ import annotations

import json
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

from rich.table import Table
from rich.text import Text

from mapgpt_cli.records import EpisodeRecord
from mapgpt_cli.runs.execute import plan_run
from mapgpt_cli.runs.store import MANIFEST, load_run
from mapgpt_cli.sweep.sweep_spec import SweepCell, SweepSpec


@dataclass(frozen=True)
class CellStatus:
    """How far one cell is: episodes selected and finished, successes among those scored, money spent."""

    cell: SweepCell
    selected: int
    finished: int
    scored: int
    successes: int
    cost_usd: float
    complete: bool  # its summary is written for the whole selection

    @property
    def sr(self) -> float | None:
        return 100.0 * self.successes / self.scored if self.scored else None


def sweep_status(spec: SweepSpec) -> list[CellStatus]:
    """Each cell's progress, read from its run directory without changing it (a sweep may be writing it)."""
    out = []
    for cell in spec.cells():
        selected = len(plan_run(cell.config).episodes)
        lines: list[EpisodeRecord] = []
        complete = False
        if (cell.run_dir / MANIFEST).is_file():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # a line being written now is not a torn line
                run = load_run(cell.run_dir)
            lines = run.episodes
            complete = bool(run.manifest.get("finished_at")) and len(lines) >= selected
        metrics = [line["metrics"] for line in lines if isinstance(line.get("metrics"), dict)]
        out.append(
            CellStatus(
                cell=cell,
                selected=selected,
                finished=len(lines),
                scored=len(metrics),
                successes=sum(1 for m in metrics if isinstance(m, dict) and m.get("success")),
                cost_usd=sum(float(line.get("cost_usd") or 0.0) for line in lines),
                complete=complete,
            )
        )
    return out


def render_status(statuses: Sequence[CellStatus]) -> Table:
    """One row per cell: its grid values, finished / selected episodes, SR so far, cost."""
    axes = [key for key, _ in statuses[0].cell.values] if statuses else []
    table = Table(title="sweep status (SR over the finished episodes)", title_justify="left")
    for key in axes:
        table.add_column(key)
    for header in ("finished", "SR↑", "cost (USD)", "state"):
        table.add_column(header, justify="right")
    for s in statuses:
        state = "done" if s.complete else ("not started" if not s.finished else "partial")
        sr = "-" if s.sr is None else f"{s.sr:.1f}"
        table.add_row(
            *(Text(v) for _, v in s.cell.values), f"{s.finished}/{s.selected}", sr, f"${s.cost_usd:.2f}", state
        )
    done = sum(s.finished for s in statuses)
    total = sum(s.selected for s in statuses)
    table.caption = (
        f"{done}/{total} episodes over {len(statuses)} cells; ${sum(s.cost_usd for s in statuses):.2f} spent"
    )
    table.caption_justify = "left"
    return table


def status_json(statuses: Sequence[CellStatus]) -> str:
    """The `--status --format json` text."""
    return (
        json.dumps(
            [
                {
                    "name": s.cell.name,
                    "values": dict(s.cell.values),
                    "run_dir": str(s.cell.run_dir),
                    "selected": s.selected,
                    "finished": s.finished,
                    "sr": s.sr,
                    "cost_usd": round(s.cost_usd, 6),
                    "complete": s.complete,
                }
                for s in statuses
            ],
            indent=2,
        )
        + "\n"
    )
