"""Render score reports as a rich table, markdown, CSV or JSON (strings / renderables, no printing).

Several reports go side by side, one row each (and one row per group with `by="scan"`).
Summary values keep the units of `mapgpt_cli.eval.summary`: NE and TL in metres, rates in percent.
The rich table never cuts a number: on a narrow terminal the metric columns fold into further
tables below the first (each repeating the run column) and long run names wrap.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any

from rich.cells import cell_len
from rich.console import Console, ConsoleOptions, RenderResult
from rich.table import Table

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.eval.stats import CI_KEYS, Bootstrap, Interval, bootstrap_intervals
from mapgpt_cli.eval.submission import ScoreReport
from mapgpt_cli.eval.summary import GROUNDING_KEYS, SUMMARY_KEYS, group_metrics
from mapgpt_cli.report.table_model import (
    Cell,
    Column,
    TableModel,
    cell_text,
    data_model,
    markdown_lines,
    to_csv,
    to_rich,
)

FORMATS = ("table", "json", "csv", "markdown")

# (summary key, column header, digits)
COLUMNS: tuple[tuple[str, str, int], ...] = (
    ("episodes", "episodes", 0),
    ("ne", "NE↓", 2),
    ("osr", "OSR↑", 2),
    ("sr", "SR↑", 2),
    ("spl", "SPL↑", 2),
    ("ndtw", "nDTW↑", 2),
    ("sdtw", "sDTW↑", 2),
    ("cls", "CLS↑", 2),
    ("tl", "TL", 2),
    ("steps", "steps", 2),
    ("backtrack_ratio", "backtrack%", 2),
    ("backtrack_corrected_ratio", "corrected%", 2),
)
# REVERIE remote grounding, shown when a report has it (a --grounding run, a submission with predObjId).
GROUNDING_COLUMNS: tuple[tuple[str, str, int], ...] = (("rgs", "RGS↑", 2), ("rgspl", "RGSPL↑", 2))


def has_grounding(reports: Sequence[ScoreReport]) -> bool:
    """Whether any of the reports carries RGS / RGSPL."""
    return any("rgs" in report.summary for report in reports)


def columns_for(reports: Sequence[ScoreReport]) -> tuple[tuple[str, str, int], ...]:
    """COLUMNS, with the grounding columns after them when any report grounds."""
    return COLUMNS + GROUNDING_COLUMNS if has_grounding(reports) else COLUMNS


CI_DIGITS = 1  # with intervals a cell reads "47.7 [41.2, 54.2]": one decimal keeps the table readable


Row = tuple[ScoreReport, str | None, dict[str, Any], dict[str, Interval]]


def _rows(reports: Sequence[ScoreReport], by: str | None, ci: Bootstrap | None = None) -> list[Row]:
    """(report, group or None for the whole run, summary, intervals) in display order; no intervals without ci."""

    def intervals(metrics: Sequence[Any]) -> dict[str, Interval]:
        if ci is None or not metrics:
            return {}
        return bootstrap_intervals(metrics, ci)

    rows: list[Row] = []
    for report in reports:
        rows.append((report, None, report.summary, intervals(report.metrics)))
        if by:
            groups = group_metrics(report.metrics, by)
            rows.extend((report, group, summary, intervals(groups[group])) for group, summary in report.by(by).items())
    return rows


def _cell(value: Any, digits: int, interval: Interval | None = None) -> Cell:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return Cell("-")
    if interval is not None:
        lo, hi = interval
        return Cell(f"{value:.{CI_DIGITS}f}", f"[{lo:.{CI_DIGITS}f}, {hi:.{CI_DIGITS}f}]")
    return Cell(f"{value:.{digits}f}" if digits else str(int(value)))


def _cells(
    summary: Mapping[str, Any], intervals: Mapping[str, Interval], columns: Sequence[tuple[str, str, int]] = COLUMNS
) -> list[Cell]:
    return [_cell(summary.get(key), digits, intervals.get(key)) for key, _, digits in columns]


def score_cells(reports: Sequence[ScoreReport], ci: Bootstrap | None = None) -> list[tuple[str, list[str]]]:
    """(run name, the `columns_for` cells as text) per report, as the table and markdown show them."""
    columns = columns_for(reports)
    return [
        (report.name, [cell_text(c) for c in _cells(summary, intervals, columns)])
        for report, _, summary, intervals in _rows(reports, None, ci)
    ]


def score_model(reports: Sequence[ScoreReport], by: str | None = None, ci: Bootstrap | None = None) -> TableModel:
    """The score table: run (and group) columns, then `columns_for`; with `by`, a rule under each run's own row."""
    rows = _rows(reports, by, ci)
    metrics = columns_for(reports)
    columns = [Column("run", align="left", fold=True, str_header=True)]
    columns += [Column(by, align="left", no_wrap=True, str_header=True)] if by else []
    columns += [Column(header, highlight=True, no_wrap=True, str_header=True) for _, header, _ in metrics]
    return TableModel(
        tuple(columns),
        tuple(
            (Cell(report.name), *([Cell(group or "all")] if by else []), *_cells(summary, intervals, metrics))
            for report, group, summary, intervals in rows
        ),
        title=_title(reports, ci),
        sections=frozenset(k for k, (_, group, _, _) in enumerate(rows) if by and group is None),
    )


# Rich's default box with (0, 1) padding: each column costs its content plus 3 cells, the table 1 more.
_COLUMN_OVERHEAD = 3
_RUN_MIN_WIDTH = 10  # a run name wraps rather than pushing metrics off screen


class ScoreTable:
    """The score rows as one rich table, folded into several when the console is too narrow."""

    def __init__(self, reports: Sequence[ScoreReport], by: str | None = None, ci: Bootstrap | None = None) -> None:
        self.model = score_model(reports, by, ci)
        self.by = by
        self.lead = 1 + bool(by)  # the run (and group) columns every folded table repeats

    @property
    def title(self) -> str | None:
        return self.model.title

    @property
    def row_count(self) -> int:
        return len(self.model.rows)

    @property
    def cells(self) -> list[list[str]]:
        """Each row's metric cells (`columns_for`) as text."""
        return [[cell_text(c) for c in row[self.lead :]] for row in self.model.rows]

    def _width(self, column: int) -> int:
        """The widest text of a column of the model (its header included)."""
        texts = [self.model.columns[column].header] + [cell_text(row[column]) for row in self.model.rows]
        return max(cell_len(text) for text in texts)

    def tables(self, max_width: int) -> list[Table]:
        """Tables that together hold every column, each at most `max_width` cells wide where possible."""
        group_width = self._width(1) + _COLUMN_OVERHEAD if self.by else 0
        longest_name = max([3] + [cell_len(cell_text(row[0])) for row in self.model.rows])
        run_width = min(longest_name, max(_RUN_MIN_WIDTH, max_width // 4))
        room = max_width - 1 - group_width - (run_width + _COLUMN_OVERHEAD)
        metric_count = len(self.model.columns) - self.lead
        widths = [self._width(self.lead + column) + _COLUMN_OVERHEAD for column in range(metric_count)]
        chunks = _pack(widths, room)
        # As many tables, but as even as they can be: no lone column in the last one.
        even = max(max(widths), -(-sum(widths) // len(chunks)))
        while even < room and len(_pack(widths, even)) > len(chunks):
            even += 1
        chunks = _pack(widths, min(even, max(room, 1)))
        return [self._table(chunk, run_width, first=k == 0) for k, chunk in enumerate(chunks)]

    def _table(self, columns: list[int], run_width: int, *, first: bool) -> Table:
        keep = list(range(self.lead)) + [self.lead + c for c in columns]
        model = self.model
        shown = [replace(model.columns[0], max_width=run_width), *model.columns[1 : self.lead]]
        shown += [replace(model.columns[k], min_width=self._width(k)) for k in keep[self.lead :]]
        part = TableModel(
            tuple(shown),
            tuple(tuple(row[k] for k in keep) for row in model.rows),
            title=model.title if first else None,
            sections=model.sections,
        )
        return to_rich(part)

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        yield from self.tables(options.max_width)


def _pack(widths: list[int], room: int) -> list[list[int]]:
    """Column indices in order, cut into runs whose widths add up to at most `room` (at least one each)."""
    chunks: list[list[int]] = [[]]
    used = 0
    for column, need in enumerate(widths):
        if chunks[-1] and used + need > room:
            chunks.append([])
            used = 0
        chunks[-1].append(column)
        used += need
    return chunks


def render_table(reports: Sequence[ScoreReport], by: str | None = None, ci: Bootstrap | None = None) -> ScoreTable:
    """A rich renderable: one row per report (and per group), the benchmark columns, folded to fit the width."""
    return ScoreTable(reports, by, ci)


def _title(reports: Sequence[ScoreReport], ci: Bootstrap | None = None) -> str:
    sets = sorted({f"{r.dataset} {r.split}" for r in reports})
    interval = f"; [95 % bootstrap interval, {ci.resamples:,} resamples, seed {ci.seed}]" if ci else ""
    return f"{' / '.join(sets)} (NE, TL in m; rates in %{interval})"


def render_markdown(reports: Sequence[ScoreReport], by: str | None = None, ci: Bootstrap | None = None) -> str:
    """A GitHub-flavoured markdown table with the same rows and columns as the rich table."""
    return "\n".join(markdown_lines(score_model(reports, by, ci))) + "\n"


def _csv_keys(ci: Bootstrap | None, grounding: bool = False) -> list[str]:
    """Summary keys, each interval metric followed by its `<key>_ci_lo`, `<key>_ci_hi` columns under --ci."""
    keys: list[str] = []
    for key in SUMMARY_KEYS + (GROUNDING_KEYS if grounding else ()):
        keys.append(key)
        if ci is not None and key in CI_KEYS + GROUNDING_KEYS:
            keys += [f"{key}_ci_lo", f"{key}_ci_hi"]
    return keys


def _with_intervals(summary: Mapping[str, Any], intervals: Mapping[str, Interval]) -> dict[str, Any]:
    """The summary with `"<key>_ci": [lo, hi]` after each metric that has an interval."""
    out: dict[str, Any] = {}
    for key, value in summary.items():
        out[key] = value
        if key in intervals:
            out[f"{key}_ci"] = list(intervals[key])
    return out


def render_csv(reports: Sequence[ScoreReport], by: str | None = None, ci: Bootstrap | None = None) -> str:
    """One CSV row per report (and per group), full-precision summary values under their summary keys."""
    keys = _csv_keys(ci, has_grounding(reports))
    rows = []
    for report, group, summary, intervals in _rows(reports, by, ci):
        lead = [report.name, report.dataset, report.split] + ([group or "all"] if by else [])
        flat = dict(summary)
        for key, (lo, hi) in intervals.items():
            flat[f"{key}_ci_lo"], flat[f"{key}_ci_hi"] = lo, hi
        rows.append(lead + [flat.get(key) for key in keys])
    return to_csv(data_model(["name", "dataset", "split"] + ([by] if by else []) + keys, rows))


def report_dict(report: ScoreReport, by: str | None = None, ci: Bootstrap | None = None) -> dict[str, Any]:
    """The JSON object of one report: name, split, summary, optional breakdown, id lists and every episode."""
    rows = _rows([report], by, ci)
    data: dict[str, Any] = {
        "name": report.name,
        "dataset": report.dataset,
        "split": report.split,
        "reverie_spl": report.reverie_spl,
        "summary": _with_intervals(report.summary, rows[0][3]),
    }
    if ci is not None:
        data["ci"] = {
            "confidence": 0.95,
            "method": "percentile bootstrap over episodes",
            "resamples": ci.resamples,
            "seed": ci.seed,
        }
    if by:
        data[f"by_{by}"] = {
            str(group): _with_intervals(summary, intervals) for _, group, summary, intervals in rows[1:]
        }
    data["missing_ids"] = list(report.missing_ids)
    data["unknown_ids"] = list(report.unknown_ids)
    data["duplicate_ids"] = list(report.duplicate_ids)
    if report.usage is not None:
        data["usage"] = report.usage
    data["episodes"] = [m.as_dict() for m in report.metrics]
    return data


def _finite(value: Any) -> Any:
    """JSON has no infinity: an unreachable goal's distance is written as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


def render_json(reports: Sequence[ScoreReport], by: str | None = None, ci: Bootstrap | None = None) -> str:
    """One report: its object; several: a list of objects, each with its "name"."""
    objects = [_finite(report_dict(r, by, ci)) for r in reports]
    return json.dumps(objects[0] if len(objects) == 1 else objects, indent=2, allow_nan=False) + "\n"


def render(
    reports: Sequence[ScoreReport], fmt: str = "table", by: str | None = None, ci: Bootstrap | None = None
) -> ScoreTable | str:
    """Dispatch on the --format value; `ci` adds bootstrap intervals."""
    if not reports:
        raise ConfigError("nothing to render: no score report was given")
    renderers: dict[str, Callable[[Sequence[ScoreReport], str | None, Bootstrap | None], ScoreTable | str]] = {
        "table": render_table,
        "json": render_json,
        "csv": render_csv,
        "markdown": render_markdown,
    }
    if fmt not in renderers:
        raise ConfigError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    return renderers[fmt](reports, by, ci)
