"""RGS / RGSPL in every score format, with --ci, and in compare: only where a run grounds."""

from __future__ import annotations

import csv
import io
import json
from dataclasses import replace

from rich.console import Console

from mapgpt_cli.eval.stats import Bootstrap
from mapgpt_cli.eval.submission import ScoreReport
from mapgpt_cli.eval.summary import summarize
from mapgpt_cli.report.compare import compare_reports, render_compare
from mapgpt_cli.report.tables import render_csv, render_json, render_markdown, render_table

from .test_tables import _metrics

CI = Bootstrap(resamples=200, seed=1)


def _report(name: str, rgs: list[int] | None) -> ScoreReport:
    metrics = tuple(_metrics(k, 1.0 + k) for k in range(4))
    if rgs is not None:
        metrics = tuple(replace(m, rgs=r, rgspl=0.5 * r) for m, r in zip(metrics, rgs, strict=True))
    return ScoreReport(name, "reverie", "val_unseen", "annotated", metrics, summarize(metrics))


GROUNDED = _report("grounded", [1, 0, 1, 1])
PLAIN = _report("plain", None)


def test_every_format_shows_grounding_beside_navigation() -> None:
    console = Console(width=200, record=True, color_system=None)
    console.print(render_table([GROUNDED, PLAIN], ci=CI))
    shown = console.export_text()
    assert "RGS↑" in shown and "RGSPL↑" in shown and "75.0 [" in shown
    markdown = render_markdown([GROUNDED, PLAIN])
    assert "| RGS↑ | RGSPL↑ |" in markdown and "| 75.00 | 37.50 |" in markdown
    rows = list(csv.DictReader(io.StringIO(render_csv([GROUNDED, PLAIN], ci=CI))))
    assert float(rows[0]["rgs"]) == 75.0 and rows[0]["rgs_ci_lo"] != "" and rows[1]["rgs"] == ""
    data = json.loads(render_json([GROUNDED], ci=CI))
    assert data["summary"]["rgspl"] == 37.5 and len(data["summary"]["rgs_ci"]) == 2
    assert data["episodes"][0]["rgs"] == 1


def test_navigation_only_tables_stay_as_they_were() -> None:
    assert "RGS" not in render_markdown([PLAIN]) and "rgs" not in render_csv([PLAIN], ci=CI)
    assert "rgs" not in json.loads(render_json([PLAIN]))["summary"]


def test_compare_pairs_grounding_when_both_runs_ground() -> None:
    other = _report("other", [0, 0, 1, 0])
    (both,) = compare_reports(GROUNDED, [other], CI)
    assert both.result.metrics["rgs"].delta == -50.0 and "rgspl" in both.result.metrics
    assert "RGS↑" in str(render_compare([both], "markdown"))
    (mixed,) = compare_reports(GROUNDED, [PLAIN], CI)
    assert "rgs" not in mixed.result.metrics


def test_sweep_tables_take_the_grounding_metrics() -> None:
    from mapgpt_cli.sweep.table import check_metrics

    assert check_metrics(["sr", "rgs", "rgspl"]) == ("sr", "rgs", "rgspl")
