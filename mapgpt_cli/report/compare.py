"""Paired comparison of runs against a baseline: what `mapgpt compare` and the HTML report show.

`compare_reports` checks that every run was scored on the baseline's dataset and split, then pairs
episodes by instruction id (`mapgpt_cli.eval.stats.paired_comparison`). The renderers return a rich
table or a string (JSON, markdown, CSV) and print nothing. Units are the score table's.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rich.console import Group
from rich.text import Text

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.eval.stats import CI_KEYS, DEFAULT_BOOTSTRAP, Bootstrap, PairedComparison, paired_comparison
from mapgpt_cli.eval.submission import ScoreReport
from mapgpt_cli.report.table_model import Column, TableModel, cells, data_model, markdown_lines, to_csv, to_rich

FORMATS = ("table", "json", "markdown", "csv")
LABELS = {
    "sr": "SR↑",
    "osr": "OSR↑",
    "spl": "SPL↑",
    "ne": "NE↓",
    "ndtw": "nDTW↑",
    "sdtw": "sDTW↑",
    "cls": "CLS↑",
    "tl": "TL",
    "rgs": "RGS↑",
    "rgspl": "RGSPL↑",
}
_DIGITS = 2


@dataclass(frozen=True)
class NamedComparison:
    """One run against the baseline."""

    baseline: str
    run: str
    result: PairedComparison


def compare_reports(
    baseline: ScoreReport,
    runs: Sequence[ScoreReport],
    bootstrap: Bootstrap = DEFAULT_BOOTSTRAP,
) -> list[NamedComparison]:
    """Each run against the baseline; a run of another dataset or split is refused with one line."""
    if not runs:
        raise ConfigError("give at least one RUN to compare with the baseline")
    for report in runs:
        if (report.dataset, report.split) != (baseline.dataset, baseline.split):
            raise ConfigError(
                f"{report.name} is {report.dataset} {report.split} but baseline {baseline.name} is "
                f"{baseline.dataset} {baseline.split}; compare runs of the same dataset and split"
            )
    return [
        NamedComparison(
            baseline.name,
            report.name,
            paired_comparison(baseline.metrics, report.metrics, bootstrap),
        )
        for report in runs
    ]


def _number(value: float, signed: bool = False) -> str:
    if math.isnan(value):
        return "-"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return f"{value:+.{_DIGITS}f}" if signed else f"{value:.{_DIGITS}f}"


def _interval(lo: float, hi: float) -> str:
    return f"[{_number(lo, True)}, {_number(hi, True)}]"


def coverage_line(c: NamedComparison) -> str:
    """How many episodes were paired and how many only one side has."""
    r = c.result
    return (
        f"{c.run} vs {c.baseline}: {r.episodes} common episodes; "
        f"{len(r.baseline_only_ids)} only in {c.baseline}, {len(r.run_only_ids)} only in {c.run}"
    )


def success_line(c: NamedComparison) -> str:
    """The success contingency counts and the exact McNemar p-value."""
    s = c.result.success
    return (
        f"success: both {s.both}, {c.baseline} only {s.baseline_only}, {c.run} only {s.run_only}, "
        f"neither {s.neither}; exact McNemar p = {format_p(s.mcnemar_p)}"
    )


def format_p(p: float) -> str:
    return f"{p:.3g}" if p >= 1e-4 else f"{p:.2e}"


def _id_lines(c: NamedComparison) -> list[str]:
    r = c.result
    return [
        f"solved by {c.baseline} only ({len(r.baseline_wins)}): {', '.join(r.baseline_wins) or '-'}",
        f"solved by {c.run} only ({len(r.run_wins)}): {', '.join(r.run_wins) or '-'}",
    ]


def _comparison_model(c: NamedComparison) -> TableModel:
    """One run against the baseline: per metric the two values, the delta and its paired interval."""
    columns = [Column("metric", align="left", highlight=True)]
    columns += [Column(h, highlight=True) for h in (c.baseline, c.run, "delta", "95 % CI of delta")]
    rows = tuple(
        cells(LABELS.get(key, key), _number(d.baseline), _number(d.run), _number(d.delta, True), _interval(*d.ci))
        for key, d in c.result.metrics.items()
    )
    return TableModel(tuple(columns), rows)


def render_compare_table(comparisons: Sequence[NamedComparison], list_ids: bool = False) -> Group:
    """Per run: a rich table of the metrics (baseline, run, delta, paired 95 % interval), then success."""
    parts: list[Any] = []
    for c in comparisons:
        parts += [Text(coverage_line(c)), to_rich(_comparison_model(c)), Text(success_line(c))]
        if list_ids:
            parts += [Text(line) for line in _id_lines(c)]
        parts.append(Text(""))
    parts.append(Text("rates in %, NE and TL in m; paired bootstrap over common episodes"))
    return Group(*parts)


def render_compare_markdown(comparisons: Sequence[NamedComparison], list_ids: bool = False) -> str:
    """A markdown table per run, with the coverage and success lines under it."""
    lines: list[str] = []
    for c in comparisons:
        lines += [f"**{coverage_line(c)}**", "", *markdown_lines(_comparison_model(c))]
        lines += ["", success_line(c)]
        if list_ids:
            lines += [""] + [f"- {line}" for line in _id_lines(c)]
        lines.append("")
    return "\n".join(lines)


def _csv_value(value: float) -> float | None:
    return None if math.isnan(value) else float(value)  # an undefined delta is an empty cell


def render_compare_csv(comparisons: Sequence[NamedComparison], list_ids: bool = False) -> str:
    """One row per (run, metric), full precision, with the run's episode count and success contingency.

    `list_ids` has no CSV form (the ids are in the table, markdown and JSON outputs).
    """
    headers = ["baseline_name", "run", "metric", "baseline", "value", "delta", "ci_lo", "ci_hi"]
    headers += ["episodes", "both", "baseline_only", "run_only", "neither", "mcnemar_p"]
    rows = []
    for c in comparisons:
        r, s = c.result, c.result.success
        for key, d in r.metrics.items():
            values = [d.baseline, d.run, d.delta, d.ci[0], d.ci[1]]
            rows.append(
                [c.baseline, c.run, key, *map(_csv_value, values)]
                + [r.episodes, s.both, s.baseline_only, s.run_only, s.neither, float(s.mcnemar_p)]
            )
    return to_csv(data_model(headers, rows))


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


def compare_dict(comparisons: Sequence[NamedComparison], list_ids: bool = False) -> dict[str, Any]:
    """The JSON shape of `mapgpt compare --format json`."""
    out: list[dict[str, Any]] = []
    for c in comparisons:
        r = c.result
        item: dict[str, Any] = {
            "run": c.run,
            "episodes": r.episodes,
            "baseline_only_episodes": len(r.baseline_only_ids),
            "run_only_episodes": len(r.run_only_ids),
            "metrics": {
                key: {
                    "baseline": _finite(d.baseline),
                    "run": _finite(d.run),
                    "delta": _finite(d.delta),
                    "ci": [_finite(d.ci[0]), _finite(d.ci[1])],
                }
                for key, d in r.metrics.items()
            },
            "success": {
                "both": r.success.both,
                "baseline_only": r.success.baseline_only,
                "run_only": r.success.run_only,
                "neither": r.success.neither,
                "mcnemar_p": r.success.mcnemar_p,
            },
        }
        if list_ids:
            item["disagreements"] = {"baseline_only": list(r.baseline_wins), "run_only": list(r.run_wins)}
        out.append(item)
    return {"baseline": comparisons[0].baseline if comparisons else None, "comparisons": out}


def render_compare(comparisons: Sequence[NamedComparison], fmt: str = "table", list_ids: bool = False) -> Group | str:
    """Dispatch on the --format value."""
    if fmt == "table":
        return render_compare_table(comparisons, list_ids)
    if fmt == "markdown":
        return render_compare_markdown(comparisons, list_ids)
    if fmt == "csv":
        return render_compare_csv(comparisons, list_ids)
    if fmt == "json":
        return json.dumps(compare_dict(comparisons, list_ids), indent=2, allow_nan=False) + "\n"
    raise ConfigError(f"unknown --format {fmt!r}; choose one of {', '.join(FORMATS)}")


__all__ = ["CI_KEYS", "FORMATS", "NamedComparison", "compare_reports", "render_compare"]
