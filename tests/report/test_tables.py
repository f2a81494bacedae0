"""The rich score table: every number whole at 80, 100 and 120 columns, several runs side by side."""

from __future__ import annotations

import re

import pytest
from rich.console import Console

from mapgpt_cli.eval.metrics import EpisodeMetrics
from mapgpt_cli.eval.submission import ScoreReport
from mapgpt_cli.eval.summary import summarize
from mapgpt_cli.report.tables import COLUMNS, render_table


def _metrics(k: int, nav_error_m: float) -> EpisodeMetrics:
    return EpisodeMetrics(
        instr_id=f"{k}_0",
        scan="scanA" if k % 2 else "scanB",
        dataset="reverie",
        nav_error=nav_error_m,
        oracle_error=nav_error_m / 2,
        success=int(nav_error_m < 3),
        oracle_success=1,
        spl=0.5 if nav_error_m < 3 else 0.0,
        trajectory_length=12.345 + k,
        shortest_path_length=9.0,
        steps=7,
        ndtw=0.3333,
        sdtw=0.1,
        cls=0.4,
        backtracked=bool(k % 2),
        backtrack_corrected=True if k % 2 else None,
        final_viewpoint="a",
    )


def _report(name: str, errors: list[float]) -> ScoreReport:
    metrics = tuple(_metrics(k, e) for k, e in enumerate(errors))
    return ScoreReport(
        name=name,
        dataset="reverie",
        split="val_unseen",
        reverie_spl="annotated",
        metrics=metrics,
        summary=summarize(metrics),
    )


REPORTS = [
    _report("heuristic-reverie-val_unseen-2026-12-16", [1.0, 12.5, 100.25, 2.0]),
    _report("random[3]", [8.123, 9.5, 10.0]),
    _report("oracle", [0.0, 0.0, 0.0, 0.0, 0.0]),
]


def _shown(width: int, by: str | None = None) -> str:
    console = Console(width=width, record=True, color_system=None)
    console.print(render_table(REPORTS, by))
    return console.export_text()


@pytest.mark.parametrize("width", [80, 100, 120])
@pytest.mark.parametrize("by", [None, "scan"])
def test_no_number_is_cut_and_no_line_is_wider_than_the_terminal(width: int, by: str | None) -> None:
    text = _shown(width, by)
    assert "…" not in text
    assert max(len(line) for line in text.splitlines()) <= width
    table = render_table(REPORTS, by)
    tokens = set(re.findall(r"[\w.%\[\]-]+|-", text))
    for row in table.cells:
        assert set(row) <= tokens  # every cell whole, somewhere in the output
    for _, header, _ in COLUMNS:
        assert header in text
    # A long run name wraps inside its column: its pieces, read in order, spell it.
    lines = [line for line in text.splitlines() if line.startswith("│")]
    first_cells = "".join(line.split("│")[1].strip() for line in lines)
    assert "heuristic-reverie-val_unseen-2026-12-16" in first_cells
    assert "random[3]" in text  # read as text, not as markup


def test_wide_terminal_keeps_one_table_and_narrow_ones_fold() -> None:
    assert len(render_table(REPORTS).tables(250)) == 1
    narrow = render_table(REPORTS).tables(80)
    assert len(narrow) >= 2
    shown = [table.columns[1].header for table in narrow[1:]]
    assert all(header != "episodes" for header in shown)  # each column in exactly one table
    headers = [c.header for table in narrow for c in table.columns[1:]]
    assert headers == [header for _, header, _ in COLUMNS]
