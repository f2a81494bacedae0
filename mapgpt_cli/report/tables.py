"""Render score reports as a rich table, markdown, CSV or JSON (strings / renderables, no printing).

Several reports go side by side, one row each (and one row per group with `by="scan"`).
Summary values keep the units of `mapgpt_cli.eval.summary`: NE and TL in metres, rates in percent.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Sequence
from typing import Any

from rich.table import Table
from rich.text import Text

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.eval.submission import ScoreReport
from mapgpt_cli.eval.summary import SUMMARY_KEYS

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


def _rows(reports: Sequence[ScoreReport], by: str | None) -> list[tuple[ScoreReport, str | None, dict[str, Any]]]:
    """(report, group or None for the whole run, summary) in display order."""
    rows: list[tuple[ScoreReport, str | None, dict[str, Any]]] = []
    for report in reports:
        rows.append((report, None, report.summary))
        if by:
            rows.extend((report, group, summary) for group, summary in report.by(by).items())
    return rows


def _cell(value: Any, digits: int) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return f"{value:.{digits}f}" if digits else str(int(value))


def render_table(reports: Sequence[ScoreReport], by: str | None = None) -> Table:
    """A rich table: one row per report (and per group), the benchmark columns."""
    table = Table(title=_title(reports), title_justify="left")
    table.add_column("run")
    if by:
        table.add_column(by)
    for _, header, _ in COLUMNS:
        table.add_column(header, justify="right")
    for report, group, summary in _rows(reports, by):
        # Text, not str: a run name such as "run[2]" must not be read as rich markup.
        lead = [Text(report.name)] + ([Text(group or "all")] if by else [])
        table.add_row(
            *lead, *(_cell(summary[key], digits) for key, _, digits in COLUMNS), end_section=bool(by) and group is None
        )
    return table


def _title(reports: Sequence[ScoreReport]) -> str:
    sets = sorted({f"{r.dataset} {r.split}" for r in reports})
    return f"{' / '.join(sets)} (NE, TL in m; rates in %)"


def render_markdown(reports: Sequence[ScoreReport], by: str | None = None) -> str:
    """A GitHub-flavoured markdown table with the same rows and columns as the rich table."""
    headers = ["run"] + ([by] if by else []) + [header for _, header, _ in COLUMNS]
    lines = [
        "| " + " | ".join(headers) + " |",
        "|" + "|".join([" --- "] * (1 + bool(by)) + [" ---: "] * len(COLUMNS)) + "|",
    ]
    for report, group, summary in _rows(reports, by):
        cells = [report.name.replace("|", "\\|")] + ([group or "all"] if by else [])
        cells += [_cell(summary[key], digits) for key, _, digits in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def render_csv(reports: Sequence[ScoreReport], by: str | None = None) -> str:
    """One CSV row per report (and per group), full-precision summary values under their summary keys."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["name", "dataset", "split"] + ([by] if by else []) + list(SUMMARY_KEYS))
    for report, group, summary in _rows(reports, by):
        lead = [report.name, report.dataset, report.split] + ([group or "all"] if by else [])
        writer.writerow(lead + ["" if summary[key] is None else summary[key] for key in SUMMARY_KEYS])
    return buffer.getvalue()


def report_dict(report: ScoreReport, by: str | None = None) -> dict[str, Any]:
    """The JSON object of one report: name, split, summary, optional breakdown, id lists and every episode."""
    data: dict[str, Any] = {
        "name": report.name,
        "dataset": report.dataset,
        "split": report.split,
        "reverie_spl": report.reverie_spl,
        "summary": dict(report.summary),
    }
    if by:
        data[f"by_{by}"] = report.by(by)
    data["missing_ids"] = list(report.missing_ids)
    data["unknown_ids"] = list(report.unknown_ids)
    data["duplicate_ids"] = list(report.duplicate_ids)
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


def render_json(reports: Sequence[ScoreReport], by: str | None = None) -> str:
    """One report: its object; several: a list of objects, each with its "name"."""
    objects = [_finite(report_dict(r, by)) for r in reports]
    return json.dumps(objects[0] if len(objects) == 1 else objects, indent=2, allow_nan=False) + "\n"


def render(reports: Sequence[ScoreReport], fmt: str = "table", by: str | None = None) -> Table | str:
    """Dispatch on the --format value."""
    if not reports:
        raise ConfigError("nothing to render: no score report was given")
    renderers: dict[str, Callable[[Sequence[ScoreReport], str | None], Table | str]] = {
        "table": render_table,
        "json": render_json,
        "csv": render_csv,
        "markdown": render_markdown,
    }
    if fmt not in renderers:
        raise ConfigError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    return renderers[fmt](reports, by)
