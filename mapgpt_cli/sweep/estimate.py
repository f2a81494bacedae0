"""`mapgpt sweep --dry-run`: every cell priced by `estimate_run` (runs/dry_run.py), and the sweep's total."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mapgpt_cli.agent.registry import spec_of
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
