"""The outcome analysis in the HTML report and in the formats of `mapgpt analyze`, on demo-house runs."""

from __future__ import annotations

import csv
import io
import json
import re
from pathlib import Path

import pytest
from rich.console import Console
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.eval.outcomes import OUTCOMES
from mapgpt_cli.eval.stats import Bootstrap
from mapgpt_cli.report.analysis import analyze_paths
from mapgpt_cli.report.analysis_render import render_analysis, render_analysis_csv, render_analysis_json
from mapgpt_cli.report.html import build_report

LIMIT = 24
runner = CliRunner()


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("analysis_report")
    made = {
        "heuristic": ["--llm", "heuristic", "--limit", str(LIMIT)],
        "random": ["--llm", "random", "--seed", "3", "--limit", str(LIMIT)],
        "fewer": ["--llm", "stop", "--limit", "5"],
    }
    for name, args in made.items():
        result = runner.invoke(app, ["run", "--split", "demo", *args, "--out", str(root / name), "--quiet"])
        assert result.exit_code == 0, result.output
    return {name: root / name for name in made}


def test_report_has_an_analysis_section_matching_analyze(runs: dict[str, Path], tmp_path: Path) -> None:
    bootstrap = Bootstrap(300, 1)
    paths = [runs["heuristic"], runs["random"]]
    built = build_report(paths, tmp_path / "r.html", names=["H", "R"], bootstrap=bootstrap)
    analysis = analyze_paths(paths, ["H", "R"], bootstrap=bootstrap)
    section = built.html[built.html.index('<section id="analysis">') : built.html.index('<section id="browser">')]
    for row in analysis.summaries[1].rows:
        assert f"{row.count} · {row.share:.1f} [{row.ci[0]:.1f}, {row.ci[1]:.1f}]" in section
    (t,) = analysis.transitions
    totals = re.search(r"<tr><td>total</td>(.*?)</tr>", section)
    assert totals is not None
    cells = [int(n) for n in re.findall(r'<td class="num">(\d+)</td>', totals.group(1))]
    assert cells == [r.count for r in analysis.summaries[1].rows] + [LIMIT]
    assert f"R fixed {len(t.fixed)}" in section and f"R broke {len(t.broke)}" in section
    # The episode table gains the baseline's class per episode.
    classes = {o.instr_id: o.outcome for o in analysis.runs[0].outcomes}
    some_id, some_class = next(iter(classes.items()))
    row = re.search(rf'<tr data-instr-id="{some_id}".*?</tr>', built.html, re.S)
    assert row is not None and f"<td>{some_class}</td>" in row.group(0)


def test_report_of_runs_over_other_episodes_says_why_there_is_no_matrix(runs: dict[str, Path], tmp_path: Path) -> None:
    built = build_report([runs["heuristic"], runs["fewer"]], tmp_path / "r.html", bootstrap=Bootstrap(50, 0))
    assert "No transition matrix: run fewer is over other episodes than the baseline heuristic" in built.html


def test_json_and_csv_carry_the_same_numbers(runs: dict[str, Path]) -> None:
    analysis = analyze_paths([runs["heuristic"], runs["random"]], ["H", "R"], bootstrap=Bootstrap(200, 0))
    data = json.loads(render_analysis_json(analysis))
    rows = list(csv.DictReader(io.StringIO(render_analysis_csv(analysis))))
    for run in data["runs"]:
        assert len(run["outcomes"]) == run["episodes"] == LIMIT
        for cls in OUTCOMES:
            (row,) = [r for r in rows if (r["run"], r["kind"], r["name"]) == (run["name"], "class", cls)]
            assert int(row["count"]) == run["classes"][cls]["count"]
            lo, hi = run["classes"][cls]["ci"]
            assert lo <= run["classes"][cls]["share"] <= hi
    (t,) = data["transitions"]
    transitions = {r["name"]: int(r["count"]) for r in rows if r["kind"] == "transition"}
    assert transitions == {f"{a}->{b}": t["matrix"][a][b] for a in OUTCOMES for b in OUTCOMES}
    assert [r["name"] for r in rows if r["kind"] == "fixed"] == [c["instr_id"] for c in t["fixed"]]
    console = Console(width=200, record=True, file=io.StringIO())
    console.print(render_analysis(analysis, "table"))
    text = console.export_text()
    assert "H (baseline, rows) -> R (columns)" in text and f"R fixed {len(t['fixed'])}" in text
