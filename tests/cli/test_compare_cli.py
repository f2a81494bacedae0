"""`mapgpt compare`: paired deltas with intervals, McNemar on success, coverage, formats and refusals."""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.eval.stats import mcnemar_exact
from tests.support.cli import assert_one_line_error, run_mapgpt

runner = CliRunner()


@pytest.fixture(scope="module")
def refs(golden_dir: Path) -> Path:
    return golden_dir / "eval_reference"


def compare(data_dir: Path, *args: str) -> str:
    result = runner.invoke(app, ["compare", *args, "--data-dir", str(data_dir), "--split", "val_unseen"])
    assert result.exit_code == 0, result.output
    return result.stdout


@pytest.mark.slow
def test_json_shape_and_success_contingency(data_dir: Path, refs: Path) -> None:
    out = compare(data_dir, str(refs / "random_official.json"), str(refs / "shortest.json"), "--format", "json")
    data = json.loads(out)
    assert data["baseline"] == "random_official.json"
    (item,) = data["comparisons"]
    assert item["run"] == "shortest.json" and item["episodes"] == 2349
    sr = item["metrics"]["sr"]
    assert sr["baseline"] == pytest.approx(16.00681140911026) and sr["run"] == 100.0
    assert sr["delta"] == pytest.approx(100.0 - 16.00681140911026)
    assert sr["ci"][0] < sr["delta"] < sr["ci"][1]
    assert set(item["metrics"]) == {"sr", "osr", "spl", "ne", "ndtw", "sdtw", "cls", "tl"}
    success = item["success"]
    wins = round(2349 * 0.1600681140911026)
    assert success == {
        "both": wins,
        "baseline_only": 0,
        "run_only": 2349 - wins,
        "neither": 0,
        "mcnemar_p": mcnemar_exact(0, 2349 - wins),
    }


def test_partial_runs_are_compared_on_common_episodes(tmp_path: Path, data_dir: Path, refs: Path) -> None:
    entries = json.loads((refs / "random_official.json").read_text())
    part = tmp_path / "part.json"
    part.write_text(json.dumps(entries[:100]))
    out = compare(data_dir, str(refs / "stop.json"), str(part), "--list", "--format", "json")
    item = json.loads(out)["comparisons"][0]
    assert (item["episodes"], item["baseline_only_episodes"], item["run_only_episodes"]) == (100, 2249, 0)
    assert item["metrics"]["sr"]["baseline"] == 0.0
    assert item["success"]["both"] == 0 and item["success"]["baseline_only"] == 0
    assert len(item["disagreements"]["run_only"]) == item["success"]["run_only"]
    assert set(item["disagreements"]["run_only"]) <= {e["instr_id"] for e in entries[:100]}

    table = compare(data_dir, str(refs / "stop.json"), str(part), "--list")
    assert "100 common episodes; 2249 only in stop.json, 0 only in part.json" in table
    assert "exact McNemar p =" in table and "solved by part.json only" in table


@pytest.mark.slow
def test_markdown_and_csv_with_two_runs(data_dir: Path, refs: Path) -> None:
    paths = [str(refs / n) for n in ("stop.json", "random_official.json", "shortest.json")]
    md = compare(data_dir, *paths, "--format", "markdown")
    assert md.count("| SR↑ |") == 2 and "95 % CI of delta" in md
    rows = list(csv.DictReader(io.StringIO(compare(data_dir, *paths, "--format", "csv", "--resamples", "500"))))
    assert len(rows) == 16 and {r["run"] for r in rows} == {"random_official.json", "shortest.json"}
    ne = next(r for r in rows if r["run"] == "shortest.json" and r["metric"] == "ne")
    assert float(ne["value"]) == 0.0 and float(ne["ci_hi"]) < 0 and ne["baseline_name"] == "stop.json"


def _run(tmp_path: Path, name: str, *args: str) -> Path:
    out = tmp_path / name
    env = {k: v for k, v in os.environ.items() if k != "MAPGPT_DATA"}
    done = run_mapgpt("run", "--split", "demo", "--quiet", "--out", str(out), *args, env=env)
    assert done.returncode == 0, done.stderr
    return out


@pytest.mark.slow
def test_run_directories_and_a_refused_dataset(tmp_path: Path) -> None:
    heuristic = _run(tmp_path, "heuristic", "--llm", "heuristic")
    oracle = _run(tmp_path, "oracle", "--llm", "oracle")
    reverie = _run(tmp_path, "reverie", "--llm", "heuristic", "--dataset", "reverie")
    result = runner.invoke(app, ["compare", str(heuristic), str(oracle), "--format", "json"])
    assert result.exit_code == 0, result.output
    item = json.loads(result.stdout)["comparisons"][0]
    assert item["episodes"] == 60 and item["metrics"]["sr"]["run"] == 100.0

    env = {k: v for k, v in os.environ.items() if k != "MAPGPT_DATA"}
    refused = run_mapgpt("compare", str(heuristic), str(reverie), env=env)
    assert_one_line_error(refused, "same dataset and split", "reverie", code=1, prefix="")
