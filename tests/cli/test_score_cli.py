"""`mapgpt score`: formats, run directories, and one-line errors for bad input."""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

import pytest
from rich.text import Text
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.cli.score import render_run_summary
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.eval.metrics import EpisodeMetrics
from mapgpt_cli.eval.submission import ScoreReport
from mapgpt_cli.eval.summary import summarize
from mapgpt_cli.report.tables import ScoreTable, render_json
from mapgpt_cli.sim.scan import load_scan
from tests.support import trajectories
from tests.support.cli import CliResult, assert_one_line_error, run_mapgpt

runner = CliRunner()


def write(path: Path, payload) -> Path:
    path.write_text(json.dumps(payload))
    return path


@pytest.fixture(scope="module")
def golden_random(golden_dir: Path) -> Path:
    return golden_dir / "eval_reference" / "random_official.json"


@pytest.fixture(scope="module")
def oracle_entries(data_dir: Path) -> list[dict]:
    return trajectories.oracle_entries(data_dir, load_episodes(data_dir, "r2r", "val_unseen")[:6])


def mapgpt(*args: str) -> CliResult:
    # No $MAPGPT_DATA: every case names its data folder (or none) itself.
    return run_mapgpt(*args, env={k: v for k, v in os.environ.items() if k != "MAPGPT_DATA"})


# -- formats ----------------------------------------------------------------------------------------
def test_json_output_reproduces_the_official_summary(data_dir: Path, golden_random: Path) -> None:
    result = runner.invoke(app, ["score", str(golden_random), "--data-dir", str(data_dir), "--format", "json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["name"] == "random_official.json"
    assert data["summary"]["sr"] == pytest.approx(16.00681140911026)
    assert data["summary"]["spl"] == pytest.approx(14.006810474940243)
    assert len(data["episodes"]) == 2349
    first = data["episodes"][0]
    for key in (
        "instr_id",
        "nav_error",
        "oracle_error",
        "success",
        "oracle_success",
        "spl",
        "trajectory_length",
        "shortest_path_length",
        "ndtw",
        "sdtw",
        "cls",
        "backtracked",
        "backtrack_corrected",
    ):
        assert key in first


@pytest.mark.slow
def test_several_paths_side_by_side(tmp_path: Path, data_dir: Path, golden_dir: Path) -> None:
    stop = golden_dir / "eval_reference" / "stop.json"
    shortest = golden_dir / "eval_reference" / "shortest.json"
    result = runner.invoke(app, ["score", str(stop), str(shortest), "--data-dir", str(data_dir), "--format", "json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert [d["name"] for d in data] == ["stop.json", "shortest.json"]
    assert [d["summary"]["sr"] for d in data] == [0.0, 100.0]

    table = runner.invoke(app, ["score", str(stop), str(shortest), "--data-dir", str(data_dir)])
    assert table.exit_code == 0
    for header in ("NE↓", "OSR↑", "SR↑", "SPL↑", "nDTW↑", "sDTW↑", "CLS↑", "TL", "steps", "backtrack%"):
        assert header in table.stdout
    assert "stop.json" in table.stdout and "shortest.json" in table.stdout and "100.00" in table.stdout


def test_csv_and_markdown_with_a_per_scan_breakdown(data_dir: Path, golden_random: Path) -> None:
    result = runner.invoke(
        app, ["score", str(golden_random), "--data-dir", str(data_dir), "--format", "csv", "--by", "scan"]
    )
    assert result.exit_code == 0, result.output
    rows = list(csv.DictReader(io.StringIO(result.stdout)))
    assert rows[0]["scan"] == "all" and int(rows[0]["episodes"]) == 2349
    assert len(rows) == 12 and sum(int(r["episodes"]) for r in rows[1:]) == 2349
    assert float(rows[0]["sr"]) == pytest.approx(16.00681140911026)

    md = runner.invoke(app, ["score", str(golden_random), "--data-dir", str(data_dir), "--format", "markdown"])
    lines = md.stdout.strip().splitlines()
    assert lines[0].startswith("| run |") and "SR↑" in lines[0] and len(lines) == 3
    assert "| 16.01 |" in lines[2]


def test_run_directory_reads_its_manifest(tmp_path: Path, data_dir: Path, oracle_entries: list[dict]) -> None:
    run = tmp_path / "myrun"
    run.mkdir()
    write(run / "manifest.json", {"config": {}, "dataset": "r2r", "split": "val_unseen", "data_dir": str(data_dir)})
    (run / "episodes.jsonl").write_text("".join(json.dumps(e) + "\n" for e in oracle_entries))
    result = runner.invoke(app, ["score", str(run), "--allow-partial", "--format", "json"], env={"MAPGPT_DATA": ""})
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert (data["name"], data["dataset"], data["summary"]["episodes"], data["summary"]["sr"]) == (
        "myrun",
        "r2r",
        6,
        100.0,
    )
    assert len(data["missing_ids"]) == 2349 - 6
    assert "scored 6 of 2349 episodes" in result.stderr


# -- bad input: one line, no traceback, non-zero exit ----------------------------------------------------
def test_corrupt_and_truncated_json(tmp_path: Path, data_dir: Path) -> None:
    truncated = tmp_path / "truncated.json"
    truncated.write_text('[{"instr_id": "4332_0", "trajectory": [["a", 0, 0]')
    assert_one_line_error(
        mapgpt("score", str(truncated), "--data-dir", str(data_dir)), str(truncated), "not valid JSON"
    )
    shape = write(tmp_path / "shape.json", {"4332_0": []})
    assert_one_line_error(mapgpt("score", str(shape), "--data-dir", str(data_dir)), str(shape), "JSON list")


def test_unknown_ids_jump_and_unknown_viewpoint(tmp_path: Path, data_dir: Path, oracle_entries: list[dict]) -> None:
    unknown = write(tmp_path / "unknown.json", oracle_entries + [{"instr_id": "999999_0", "trajectory": [["x", 0, 0]]}])
    assert_one_line_error(
        mapgpt("score", str(unknown), "--data-dir", str(data_dir)), "999999_0", "not in r2r val_unseen"
    )

    first = oracle_entries[0]
    start = first["trajectory"][0][0]
    scan = load_scan(data_dir, load_episodes(data_dir, "r2r", "val_unseen")[0].scan)
    far = max(scan.viewpoints, key=lambda v: scan.distance(start, v))
    jump = write(tmp_path / "jump.json", [{"instr_id": first["instr_id"], "trajectory": [[start, 0, 0], [far, 0, 0]]}])
    assert_one_line_error(
        mapgpt("score", str(jump), "--data-dir", str(data_dir), "--allow-partial"), first["instr_id"], far, "jumps"
    )

    ghost = write(
        tmp_path / "ghost.json",
        [{"instr_id": first["instr_id"], "trajectory": [[start, 0, 0], ["ffffffffffff", 0, 0]]}],
    )
    assert_one_line_error(
        mapgpt("score", str(ghost), "--data-dir", str(data_dir), "--allow-partial"), first["instr_id"], "ffffffffffff"
    )


def test_unknown_split_missing_data_and_bad_flags(tmp_path: Path, data_dir: Path, golden_random: Path) -> None:
    assert_one_line_error(
        mapgpt("score", str(golden_random), "--data-dir", str(data_dir), "--split", "val_nowhere"), "unknown split"
    )
    assert_one_line_error(
        mapgpt("score", str(golden_random), "--data-dir", str(tmp_path / "nodata")), "data folder", "does not exist"
    )
    assert_one_line_error(
        mapgpt("score", str(golden_random), "--data-dir", str(data_dir), "--format", "xml"), "--format"
    )
    assert_one_line_error(
        mapgpt("score", str(tmp_path / "nothing.json"), "--data-dir", str(data_dir)), "does not exist"
    )


def test_duplicate_ids_warn_but_score(tmp_path: Path, data_dir: Path, oracle_entries: list[dict]) -> None:
    doubled = write(tmp_path / "doubled.json", oracle_entries + [dict(oracle_entries[0], trajectory=[["zzz", 0, 0]])])
    result = runner.invoke(
        app, ["score", str(doubled), "--data-dir", str(data_dir), "--allow-partial", "--format", "csv"]
    )
    assert result.exit_code == 0, result.output
    assert "appear more than once" in result.stderr
    assert float(next(csv.DictReader(io.StringIO(result.stdout)))["sr"]) == 100.0


def test_json_writes_an_unreachable_distance_as_null() -> None:
    lost = EpisodeMetrics(
        instr_id="1_0",
        scan="s",
        dataset="r2r",
        nav_error=float("inf"),
        oracle_error=float("inf"),
        success=0,
        oracle_success=0,
        spl=0.0,
        trajectory_length=0.0,
        shortest_path_length=float("inf"),
        steps=0,
        ndtw=0.0,
        sdtw=0.0,
        cls=0.0,
        backtracked=False,
        backtrack_corrected=None,
        final_viewpoint="a",
    )
    report = ScoreReport(
        name="x", dataset="r2r", split="val_unseen", reverie_spl="annotated", metrics=(lost,), summary=summarize([lost])
    )
    data = json.loads(render_json([report]))
    assert data["episodes"][0]["nav_error"] is None and data["summary"]["ne"] is None


def test_run_summary_renders_a_table_or_says_why_not(
    tmp_path: Path, data_dir: Path, oracle_entries: list[dict]
) -> None:
    scored = tmp_path / "scored"
    scored.mkdir()
    write(scored / "manifest.json", {"config": {}, "dataset": "r2r", "split": "val_unseen", "data_dir": str(data_dir)})
    (scored / "episodes.jsonl").write_text("".join(json.dumps(e) + "\n" for e in oracle_entries))
    table = render_run_summary(scored)
    assert isinstance(table, ScoreTable) and table.row_count == 1

    test_split = load_episodes(data_dir, "r2r", "test")[:2]
    blind = tmp_path / "blind"
    blind.mkdir()
    write(blind / "manifest.json", {"config": {}, "dataset": "r2r", "split": "test", "data_dir": str(data_dir)})
    (blind / "episodes.jsonl").write_text(
        "".join(
            json.dumps({"instr_id": ep.instr_id, "trajectory": [[ep.start_viewpoint, 0.0, 0.0]]}) + "\n"
            for ep in test_split
        )
    )
    note = render_run_summary(blind)
    assert isinstance(note, Text) and "no ground-truth goals" in note.plain


# -- intervals (--ci) -------------------------------------------------------------------------------
@pytest.mark.slow
def test_ci_adds_an_interval_to_every_metric_in_every_format(data_dir: Path, golden_random: Path) -> None:
    args = ["score", str(golden_random), "--data-dir", str(data_dir), "--ci", "--resamples", "2000", "--seed", "3"]
    data = json.loads(runner.invoke(app, [*args, "--format", "json"]).stdout)
    summary = data["summary"]
    for key in ("sr", "osr", "spl", "ne", "ndtw", "sdtw", "cls", "tl"):
        lo, hi = summary[f"{key}_ci"]
        assert lo < summary[key] < hi, key
    assert summary["sr_ci"] == pytest.approx([14.5, 17.5], abs=0.5)  # +-1.5 points at SR 16 % on 2349 episodes
    assert data["ci"]["resamples"] == 2000 and data["ci"]["seed"] == 3
    assert "steps_ci" not in summary

    rows = list(csv.DictReader(io.StringIO(runner.invoke(app, [*args, "--format", "csv", "--by", "scan"]).stdout)))
    assert len(rows) == 12
    assert float(rows[0]["sr_ci_lo"]) == pytest.approx(summary["sr_ci"][0])
    assert all(float(r["sr_ci_lo"]) <= float(r["sr"]) <= float(r["sr_ci_hi"]) for r in rows)

    md = runner.invoke(app, [*args, "--format", "markdown"]).stdout.splitlines()
    lo, hi = summary["sr_ci"]
    assert f"| {summary['sr']:.1f} [{lo:.1f}, {hi:.1f}] |" in md[2]
    table = runner.invoke(app, args)
    assert f"{summary['sr']:.1f} [{lo:.1f}, {hi:.1f}]" in table.stdout and "bootstrap" in table.stdout


@pytest.mark.slow
def test_ci_by_scan_in_json_and_side_by_side(data_dir: Path, golden_dir: Path) -> None:
    stop = golden_dir / "eval_reference" / "stop.json"
    shortest = golden_dir / "eval_reference" / "shortest.json"
    result = runner.invoke(
        app,
        ["score", str(stop), str(shortest), "--data-dir", str(data_dir), "--ci", "--by", "scan", "--format", "json"],
    )
    assert result.exit_code == 0, result.output
    stop_data, shortest_data = json.loads(result.stdout)
    assert shortest_data["summary"]["sr_ci"] == [100.0, 100.0] and stop_data["summary"]["sr_ci"] == [0.0, 0.0]
    for scan, group in stop_data["by_scan"].items():
        lo, hi = group["ne_ci"]
        assert lo <= group["ne"] <= hi, scan


def test_ci_rejects_zero_resamples(golden_random: Path) -> None:
    assert_one_line_error(mapgpt("score", str(golden_random), "--ci", "--resamples", "0"), "--resamples")
