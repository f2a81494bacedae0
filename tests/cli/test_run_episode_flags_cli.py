"""`mapgpt run --episodes-file` and `--image-overflow` from the command line: one-line errors, a real run, the manifest."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from tests.data.test_episodes_file import annotation_file
from tests.support.cli import assert_one_line_error, run_mapgpt

runner = CliRunner()


def test_a_run_over_an_annotation_file_then_its_score(data_dir, tmp_path):
    path, _ = annotation_file(data_dir, tmp_path)
    out = tmp_path / "run"
    base = ["run", "--episodes-file", str(path), "--llm", "oracle", "--data-dir", str(data_dir), "--quiet"]
    result = runner.invoke(app, [*base, "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "r2r episodes-file" in result.output and "100.00" in result.output
    score = runner.invoke(app, ["score", str(out)])
    assert score.exit_code == 0 and "100.00" in score.output


def test_bad_episode_files_and_a_split_are_one_line_errors(data_dir, tmp_path):
    path, _ = annotation_file(data_dir, tmp_path)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([{"scan": "8194nk5LbLH", "path_id": 3, "heading": 0, "instructions": ["go"]}]))
    for extra, message in (
        (["--episodes-file", str(bad)], f"error: --episodes-file {bad}: item 0 (path_id 3) has no 'path'"),
        (["--episodes-file", str(path), "--split", "val_seen"], "holds its own episodes; drop --split val_seen"),
        (["--image-overflow", "halt"], "error: --image-overflow must be describe or stop, got 'halt'"),
    ):
        # Through the entry point, which turns the exception into `error: ...` and exit 1.
        result = run_mapgpt("run", "--llm", "oracle", "--data-dir", str(data_dir), *extra, "--quiet")
        assert_one_line_error(result, message, code=1)
