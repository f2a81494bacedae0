"""Lay out an outcome analysis as a rich table, markdown, CSV, JSON or LaTeX (no printing).

Shares are percentages of a run's episodes with their 95 % percentile bootstrap interval; cost is
in US dollars per episode; steps are logged decisions. The table and markdown list at most
`LISTED` fixed / broken episodes per run; CSV and JSON list them all, and JSON every episode.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from typing import Any

from rich.console import Group, RenderableType
from rich.text import Text

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.eval.outcomes import OUTCOMES
from mapgpt_cli.report.analysis import Analysis, Change, ClassRow, RunSummary, Transition, tags_of
from mapgpt_cli.report.table_model import (
    Cell,
    Column,
    TableModel,
    Value,
    cells,
    data_model,
    markdown_lines,
    to_csv,
    to_latex,
    to_rich,
)

FORMATS = ("table", "markdown", "csv", "json", "latex")
LISTED = 20


def _share(row: ClassRow) -> str:
    return f"{row.share:.1f} [{row.ci[0]:.1f}, {row.ci[1]:.1f}]"


def _mean(value: float | None, digits: int, prefix: str = "") -> str:
    return "-" if value is None else f"{prefix}{value:.{digits}f}"


def _title(analysis: Analysis) -> str:
    sets = " / ".join(sorted({f"{s.dataset} {s.split}" for s in analysis.summaries}))
    b = analysis.bootstrap
    return (
        f"{sets}: outcome classes (share of episodes in % [95 % bootstrap interval, {b.resamples:,} resamples, "
        f"seed {b.seed}]; steps = decisions; cost per episode)"
    )


def _class_cells(row: ClassRow) -> list[str]:
    return [
        row.outcome,
        str(row.count),
        _share(row),
        _mean(row.mean_steps, 1),
        _mean(row.mean_cost_usd, 4, "$"),
        " ".join(row.examples),
    ]


CLASS_HEADERS = ("class", "episodes", "share %", "steps", "cost", "examples")


def _tag_cell(summary: RunSummary, tag: str) -> str:
    if tag not in summary.tags:  # the RGS tag of a run that did not ground
        return "-"
    count = summary.tags[tag]
    return f"{count} ({100.0 * count / summary.episodes:.1f} %)"


def _step(step: int | None) -> str:
    return "-" if step is None else str(step)


def _change_text(change: Change) -> str:
    return f"{change.instr_id} ({change.before} -> {change.after}, differs at step {_step(change.first_difference)})"


def _changes(label: str, run: str, changes: tuple[Change, ...]) -> str:
    shown = ", ".join(_change_text(c) for c in changes[:LISTED])
    more = f", and {len(changes) - LISTED} more (all in --format json)" if len(changes) > LISTED else ""
    return f"{run} {label} {len(changes)}" + (f": {shown}{more}" if changes else "")


def _matrix_title(t: Transition) -> str:
    return f"{t.baseline} (baseline, rows) -> {t.run} (columns): episodes"


def _matrix_rows(t: Transition) -> list[list[str]]:
    rows = [[a, *(str(t.matrix[a][b]) for b in OUTCOMES), str(sum(t.matrix[a].values()))] for a in OUTCOMES]
    totals = [sum(t.matrix[a][b] for a in OUTCOMES) for b in OUTCOMES]
    rows.append(["total", *map(str, totals), str(sum(totals))])
    return rows


# -- the models ---------------------------------------------------------------------------------


def _classes_model(analysis: Analysis, *, every_row_named: bool, title: str | None = None) -> TableModel:
    """Every run's classes, a rule under each run; its name on its first row only, or on every row."""
    columns = [Column("run", align="left", fold=True, str_header=True)]
    columns += [
        Column(h, align="left" if h in ("class", "examples") else "right", str_header=True) for h in CLASS_HEADERS
    ]
    rows: list[tuple[Cell, ...]] = []
    sections = set()
    for summary in analysis.summaries:
        for k, row in enumerate(summary.rows):
            rows.append(cells(summary.name if k == 0 or every_row_named else "", *_class_cells(row)))
        sections.add(len(rows) - 1)
    return TableModel(tuple(columns), tuple(rows), title=title, sections=frozenset(sections))


def _tags_model(analysis: Analysis, title: str | None = None) -> TableModel:
    columns = [Column("run", align="left", fold=True, str_header=True)]
    shown = tags_of(analysis.summaries)
    columns += [Column(tag, highlight=True, str_header=True) for tag in shown]
    rows = tuple(cells(s.name, *(_tag_cell(s, tag) for tag in shown)) for s in analysis.summaries)
    return TableModel(tuple(columns), rows, title=title)


def _matrix_model(t: Transition) -> TableModel:
    columns = [Column("", align="left", highlight=True, str_header=True)]
    columns += [Column(h, highlight=True, str_header=True) for h in (*OUTCOMES, "total")]
    rows = tuple(cells(*row) for row in _matrix_rows(t))
    return TableModel(tuple(columns), rows, title=_matrix_title(t), sections=frozenset({len(OUTCOMES) - 1}))


# -- rich ---------------------------------------------------------------------------------------


def render_analysis_table(analysis: Analysis) -> Group:
    """Rich tables: the classes of every run, the tags, and each transition matrix with its fixed / broken lists."""
    parts: list[RenderableType] = [
        to_rich(_classes_model(analysis, every_row_named=False, title=_title(analysis))),
        to_rich(_tags_model(analysis, title="tags (episodes; they overlap)")),
    ]
    for t in analysis.transitions:
        matrix = to_rich(_matrix_model(t))
        parts += [matrix, Text(_changes("fixed", t.run, t.fixed)), Text(_changes("broke", t.run, t.broke))]
    return Group(*parts)


# -- markdown -----------------------------------------------------------------------------------


def render_analysis_markdown(analysis: Analysis) -> str:
    """GitHub-flavoured markdown with the same tables and lists as the rich output."""
    lines = [f"**{_title(analysis)}**", ""]
    lines += markdown_lines(_classes_model(analysis, every_row_named=True))
    lines += ["", "**tags** (episodes; they overlap)", ""]
    lines += markdown_lines(_tags_model(analysis))
    for t in analysis.transitions:
        lines += ["", f"**{_matrix_title(t)}**", ""]
        lines += markdown_lines(_matrix_model(t))
        lines += ["", "- " + _changes("fixed", t.run, t.fixed), "- " + _changes("broke", t.run, t.broke)]
    return "\n".join(lines) + "\n"


# -- CSV ----------------------------------------------------------------------------------------

CSV_HEADERS = (
    "run",
    "kind",
    "name",
    "count",
    "share",
    "ci_lo",
    "ci_hi",
    "mean_steps",
    "mean_cost_usd",
    "step",
    "detail",
)


def render_analysis_csv(analysis: Analysis) -> str:
    """One long table: kind class / tag rows per run, transition and fixed / broke rows per compared run."""
    rows: list[list[Value]] = []
    for s in analysis.summaries:
        for r in s.rows:
            head: list[Value] = [s.name, "class", r.outcome, r.count, r.share, r.ci[0], r.ci[1]]
            rows.append(head + [r.mean_steps, r.mean_cost_usd, "", " ".join(r.examples)])
        for tag in (t for t in tags_of(analysis.summaries) if t in s.tags):
            rows.append([s.name, "tag", tag, s.tags[tag], 100.0 * s.tags[tag] / s.episodes, "", "", "", "", "", ""])
    for t in analysis.transitions:
        for a in OUTCOMES:
            for b in OUTCOMES:
                rows.append([t.run, "transition", f"{a}->{b}", t.matrix[a][b], "", "", "", "", "", "", t.baseline])
        for kind, changes in (("fixed", t.fixed), ("broke", t.broke)):
            for c in changes:
                rows.append(
                    [t.run, kind, c.instr_id, "", "", "", "", "", "", c.first_difference, f"{c.before}->{c.after}"]
                )
    return to_csv(data_model(CSV_HEADERS, rows))


# -- JSON ---------------------------------------------------------------------------------------


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None  # an unreachable goal: JSON has no infinity


def analysis_dict(analysis: Analysis) -> dict[str, Any]:
    """The JSON object: the baseline's name, every run's classes, tags and episodes, and the transitions."""
    runs = []
    for run, summary in zip(analysis.runs, analysis.summaries, strict=True):
        runs.append(
            {
                "name": summary.name,
                "dataset": summary.dataset,
                "split": summary.split,
                "episodes": summary.episodes,
                "classes": {
                    r.outcome: {
                        "count": r.count,
                        "share": r.share,
                        "ci": list(r.ci),
                        "mean_steps": r.mean_steps,
                        "mean_cost_usd": r.mean_cost_usd,
                        "examples": list(r.examples),
                    }
                    for r in summary.rows
                },
                "tags": dict(summary.tags),
                "outcomes": [
                    {
                        "instr_id": o.instr_id,
                        "class": o.outcome,
                        "tags": list(o.tags),
                        "left_route_step": o.left_route_step,
                        "closest_step": o.closest_step,
                        "closest_m": _finite(o.closest_m),
                        "final_m": _finite(o.final_m),
                        "steps": o.steps,
                        "cost_usd": o.cost_usd,
                    }
                    for o in run.outcomes
                ],
            }
        )
    transitions = [
        {
            "baseline": t.baseline,
            "run": t.run,
            "matrix": t.matrix,
            **{
                kind: [
                    {
                        "instr_id": c.instr_id,
                        "before": c.before,
                        "after": c.after,
                        "first_difference": c.first_difference,
                    }
                    for c in changes
                ]
                for kind, changes in (("fixed", t.fixed), ("broke", t.broke))
            },
        }
        for t in analysis.transitions
    ]
    b = analysis.bootstrap
    return {
        "baseline": analysis.summaries[0].name,
        "classes": list(OUTCOMES),
        "ci": {
            "confidence": 0.95,
            "method": "percentile bootstrap over episodes",
            "resamples": b.resamples,
            "seed": b.seed,
        },
        "runs": runs,
        "transitions": transitions,
    }


def render_analysis_json(analysis: Analysis) -> str:
    """analysis_dict as indented JSON."""
    return json.dumps(analysis_dict(analysis), indent=2, allow_nan=False) + "\n"


# -- LaTeX --------------------------------------------------------------------------------------


def _shares_model(analysis: Analysis) -> TableModel:
    """The class shares (with their intervals) and tag shares, one column per run."""
    columns = [Column("Class", align="left")] + [Column(s.name) for s in analysis.summaries]
    rows = [
        (
            Cell(outcome),
            *(
                Cell(f"{s.rows[k].share:.1f}", f"[{s.rows[k].ci[0]:.1f}, {s.rows[k].ci[1]:.1f}]")
                for s in analysis.summaries
            ),
        )
        for k, outcome in enumerate(OUTCOMES)
    ]
    rows += [
        cells(tag, *(f"{100.0 * s.tags[tag] / s.episodes:.1f}" if tag in s.tags else "--" for s in analysis.summaries))
        for tag in tags_of(analysis.summaries)
    ]
    return TableModel(tuple(columns), tuple(rows), title=_title(analysis), sections=frozenset({len(OUTCOMES) - 1}))


def render_analysis_latex(analysis: Analysis) -> str:
    """Booktabs tabulars: the class shares (interval in small type) per run, then each transition matrix."""
    return to_latex([_shares_model(analysis), *(_matrix_model(t) for t in analysis.transitions)])


def render_analysis(analysis: Analysis, fmt: str = "table") -> RenderableType | str:
    """Dispatch on the --format value: a rich renderable for table, else a string."""
    renderers: dict[str, Callable[[Analysis], RenderableType | str]] = {
        "table": render_analysis_table,
        "markdown": render_analysis_markdown,
        "csv": render_analysis_csv,
        "json": render_analysis_json,
        "latex": render_analysis_latex,
    }
    if fmt not in renderers:
        raise ConfigError(f"unknown --format {fmt!r}; choose one of {', '.join(FORMATS)}")
    return renderers[fmt](analysis)
