"""Render score reports as a rich table, markdown, CSV or JSON (strings / renderables, no printing).

Several reports go side by side, one row each (and one row per group with `by="scan"`).
Summary values keep the units of `mapgpt_cli.eval.summary`: NE and TL in metres, rates in percent.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from rich.table import Table
from rich.text import Text

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.eval.stats import CI_KEYS, DEFAULT_RESAMPLES, DEFAULT_SEED, Interval, bootstrap_intervals
from mapgpt_cli.eval.submission import ScoreReport
from mapgpt_cli.eval.summary import SUMMARY_KEYS, group_metrics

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


CI_DIGITS = 1  # with intervals a cell reads "47.7 [41.2, 54.2]": one decimal keeps the table readable


@dataclass(frozen=True)
class IntervalSettings:
    """`--ci`: percentile bootstrap intervals over episodes, `resamples` draws from `seed`."""

    resamples: int = DEFAULT_RESAMPLES
    seed: int = DEFAULT_SEED


Row = tuple[ScoreReport, str | None, dict[str, Any], dict[str, Interval]]


def _rows(reports: Sequence[ScoreReport], by: str | None, ci: IntervalSettings | None = None) -> list[Row]:
    """(report, group or None for the whole run, summary, intervals) in display order; no intervals without ci."""

    def intervals(metrics: Sequence[Any]) -> dict[str, Interval]:
        if ci is None or not metrics:
            return {}
        return bootstrap_intervals(metrics, resamples=ci.resamples, seed=ci.seed)

    rows: list[Row] = []
    for report in reports:
        rows.append((report, None, report.summary, intervals(report.metrics)))
        if by:
            groups = group_metrics(report.metrics, by)
            rows.extend((report, group, summary, intervals(groups[group])) for group, summary in report.by(by).items())
    return rows


def _cell(value: Any, digits: int, interval: Interval | None = None) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if interval is not None:
        lo, hi = interval
        return f"{value:.{CI_DIGITS}f} [{lo:.{CI_DIGITS}f}, {hi:.{CI_DIGITS}f}]"
    return f"{value:.{digits}f}" if digits else str(int(value))


def _cells(summary: Mapping[str, Any], intervals: Mapping[str, Interval]) -> list[str]:
    return [_cell(summary[key], digits, intervals.get(key)) for key, _, digits in COLUMNS]


def score_cells(reports: Sequence[ScoreReport], ci: IntervalSettings | None = None) -> list[tuple[str, list[str]]]:
    """(run name, the COLUMNS cells as text) per report, as the table and markdown show them."""
    return [(report.name, _cells(summary, intervals)) for report, _, summary, intervals in _rows(reports, None, ci)]


def render_table(reports: Sequence[ScoreReport], by: str | None = None, ci: IntervalSettings | None = None) -> Table:
    """A rich table: one row per report (and per group), the benchmark columns."""
    table = Table(title=_title(reports, ci), title_justify="left")
    table.add_column("run")
    if by:
        table.add_column(by)
    for _, header, _ in COLUMNS:
        table.add_column(header, justify="right")
    for report, group, summary, intervals in _rows(reports, by, ci):
        # Text, not str: a run name such as "run[2]" must not be read as rich markup.
        lead = [Text(report.name)] + ([Text(group or "all")] if by else [])
        table.add_row(*lead, *_cells(summary, intervals), end_section=bool(by) and group is None)
    return table


def _title(reports: Sequence[ScoreReport], ci: IntervalSettings | None = None) -> str:
    sets = sorted({f"{r.dataset} {r.split}" for r in reports})
    interval = f"; [95 % bootstrap interval, {ci.resamples:,} resamples, seed {ci.seed}]" if ci else ""
    return f"{' / '.join(sets)} (NE, TL in m; rates in %{interval})"


def render_markdown(reports: Sequence[ScoreReport], by: str | None = None, ci: IntervalSettings | None = None) -> str:
    """A GitHub-flavoured markdown table with the same rows and columns as the rich table."""
    headers = ["run"] + ([by] if by else []) + [header for _, header, _ in COLUMNS]
    lines = [
        "| " + " | ".join(headers) + " |",
        "|" + "|".join([" --- "] * (1 + bool(by)) + [" ---: "] * len(COLUMNS)) + "|",
    ]
    for report, group, summary, intervals in _rows(reports, by, ci):
        cells = [report.name.replace("|", "\\|")] + ([group or "all"] if by else [])
        cells += _cells(summary, intervals)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _csv_keys(ci: IntervalSettings | None) -> list[str]:
    """Summary keys, each interval metric followed by its `<key>_ci_lo`, `<key>_ci_hi` columns under --ci."""
    keys: list[str] = []
    for key in SUMMARY_KEYS:
        keys.append(key)
        if ci is not None and key in CI_KEYS:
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


def render_csv(reports: Sequence[ScoreReport], by: str | None = None, ci: IntervalSettings | None = None) -> str:
    """One CSV row per report (and per group), full-precision summary values under their summary keys."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    keys = _csv_keys(ci)
    writer.writerow(["name", "dataset", "split"] + ([by] if by else []) + keys)
    for report, group, summary, intervals in _rows(reports, by, ci):
        lead = [report.name, report.dataset, report.split] + ([group or "all"] if by else [])
        flat = dict(summary)
        for key, (lo, hi) in intervals.items():
            flat[f"{key}_ci_lo"], flat[f"{key}_ci_hi"] = lo, hi
        writer.writerow(lead + ["" if flat.get(key) is None else flat[key] for key in keys])
    return buffer.getvalue()


def report_dict(report: ScoreReport, by: str | None = None, ci: IntervalSettings | None = None) -> dict[str, Any]:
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


def render_json(reports: Sequence[ScoreReport], by: str | None = None, ci: IntervalSettings | None = None) -> str:
    """One report: its object; several: a list of objects, each with its "name"."""
    objects = [_finite(report_dict(r, by, ci)) for r in reports]
    return json.dumps(objects[0] if len(objects) == 1 else objects, indent=2, allow_nan=False) + "\n"


def render(
    reports: Sequence[ScoreReport], fmt: str = "table", by: str | None = None, ci: IntervalSettings | None = None
) -> Table | str:
    """Dispatch on the --format value; `ci` adds bootstrap intervals."""
    if not reports:
        raise ConfigError("nothing to render: no score report was given")
    renderers: dict[str, Callable[[Sequence[ScoreReport], str | None, IntervalSettings | None], Table | str]] = {
        "table": render_table,
        "json": render_json,
        "csv": render_csv,
        "markdown": render_markdown,
    }
    if fmt not in renderers:
        raise ConfigError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    return renderers[fmt](reports, by, ci)
