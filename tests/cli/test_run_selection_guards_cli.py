"""`mapgpt run` selections that would silently widen to the whole split are one-line errors; the dry run counts the real selection."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.data.test_episodes_file import annotation_file
from tests.support.cli import CliResult, run_mapgpt


def _mapgpt(*args: str, cwd: Path) -> CliResult:
    # Through the entry point, which turns the exception into one `error: ...` line and exit 1.
    return run_mapgpt(*args, cwd=cwd)


@pytest.mark.parametrize("ids", ["", " ", " , ", ",,"])
def test_a_blank_episodes_list_is_refused_before_anything_runs(data_dir: Path, tmp_path: Path, ids: str) -> None:
    out = tmp_path / "run"
    result = _mapgpt(
        "run", "--llm", "oracle", "--data-dir", str(data_dir), "--episodes", ids, "--out", str(out), cwd=tmp_path
    )
    assert result.returncode == 1, result.stderr
    assert result.stderr.strip().splitlines() == [
        f"error: --episodes {ids!r} names no instruction id; give comma-separated ids (e.g. 4332_0,4332_1), "
        "or leave --episodes out to run the whole split"
    ]
    assert not out.exists()


def test_a_blank_episodes_list_is_refused_by_the_dry_run_too(data_dir: Path, tmp_path: Path) -> None:
    args = ("run", "--split", "val_unseen", "--llm", "gpt-4o", "--data-dir", str(data_dir), "--dry-run")
    result = _mapgpt(*args, "--episodes", " , ", cwd=tmp_path)
    assert result.returncode == 1 and "names no instruction id" in result.stderr, result.stderr
    assert "dry run" not in result.stdout


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ([], "is an empty list; give instruction ids or episodes, or leave --episodes-file out"),
        (["", "  "], "item 0 is '', expected an instruction id"),
        (["4332_0", " "], "item 1 is ' ', expected an instruction id"),
    ],
)
def test_an_empty_or_blank_episodes_file_is_refused(
    data_dir: Path, tmp_path: Path, content: list, message: str
) -> None:
    ids = tmp_path / "ids.json"
    ids.write_text(json.dumps(content))
    for extra in ((), ("--split", "val_unseen")):
        for mode in (("--llm", "oracle"), ("--llm", "gpt-4o", "--dry-run")):
            args = ("run", *mode, *extra, "--data-dir", str(data_dir), "--episodes-file", str(ids))
            result = _mapgpt(*args, cwd=tmp_path)
            assert result.returncode == 1, (args, result.stderr)
            lines = result.stderr.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith(f"error: --episodes-file {ids}") and message in lines[0]
    assert not (tmp_path / "runs").exists()


@pytest.mark.slow
def test_the_dry_run_estimates_the_selection_the_run_would_make(data_dir: Path, tmp_path: Path) -> None:
    path, items = annotation_file(data_dir, tmp_path)
    base = ("run", "--llm", "gpt-4o", "--data-dir", str(data_dir), "--dry-run", "--format", "json")
    by_file = _mapgpt(*base, "--episodes-file", str(path), cwd=tmp_path)
    assert by_file.returncode == 0, by_file.stderr
    assert json.loads(by_file.stdout)["episodes"] == sum(len(item["instructions"]) for item in items)
    sharded = _mapgpt(*base, "--split", "val_unseen", "--shard", "2/500", cwd=tmp_path)
    assert sharded.returncode == 0, sharded.stderr
    # 2349 episodes in 500 balanced parts: parts of 4 or 5, never the whole split.
    assert json.loads(sharded.stdout)["episodes"] in (4, 5)
