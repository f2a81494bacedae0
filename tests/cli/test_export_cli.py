"""`mapgpt export RUN --out FILE` writes the leaderboard submission; `mapgpt score FILE` reads it back to the same numbers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.support.cli import CliResult, clean_env, run_mapgpt


def _env(data_dir: Path) -> dict[str, str]:
    return clean_env(drop_data=True, MAPGPT_DATA=str(data_dir))


def run_cli(args: list[str], env: dict[str, str], cwd: Path) -> CliResult:
    return run_mapgpt(*args, env=env, cwd=cwd)


def _summary(result) -> dict:
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)["summary"]


@pytest.mark.slow
@pytest.mark.parametrize("dataset", ["r2r", "reverie"])
def test_an_exported_val_run_scores_to_the_run_s_own_numbers(data_dir: Path, tmp_path: Path, dataset: str) -> None:
    env, run_dir, out = _env(data_dir), tmp_path / "run", tmp_path / "submission.json"
    args = ["run", "--dataset", dataset, "--split", "val_unseen", "--llm", "random", "--seed", "3", "--limit", "30"]
    made = run_cli([*args, "--out", str(run_dir), "--quiet"], env, tmp_path)
    assert made.returncode == 0, made.stderr
    assert f"next: `mapgpt score {run_dir}`" in made.stderr
    exported = run_cli(["export", str(run_dir), "--out", str(out)], env, tmp_path)
    assert exported.returncode == 0, exported.stderr
    kind = "navigation only: no predObjId" if dataset == "reverie" else "R2R format"
    assert exported.stdout == f"wrote {out}: 30 trajectories of {dataset} val_unseen ({kind})\n"
    assert "holds 30 of the" in exported.stderr  # a part of the split: said, not refused
    entries = json.loads(out.read_text())
    lines = [json.loads(raw) for raw in (run_dir / "episodes.jsonl").read_text().splitlines()]
    by_id = {line["instr_id"]: line["trajectory"] for line in lines}
    assert [set(e) for e in entries] == [{"instr_id", "trajectory"}] * 30
    assert {e["instr_id"]: e["trajectory"] for e in entries} == by_id
    assert all(isinstance(vp, str) and len(step) == 3 for e in entries for step in e["trajectory"] for vp in step[:1])
    from_run = _summary(run_cli(["score", str(run_dir), "--format", "json"], env, tmp_path))
    score_args = ["score", str(out), "--dataset", dataset, "--split", "val_unseen", "--allow-partial"]
    from_file = _summary(run_cli([*score_args, "--format", "json"], env, tmp_path))
    assert from_file == from_run and from_run["episodes"] == 30 and 0 < from_run["sr"] < 100


def test_a_test_split_run_points_at_export_and_exports_in_split_order(data_dir: Path, tmp_path: Path) -> None:
    env, run_dir, out = _env(data_dir), tmp_path / "run", tmp_path / "test.json"
    made = run_cli(
        ["run", "--split", "test", "--llm", "random", "--limit", "4", "--out", str(run_dir), "--quiet"], env, tmp_path
    )
    assert made.returncode == 0, made.stderr
    assert f"next: `mapgpt export {run_dir} --out submission.json`" in made.stderr
    assert "mapgpt score" not in made.stderr
    exported = run_cli(["export", str(run_dir), "--out", str(out)], env, tmp_path)
    assert exported.returncode == 0, exported.stderr
    split = json.loads((data_dir / "R2R" / "R2R_test.json").read_text())
    ids = [f"{item['path_id']}_{k}" for item in split for k in range(len(item["instructions"]))]
    entries = json.loads(out.read_text())
    assert [e["instr_id"] for e in entries] == ids[:4]
    assert f"holds 4 of the {len(ids)} episodes of r2r test; a leaderboard expects all of them" in exported.stderr
    # A test split cannot be scored here: the file is for the leaderboard.
    scored = run_cli(["score", str(out), "--split", "test"], env, tmp_path)
    assert scored.returncode == 1 and "has no ground-truth goals" in scored.stderr


def test_export_refuses_an_empty_run_and_a_file_inside_the_run(data_dir: Path, tmp_path: Path) -> None:
    env, run_dir = _env(data_dir), tmp_path / "run"
    made = run_cli(["run", "--llm", "oracle", "--limit", "1", "--out", str(run_dir), "--quiet"], env, tmp_path)
    assert made.returncode == 0, made.stderr
    inside = run_cli(["export", str(run_dir), "--out", str(run_dir / "sub.json")], env, tmp_path)
    assert (
        inside.returncode == 1
        and inside.stderr.startswith("error: --out ")
        and "outside the run directory" in inside.stderr
    )
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "manifest.json").write_text((run_dir / "manifest.json").read_text())
    empty = run_cli(["export", str(tmp_path / "empty"), "--out", str(tmp_path / "x.json")], env, tmp_path)
    assert empty.returncode == 1 and "holds no finished episode yet; nothing to export" in empty.stderr
    assert len(empty.stderr.strip().splitlines()) == 1 and not (tmp_path / "x.json").exists()
