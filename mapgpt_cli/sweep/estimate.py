"""`mapgpt sweep --dry-run`: every cell priced by `estimate_run` (runs/dry_run.py), the sweep's total, rendered."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Group
from rich.table import Table
from rich.text import Text

from mapgpt_cli.agent.registry import spec_of
from mapgpt_cli.report.dry_run_table import _duration
from mapgpt_cli.runs.dry_run import Estimate, Range, estimate_run
from mapgpt_cli.sweep.sweep_spec import SweepCell, SweepSpec

ZERO = Range(0.0, 0.0, 0.0)


@dataclass(frozen=True)
class CellEstimate:
    """One cell's estimate; None for a cell whose agent calls no model (a baseline, the heuristic)."""

    cell: SweepCell
    estimate: Estimate | None


@dataclass(frozen=True)
class SweepEstimate:
    cells: list[CellEstimate]
    calls: Range
    input_tokens: Range
    output_tokens: Range
    cost_usd: Range
    wall_time_s: Range  # all cells at once over the sweep's connections
    max_connections: int


def estimate_sweep(spec: SweepSpec, *, like: Path | None = None, latency_guess_s: float | None = None) -> SweepEstimate:
    """Price every cell of the sweep as its own dry run would, then add them up; nothing is sent or written."""
    cells = []
    for cell in spec.cells():
        model = spec_of(cell.config.agent).needs_model
        estimate = estimate_run(cell.config, like=like, latency_guess_s=latency_guess_s) if model else None
        cells.append(CellEstimate(cell, estimate))
    priced = [c.estimate for c in cells if c.estimate is not None]

    def total(attr: str) -> Range:
        out = ZERO
        for estimate in priced:
            out = out + getattr(estimate, attr)
        return out

    # The cells share the connections: the sweep's wall time is all of their calls spread over them.
    episodes = sum(e.episodes for e in priced)
    lanes = max(1, min(spec.max_concurrency, episodes))
    wall = ZERO
    for estimate in priced:
        wall = wall + Range.apply(lambda calls, e=estimate: calls * e.latency_s / lanes, estimate.calls)
    rpm, tpm = _limits(spec)
    calls, tokens = total("calls"), total("input_tokens") + total("output_tokens")
    if rpm:
        wall = Range.apply(lambda w, c: max(w, c / rpm * 60.0), wall, calls)
    if tpm:
        wall = Range.apply(lambda w, t: max(w, t / tpm * 60.0), wall, tokens)
    return SweepEstimate(
        cells=cells,
        calls=calls,
        input_tokens=total("input_tokens"),
        output_tokens=total("output_tokens"),
        cost_usd=total("cost_usd"),
        wall_time_s=wall,
        max_connections=spec.max_concurrency,
    )


def _limits(spec: SweepSpec) -> tuple[int | None, int | None]:
    rpm = spec.fixed.get("rpm")
    tpm = spec.fixed.get("tpm")
    return (int(rpm) if rpm else None, int(tpm) if tpm else None)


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
