"""`mapgpt replay`: the terminal view, the PNG, the default run and one-line errors."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.data.paths import DEMO_DATA_DIR
from tests.report._support import write_run
from tests.support.cli import CliResult, assert_one_line_error, run_mapgpt

STAIRS_EPISODE = "2390_0"
ORACLE_IDS = ["4332_0", "4332_1", "4332_2", "2390_0", "2390_1"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory, data_dir):
    root = tmp_path_factory.mktemp("cli_runs")
    return {
        "mapgpt": write_run(
            root / "mapgpt", data_dir, dataset="r2r", split="val_unseen", ids=[STAIRS_EPISODE], agent="mapgpt"
        ),
        "oracle": write_run(
            root / "oracle", data_dir, dataset="r2r", split="val_unseen", ids=ORACLE_IDS, agent="oracle"
        ),
        "demo": write_run(
            root / "demo", DEMO_DATA_DIR, dataset="r2r", split="demo", ids=["9001_0", "9002_0"], agent="random"
        ),
    }


def _cli(*args: str, cwd: Path | None = None) -> CliResult:
    env = {k: v for k, v in os.environ.items() if k not in ("MAPGPT_DATA", "MAPGPT_DEBUG")}
    return run_mapgpt(*args, cwd=cwd, env=env)


def _one_line_error(proc: CliResult) -> str:
    return assert_one_line_error(proc)


@pytest.mark.slow
def test_replay_prints_every_step_and_writes_the_png(runs, tmp_path):
    line = json.loads((runs["mapgpt"] / "episodes.jsonl").read_text().splitlines()[0])
    png = tmp_path / "ep.png"
    result = CliRunner().invoke(app, ["replay", STAIRS_EPISODE, "--run", str(runs["mapgpt"]), "--png", str(png)])
    assert result.exit_code == 0, result.output
    flat = " ".join(result.output.replace("│", " ").split())
    assert " ".join(line["instruction"].split()) in flat
    for record in line["steps"]:
        assert f"step {record['step']} " in flat
    assert f"navigation error {line['metrics']['nav_error']:.2f} m" in flat
    assert f"wrote {png}" in flat
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_full_adds_history_and_replies(runs):
    result = CliRunner().invoke(app, ["replay", STAIRS_EPISODE, "--run", str(runs["mapgpt"]), "--full"])
    assert result.exit_code == 0
    assert "History" in result.output and "Reply" in result.output


def test_default_run_is_the_newest_under_runs(runs, tmp_path):
    (tmp_path / "runs").mkdir()
    for name in ("demo", "oracle"):
        target = tmp_path / "runs" / name
        target.mkdir()
        for file in ("manifest.json", "episodes.jsonl"):
            (target / file).write_bytes((runs[name] / file).read_bytes())
    proc = _cli("replay", "9002_0", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "demo_house" in proc.stdout and "Traceback" not in proc.stderr
    # The run was picked for the user: one stderr line says which.
    said = [line for line in proc.stderr.splitlines() if line.startswith("reading run ")]
    assert len(said) == 1 and said[0].startswith("reading run runs/demo (the newest holding 9002_0")
    assert "reading run" not in _cli("replay", "9002_0", "--run", str(runs["demo"]), cwd=tmp_path).stderr
    error = _one_line_error(_cli("replay", "7_0", cwd=tmp_path))
    assert "none of the 2 run directories under runs holds episode 7_0" in error


def test_unknown_episode_names_the_run_size(runs):
    error = _one_line_error(_cli("replay", "999999_0", "--run", str(runs["oracle"])))
    assert "which has 5 episodes" in error


def test_run_whose_data_folder_is_gone_asks_for_data_dir(runs, tmp_path, data_dir):
    moved = tmp_path / "moved"
    moved.mkdir()
    manifest = json.loads((runs["oracle"] / "manifest.json").read_text())
    manifest["data_dir"] = str(tmp_path / "no-such-data")
    (moved / "manifest.json").write_text(json.dumps(manifest))
    (moved / "episodes.jsonl").write_bytes((runs["oracle"] / "episodes.jsonl").read_bytes())
    error = _one_line_error(_cli("replay", "4332_1", "--run", str(moved)))
    assert "pass --data-dir" in error
    proc = _cli("replay", "4332_1", "--run", str(moved), "--data-dir", str(data_dir))
    assert proc.returncode == 0 and "4332_1" in proc.stdout


def test_bad_inputs_are_one_line_errors(runs, tmp_path):
    assert "not a run directory" in _one_line_error(_cli("replay", "4332_1", "--run", str(tmp_path)))
    assert "pass --run" in _one_line_error(_cli("replay", "4332_1", cwd=tmp_path))
    error = _one_line_error(
        _cli("replay", "4332_1", "--run", str(runs["oracle"]), "--png", str(tmp_path / "nope" / "x.png"))
    )
    assert "does not exist" in error
    error = _one_line_error(
        _cli("replay", "4332_1", "--run", str(runs["oracle"]), "--data-dir", str(tmp_path / "nodata"))
    )
    assert "--data-dir" in error
