"""Render a dry-run estimate as a rich table or JSON (renderables and strings, no printing)."""

from __future__ import annotations

import json

from rich.console import Group
from rich.table import Table
from rich.text import Text

from mapgpt_cli.runs.dry_run import Estimate, Range

FORMATS = ("table", "json")


def _duration(seconds: float) -> str:
    minutes, secs = divmod(round(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}h{minutes:02d}m" if hours else (f"{minutes}m{secs:02d}s" if minutes else f"{secs}s")


def _row(table: Table, name: str, rng: Range, fmt: str) -> None:
    table.add_row(name, *(fmt.format(v) for v in (rng.low, rng.expected, rng.high)))


def render_estimate(estimate: Estimate) -> Group:
    """The estimate as a table (low / expected / high) followed by how it was reached."""
    heading = Text(f"dry run: {estimate.episodes} episodes on {estimate.model}; nothing was sent or written")
    table = Table()
    table.add_column("")
    for column in ("low", "expected", "high"):
        table.add_column(column, justify="right")
    _row(table, "calls", estimate.calls, "{:,.0f}")
    _row(table, "steps per episode", estimate.steps_per_episode, "{:.1f}")
    _row(table, "input tokens", estimate.input_tokens, "{:,.0f}")
    _row(table, "  of which cached", estimate.cached_input_tokens, "{:,.0f}")
    _row(table, "output tokens", estimate.output_tokens, "{:,.0f}")
    _row(table, "cost (USD)", estimate.cost_usd, "${:,.2f}")
    table.add_row(
        "wall time",
        *(_duration(v) for v in (estimate.wall_time_s.low, estimate.wall_time_s.expected, estimate.wall_time_s.high)),
    )
    lines = [
        f"tokens: {estimate.tokenizer}; steps and output tokens from {estimate.source}; "
        f"wall time at {estimate.max_connections} connections and {estimate.latency_s:g} s a call",
        "high cost assumes no prompt-cache hit; low and high bound the prompt growth by two extreme walks",
        *(f"note: {note}" for note in estimate.notes),
    ]
    return Group(heading, table, *(Text(line) for line in lines))


def estimate_json(estimate: Estimate) -> str:
    """The `--format json` text."""
    return json.dumps(estimate.as_dict(), indent=2)
