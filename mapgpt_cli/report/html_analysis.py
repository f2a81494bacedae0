"""The "Analysis" section of the HTML report: outcome classes per run, tags, transitions from the baseline.

Built from `report/analysis.py`. A run without ground truth (a test split) has no classes; runs
over different episodes get their class tables but no transition matrix, and the page says why.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.eval.outcomes import OUTCOMES
from mapgpt_cli.eval.stats import Bootstrap
from mapgpt_cli.report.analysis import (
    Analysis,
    RunOutcomes,
    Transition,
    classify_run,
    summarize_run,
    tags_of,
    transition,
)
from mapgpt_cli.runs.store import LoadedRun


def _transitions(classified: Sequence[RunOutcomes]) -> tuple[list[Transition], str | None]:
    try:
        return [transition(classified[0], run) for run in classified[1:]], None
    except ConfigError as exc:
        return [], str(exc)


def build_analysis(
    runs: Sequence[LoadedRun], names: Sequence[str], data_dir: Path | None, bootstrap: Bootstrap
) -> tuple[Analysis | None, str | None]:
    """The analysis of the report's runs, or None with the reason when a run cannot be classified."""
    try:
        classified = [classify_run(run, name, data_dir) for run, name in zip(runs, names, strict=True)]
    except DataError as exc:
        return None, str(exc)
    transitions, why = _transitions(classified)
    summaries = tuple(summarize_run(run, bootstrap) for run in classified)
    return Analysis(tuple(classified), summaries, tuple(transitions), bootstrap), why


def analysis_view(analysis: Analysis, why_no_transitions: str | None) -> dict[str, Any]:
    """Plain values for the template: one row per class with a cell per run, tag rows, the matrices and lists."""
    summaries = analysis.summaries
    classes = [
        {
            "name": outcome,
            "cells": [
                {
                    "count": s.rows[k].count,
                    "share": f"{s.rows[k].share:.1f}",
                    "ci": f"[{s.rows[k].ci[0]:.1f}, {s.rows[k].ci[1]:.1f}]",
                    "examples": list(s.rows[k].examples),
                }
                for s in summaries
            ],
        }
        for k, outcome in enumerate(OUTCOMES)
    ]
    tags = [
        {
            "name": tag,
            "cells": [
                f"{s.tags[tag]} ({100.0 * s.tags[tag] / s.episodes:.1f} %)" if tag in s.tags else "-" for s in summaries
            ],
        }
        for tag in tags_of(summaries)
    ]
    transitions = [
        {
            "baseline": t.baseline,
            "run": t.run,
            "rows": [[a, [t.matrix[a][b] for b in OUTCOMES], sum(t.matrix[a].values())] for a in OUTCOMES],
            "totals": [sum(t.matrix[a][b] for a in OUTCOMES) for b in OUTCOMES],
            "fixed": [(c.instr_id, c.before, c.after, c.first_difference) for c in t.fixed],
            "broke": [(c.instr_id, c.before, c.after, c.first_difference) for c in t.broke],
        }
        for t in analysis.transitions
    ]
    return {
        "runs": [s.name for s in summaries],
        "classes": classes,
        "tags": tags,
        "outcomes": list(OUTCOMES),
        "transitions": transitions,
        "no_transitions": why_no_transitions,
        "by_id": {o.instr_id: o.outcome for o in analysis.runs[0].outcomes},
    }
