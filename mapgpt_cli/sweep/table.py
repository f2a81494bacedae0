"""A sweep's table as papers print an ablation: one row per cell, its grid values, then the metrics.

Each cell's run directory is scored as `mapgpt score --ci` scores it (runs/scoring.py, then
eval/stats.bootstrap_intervals), and compared with the baseline cell as `mapgpt compare` compares
two runs (report/compare.compare_reports: paired bootstrap of every metric, exact McNemar on
success), so the numbers here are theirs. Renderers return a rich table or a string
(markdown, CSV, JSON, LaTeX with booktabs and the best value of each metric in bold).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.table import Table

from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.eval.stats import CI_KEYS, DEFAULT_BOOTSTRAP, Bootstrap, Interval, bootstrap_intervals
from mapgpt_cli.eval.submission import ScoreReport
from mapgpt_cli.eval.summary import GROUNDING_KEYS
from mapgpt_cli.report.compare import LABELS, NamedComparison, compare_dict, compare_reports, format_p
from mapgpt_cli.report.table_model import (
    Cell,
    Column,
    TableModel,
    cell_text,
    data_model,
    markdown_lines,
    tex,
    to_csv,
    to_latex,
    to_rich,
)
from mapgpt_cli.report.tables import CI_DIGITS
from mapgpt_cli.runs.scoring import ScoreOptions, score_path

FORMATS = ("table", "markdown", "csv", "json", "latex")
DEFAULT_METRICS = ("ne", "osr", "sr", "spl")
LOWER_IS_BETTER = ("ne",)
NO_DIRECTION = ("tl",)


@dataclass(frozen=True)
class SweepCellRun:
    """What the table needs of a cell: its name, its grid values and its run directory."""

    name: str
    values: tuple[tuple[str, str], ...]
    run_dir: Path


@dataclass(frozen=True)
class SweepRow:
    cell: SweepCellRun
    report: ScoreReport | None  # None: nothing finished yet
    intervals: dict[str, Interval]
    comparison: NamedComparison | None  # against the baseline; None for the baseline itself or without one


@dataclass(frozen=True)
class SweepTable:
    axes: tuple[str, ...]
    metrics: tuple[str, ...]
    rows: list[SweepRow]
    baseline: str | None
    bootstrap: Bootstrap
    delta: str  # the metric whose paired delta the printed tables show (JSON and CSV carry every one)

    @property
    def title(self) -> str:
        sets = sorted({f"{r.report.dataset} {r.report.split}" for r in self.rows if r.report is not None})
        return (
            f"{' / '.join(sets) or 'no scores yet'} (NE in m, rates in %; [95 % bootstrap interval, "
            f"{self.bootstrap.resamples:,} resamples, seed {self.bootstrap.seed}])"
        )


# The metrics a sweep table may show: RGS / RGSPL have values in cells that ground (--grounding), "-" elsewhere.
TABLE_KEYS = CI_KEYS + GROUNDING_KEYS


def check_metrics(metrics: Sequence[str]) -> tuple[str, ...]:
    unknown = [m for m in metrics if m not in TABLE_KEYS]
    if unknown:
        raise ConfigError(f"--metrics: unknown metric {unknown[0]!r}; choose from {', '.join(TABLE_KEYS)}")
    return tuple(dict.fromkeys(metrics))


def build_sweep_table(
    cells: Sequence[SweepCellRun],
    *,
    baseline: str | None,
    metrics: Sequence[str] = DEFAULT_METRICS,
    bootstrap: Bootstrap = DEFAULT_BOOTSTRAP,
    data_dir: Path | None = None,
    delta: str = "sr",
) -> SweepTable:
    """Score every cell, put intervals on its metrics, and compare it with the baseline cell."""
    metrics = check_metrics(metrics)
    if delta not in TABLE_KEYS:
        raise ConfigError(f"--delta: unknown metric {delta!r}; choose from {', '.join(TABLE_KEYS)}")
    options = ScoreOptions(data_dir=data_dir, allow_partial=True)
    reports = {cell.name: _score(cell, options) for cell in cells}
    base = reports.get(baseline) if baseline else None
    if baseline is not None and base is None:
        raise DataError(f"the baseline cell {baseline} has no finished episode yet; run the sweep first")
    rows = []
    for cell in cells:
        report = reports[cell.name]
        intervals = bootstrap_intervals(report.metrics, bootstrap) if report is not None and report.metrics else {}
        comparison = None
        if base is not None and report is not None and cell.name != baseline and report.metrics:
            (comparison,) = compare_reports(base, [report], bootstrap)
        rows.append(SweepRow(cell=cell, report=report, intervals=intervals, comparison=comparison))
    if tuple(metrics) == DEFAULT_METRICS and any(r.report is not None and "rgs" in r.report.summary for r in rows):
        metrics = (*metrics, *GROUNDING_KEYS)  # a grounding sweep shows its grounding scores by default
    axes = tuple(key for key, _ in cells[0].values) if cells else ()
    return SweepTable(axes=axes, metrics=metrics, rows=rows, baseline=baseline, bootstrap=bootstrap, delta=delta)


def _score(cell: SweepCellRun, options: ScoreOptions) -> ScoreReport | None:
    if not (cell.run_dir / "manifest.json").is_file():
        return None
    report = score_path(cell.run_dir, options, name=cell.name)
    return report if report.metrics else None


def _value(row: SweepRow, key: str) -> float | None:
    if row.report is None:
        return None
    value = row.report.summary.get(key)
    return None if value is None or (isinstance(value, float) and math.isnan(value)) else float(value)


def _best(table: SweepTable, key: str) -> float | None:
    values = [v for v in (_value(r, key) for r in table.rows) if v is not None and math.isfinite(v)]
    if not values or key in NO_DIRECTION:
        return None
    return min(values) if key in LOWER_IS_BETTER else max(values)


def _num(value: float, signed: bool = False) -> str:
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return f"{value:+.{CI_DIGITS}f}" if signed else f"{value:.{CI_DIGITS}f}"


def _metric_cell(row: SweepRow, key: str) -> tuple[str, str]:
    """(value, interval) as text; "-" when the cell has no score."""
    value = _value(row, key)
    if value is None:
        return "-", ""
    lo, hi = row.intervals.get(key, (math.nan, math.nan))
    return _num(value), "" if math.isnan(lo) else f"[{_num(lo)}, {_num(hi)}]"


def _delta_cells(table: SweepTable, row: SweepRow) -> tuple[str, str, str]:
    """(delta, its interval, McNemar p on success) as text."""
    if row.comparison is None:
        return ("baseline", "", "") if row.cell.name == table.baseline else ("-", "", "")
    d = row.comparison.result.metrics.get(table.delta)
    if d is None:  # --delta rgs / rgspl where the cell or the baseline did not ground
        return "-", "", format_p(row.comparison.result.success.mcnemar_p)
    if math.isnan(d.delta):
        return "-", "", format_p(row.comparison.result.success.mcnemar_p)
    ci = f"[{_num(d.ci[0], True)}, {_num(d.ci[1], True)}]"
    return _num(d.delta, True), ci, format_p(row.comparison.result.success.mcnemar_p)


def _episodes(row: SweepRow) -> str:
    if row.report is None:
        return "0"
    return str(len(row.report.metrics))


def _tex_header(key: str) -> str:
    return _TEX_LABELS.get(
        key, tex(LABELS.get(key, key).rstrip("↑")) + (r"$\uparrow$" if key not in NO_DIRECTION else "")
    )


_TEX_LABELS = {"ne": r"NE$\downarrow$", "tl": "TL"}


def sweep_model(table: SweepTable) -> TableModel:
    """The printed table: grid values, each metric with its interval (the best in bold), episodes, the delta."""
    columns = [Column(a, align="left", tex=tex(a.capitalize())) for a in table.axes]
    columns += [Column(LABELS.get(k, k), no_wrap=True, tex=_tex_header(k)) for k in table.metrics]
    columns.append(Column("episodes", no_wrap=True, in_latex=False))
    if table.baseline is not None:
        delta = LABELS.get(table.delta, table.delta)
        columns += [
            Column(f"Δ{delta} [95 % CI]", no_wrap=True, tex=r"$\Delta$" + tex(delta.rstrip("↑↓"))),
            Column("McNemar p (SR)", no_wrap=True, tex="$p$"),
        ]
    best = {k: _best(table, k) for k in table.metrics}
    rows = []
    for row in table.rows:
        cells = [Cell(v) for _, v in row.cell.values]
        for key in table.metrics:
            value, interval = _metric_cell(row, key)
            cells.append(Cell(value, interval, bold=best[key] is not None and _value(row, key) == best[key]))
        cells.append(Cell(_episodes(row)))
        if table.baseline is not None:
            delta_text, ci, p = _delta_cells(table, row)
            cells.append(Cell(delta_text, ci, tex="---" if delta_text == "baseline" else None))
            cells.append(Cell(p or "-", tex=None if p else "---"))
        rows.append(tuple(cells))
    return TableModel(tuple(columns), tuple(rows), title=table.title)


def sweep_page_rows(table: SweepTable) -> tuple[list[str], list[dict[str, Any]]]:
    """(headers, rows) for the HTML page: each row's cells, which are the best of their metric, its run."""
    model = sweep_model(table)
    rows = [
        {
            "cells": [cell_text(c) for c in cells],
            "bold": [c.bold for c in cells],
            "name": row.cell.name,
            "run_dir": str(row.cell.run_dir),
            "baseline": row.cell.name == table.baseline,
        }
        for row, cells in zip(table.rows, model.rows, strict=True)
    ]
    return [c.header for c in model.columns], rows


def render_sweep_rich(table: SweepTable) -> Table:
    """The table for a terminal."""
    return to_rich(sweep_model(table))


def render_sweep_markdown(table: SweepTable) -> str:
    """A markdown table, the best value of each metric in bold."""
    return "\n".join([table.title, "", *markdown_lines(sweep_model(table))]) + "\n"


def render_sweep_latex(table: SweepTable) -> str:
    """A booktabs tabular: each value with its interval in small type, the best value of each metric in bold."""
    return to_latex([sweep_model(table)])


def _finite(value: Any) -> Any:
    return value if not isinstance(value, float) or math.isfinite(value) else None


def sweep_dict(table: SweepTable) -> dict[str, Any]:
    """The JSON object: per cell its values, summary with intervals, and its comparison with the baseline."""
    cells = []
    for row in table.rows:
        item: dict[str, Any] = {
            "name": row.cell.name,
            "values": dict(row.cell.values),
            "run_dir": str(row.cell.run_dir),
            "episodes": len(row.report.metrics) if row.report is not None else 0,
            "summary": {k: _finite(_value(row, k)) for k in TABLE_KEYS if k in CI_KEYS or _value(row, k) is not None},
            "ci": {k: [_finite(lo), _finite(hi)] for k, (lo, hi) in row.intervals.items()},
            "baseline": row.cell.name == table.baseline,
        }
        if row.comparison is not None:
            (compared,) = compare_dict([row.comparison])["comparisons"]
            item["vs_baseline"] = compared
        cells.append(item)
    return {
        "axes": list(table.axes),
        "metrics": list(table.metrics),
        "baseline": table.baseline,
        "bootstrap": {"resamples": table.bootstrap.resamples, "seed": table.bootstrap.seed, "confidence": 0.95},
        "cells": cells,
    }


def render_sweep_csv(table: SweepTable) -> str:
    """One row per cell, full precision: values, each metric with its interval, each delta with its interval, McNemar."""
    header = [*table.axes, "name", "episodes"]
    for key in table.metrics:
        header += [key, f"{key}_ci_lo", f"{key}_ci_hi"]
    for key in table.metrics:
        header += [f"delta_{key}", f"delta_{key}_ci_lo", f"delta_{key}_ci_hi"]
    header += ["both", "baseline_only", "run_only", "neither", "mcnemar_p"]
    rows = []
    for row in table.rows:
        cells: list[Any] = [v for _, v in row.cell.values] + [row.cell.name, _episodes(row)]
        for key in table.metrics:
            lo, hi = row.intervals.get(key, (None, None))
            cells += [_value(row, key), lo, hi]
        result = row.comparison.result if row.comparison is not None else None
        for key in table.metrics:
            d = result.metrics[key] if result is not None else None
            cells += [d.delta, d.ci[0], d.ci[1]] if d is not None else [None, None, None]
        s = result.success if result is not None else None
        cells += [s.both, s.baseline_only, s.run_only, s.neither, s.mcnemar_p] if s is not None else [None] * 5
        rows.append(cells)
    return to_csv(data_model(header, rows))


def render_sweep(table: SweepTable, fmt: str = "table") -> Table | str:
    """Dispatch on the --format value."""
    if fmt == "table":
        return render_sweep_rich(table)
    if fmt == "markdown":
        return render_sweep_markdown(table)
    if fmt == "csv":
        return render_sweep_csv(table)
    if fmt == "json":
        return json.dumps(sweep_dict(table), indent=2, allow_nan=False) + "\n"
    if fmt == "latex":
        return render_sweep_latex(table)
    raise ConfigError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
