"""Lay out an outcome analysis as a rich table, markdown, CSV, JSON or LaTeX (no printing).

Shares are percentages of a run's episodes with their 95 % percentile bootstrap interval; cost is
in US dollars per episode; steps are logged decisions. The table and markdown list at most
`LISTED` fixed / broken episodes per run; CSV and JSON list them all, and JSON every episode.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable
from typing import Any

from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.eval.outcomes import OUTCOMES, TAGS
from mapgpt_cli.report.analysis import Analysis, Change, ClassRow, RunSummary, Transition
from mapgpt_cli.report.table_model import tex as _tex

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


# -- rich ---------------------------------------------------------------------------------------


def render_analysis_table(analysis: Analysis) -> Group:
    """Rich tables: the classes of every run, the tags, and each transition matrix with its fixed / broken lists."""
    parts: list[RenderableType] = []
    classes = Table(title=_title(analysis), title_justify="left")
    classes.add_column("run", overflow="fold")
    for header in CLASS_HEADERS:
        classes.add_column(header, justify="left" if header in ("class", "examples") else "right")
    for summary in analysis.summaries:
        for k, row in enumerate(summary.rows):
            last = k == len(summary.rows) - 1
            classes.add_row(Text(summary.name if k == 0 else ""), *map(Text, _class_cells(row)), end_section=last)
    parts.append(classes)
    tags = Table(title="tags (episodes; they overlap)", title_justify="left")
    tags.add_column("run", overflow="fold")
    for tag in TAGS:
        tags.add_column(tag, justify="right")
    for summary in analysis.summaries:
        tags.add_row(Text(summary.name), *(_tag_cell(summary, tag) for tag in TAGS))
    parts.append(tags)
    for t in analysis.transitions:
        matrix = Table(title=_matrix_title(t), title_justify="left")
        matrix.add_column("")
        for header in (*OUTCOMES, "total"):
            matrix.add_column(header, justify="right")
        for k, cells in enumerate(_matrix_rows(t)):
            matrix.add_row(*cells, end_section=k == len(OUTCOMES) - 1)
        parts += [matrix, Text(_changes("fixed", t.run, t.fixed)), Text(_changes("broke", t.run, t.broke))]
    return Group(*parts)


# -- markdown -----------------------------------------------------------------------------------


def _md_row(cells: list[str]) -> str:
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


def _md_table(headers: list[str], rows: list[list[str]], left: tuple[int, ...] = (0,)) -> list[str]:
    align = [" --- " if k in left else " ---: " for k in range(len(headers))]
    return [_md_row(headers), "|" + "|".join(align) + "|", *(_md_row(r) for r in rows)]


def render_analysis_markdown(analysis: Analysis) -> str:
    """GitHub-flavoured markdown with the same tables and lists as the rich output."""
    lines = [f"**{_title(analysis)}**", ""]
    rows = [[s.name, *_class_cells(r)] for s in analysis.summaries for r in s.rows]
    lines += _md_table(["run", *CLASS_HEADERS], rows, left=(0, 1, len(CLASS_HEADERS)))
    lines += ["", "**tags** (episodes; they overlap)", ""]
    lines += _md_table(["run", *TAGS], [[s.name, *(_tag_cell(s, t) for t in TAGS)] for s in analysis.summaries])
    for t in analysis.transitions:
        lines += ["", f"**{_matrix_title(t)}**", ""]
        lines += _md_table(["", *OUTCOMES, "total"], _matrix_rows(t))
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
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CSV_HEADERS)

    def blank(value: float | None) -> Any:
        return "" if value is None else value

    for s in analysis.summaries:
        for r in s.rows:
            writer.writerow(
                [s.name, "class", r.outcome, r.count, r.share, r.ci[0], r.ci[1]]
                + [blank(r.mean_steps), blank(r.mean_cost_usd), "", " ".join(r.examples)]
            )
        for tag in TAGS:
            writer.writerow([s.name, "tag", tag, s.tags[tag], 100.0 * s.tags[tag] / s.episodes, "", "", "", "", "", ""])
    for t in analysis.transitions:
        for a in OUTCOMES:
            for b in OUTCOMES:
                writer.writerow([t.run, "transition", f"{a}->{b}", t.matrix[a][b], "", "", "", "", "", "", t.baseline])
        for kind, changes in (("fixed", t.fixed), ("broke", t.broke)):
            for c in changes:
                step = "" if c.first_difference is None else c.first_difference
                writer.writerow([t.run, kind, c.instr_id, "", "", "", "", "", "", step, f"{c.before}->{c.after}"])
    return buffer.getvalue()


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


def render_analysis_latex(analysis: Analysis) -> str:
    """Booktabs tabulars: the class shares (interval in small type) per run, then each transition matrix."""
    names = [_tex(s.name) for s in analysis.summaries]
    lines = ["% " + _tex(_title(analysis)), f"\\begin{{tabular}}{{l{'r' * len(names)}}}", "\\toprule"]
    lines += [" & ".join(["Class", *names]) + " \\\\", "\\midrule"]
    for k, outcome in enumerate(OUTCOMES):
        cells = [
            f"{s.rows[k].share:.1f} {{\\scriptsize [{s.rows[k].ci[0]:.1f}, {s.rows[k].ci[1]:.1f}]}}"
            for s in analysis.summaries
        ]
        lines.append(" & ".join([_tex(outcome), *cells]) + " \\\\")
    lines.append("\\midrule")
    for tag in TAGS:
        lines.append(
            " & ".join([_tex(tag), *(f"{100.0 * s.tags[tag] / s.episodes:.1f}" for s in analysis.summaries)]) + " \\\\"
        )
    lines += ["\\bottomrule", "\\end{tabular}"]
    for t in analysis.transitions:
        lines += ["", "% " + _tex(_matrix_title(t)), f"\\begin{{tabular}}{{l{'r' * (len(OUTCOMES) + 1)}}}", "\\toprule"]
        lines += [" & ".join(["", *(_tex(o) for o in OUTCOMES), "total"]) + " \\\\", "\\midrule"]
        rows = _matrix_rows(t)
        lines += [" & ".join(_tex(c) for c in row) + " \\\\" for row in rows[:-1]]
        lines += ["\\midrule", " & ".join(rows[-1]) + " \\\\", "\\bottomrule", "\\end{tabular}"]
    return "\n".join(lines) + "\n"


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
