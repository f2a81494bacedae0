"""A sweep's progress per cell (`--status`, and after a sweep) and its dry-run prices (`--dry-run`)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

from rich.console import Group
from rich.table import Table
from rich.text import Text

from mapgpt_cli.report.dry_run_table import _duration
from mapgpt_cli.runs.dry_run import Range
from mapgpt_cli.sweep.estimate import SweepEstimate
from mapgpt_cli.sweep.merging import CellStatus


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


def _three(rng: Range, fmt: str) -> list[str]:
    return [fmt.format(v) for v in (rng.low, rng.expected, rng.high)]


def render_sweep_estimate(estimate: SweepEstimate) -> Group:
    """Per cell and in total: calls (expected) and cost low / expected / high; the sweep's wall time."""
    cells = estimate.cells
    axes = [key for key, _ in cells[0].cell.values] if cells else []
    table = Table()
    for key in axes:
        table.add_column(key)
    for header in ("episodes", "calls", "cost low", "cost expected", "cost high"):
        table.add_column(header, justify="right")
    for c in cells:
        lead = [Text(v) for _, v in c.cell.values]
        if c.estimate is None:
            table.add_row(*lead, "-", "0", "no model: $0.00", "", "")
            continue
        e = c.estimate
        table.add_row(*lead, str(e.episodes), f"{e.calls.expected:,.0f}", *_three(e.cost_usd, "${:,.2f}"))
    table.add_row(
        *([Text("total", style="bold")] + [Text("")] * (len(axes) - 1) if axes else []),
        str(sum(c.estimate.episodes for c in cells if c.estimate)),
        f"{estimate.calls.expected:,.0f}",
        *_three(estimate.cost_usd, "${:,.2f}"),
        end_section=True,
    )
    wall = estimate.wall_time_s
    notes = sorted({note for c in cells if c.estimate for note in c.estimate.notes})
    lines = [
        f"dry run of {len(cells)} cells; nothing was sent or written",
        f"wall time of the sweep at {estimate.max_connections} connections: "
        f"{_duration(wall.low)} / {_duration(wall.expected)} / {_duration(wall.high)} (low / expected / high)",
        *(f"note: {note}" for note in notes),
    ]
    return Group(Text(lines[0]), table, *(Text(line) for line in lines[1:]))


def sweep_estimate_json(estimate: SweepEstimate) -> str:
    """The `--dry-run --format json` text: every cell's estimate and the totals."""
    payload: dict[str, Any] = {
        "cells": [
            {
                "name": c.cell.name,
                "values": dict(c.cell.values),
                "estimate": c.estimate.as_dict() if c.estimate else None,
            }
            for c in estimate.cells
        ],
        "total": {
            "calls": estimate.calls.as_dict(1),
            "input_tokens": estimate.input_tokens.as_dict(0),
            "output_tokens": estimate.output_tokens.as_dict(0),
            "cost_usd": estimate.cost_usd.as_dict(4),
            "wall_time_s": estimate.wall_time_s.as_dict(1),
        },
        "max_connections": estimate.max_connections,
    }
    return json.dumps(payload, indent=2) + "\n"
