"""What a run directory holds is what its selection says: shards, widened and narrowed selections, bad --out."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mapgpt_cli.config import AgentConfig, RunConfig
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.runs.execute import default_run_dir, execute_run
from mapgpt_cli.runs.merge import load_shard_runs, merge_runs
from mapgpt_cli.runs.scoring import score_run
from mapgpt_cli.runs.store import load_run
from tests.support.cli import run_mapgpt


def _ids(run_dir: Path) -> list[str]:
    return [line["instr_id"] for line in load_run(run_dir).episodes]


def test_default_directories_differ_by_selection():
    names = {
        default_run_dir(RunConfig(limit=50)),
        default_run_dir(RunConfig(limit=100)),
        default_run_dir(RunConfig()),
        default_run_dir(RunConfig(shard="1/2")),
        default_run_dir(RunConfig(shard="2/2")),
        default_run_dir(RunConfig(episode_ids=("a_0", "b_0"))),
    }
    assert len(names) == 6
    assert default_run_dir(RunConfig(limit=50, shard="2/8")).name.endswith("-limit50-shard2of8")


def test_sharded_runs_merge_to_the_scores_of_the_whole_run(tmp_path, data_dir):
    base = dict(split="val_unseen", data_dir=data_dir, agent=AgentConfig(llm="heuristic"), limit=25)
    whole = execute_run(RunConfig(**base, out=tmp_path / "whole"))
    shard_dirs = [tmp_path / f"s{i}" for i in (1, 2, 3)]
    for i, out in enumerate(shard_dirs, start=1):
        execute_run(RunConfig(**base, shard=f"{i}/3", out=out))
    parts = [_ids(d) for d in shard_dirs]
    assert sorted(sum(parts, [])) == sorted(_ids(tmp_path / "whole"))
    assert [len(p) for p in parts] == [9, 8, 8]
    assert json.loads((shard_dirs[1] / "manifest.json").read_text())["selection"]["shard"] == "2/3"
    merged = score_run(merge_runs(load_shard_runs(shard_dirs)))
    alone = score_run(whole.run)
    assert merged.summary == alone.summary
    with pytest.raises(ConfigError, match="shard 3/3 missing"):
        merge_runs(load_shard_runs(shard_dirs[:2]))


def test_a_selection_that_leaves_out_finished_episodes_is_refused_a_wider_one_extends(tmp_path):
    out = tmp_path / "run"
    execute_run(RunConfig(agent=AgentConfig(llm="stop"), limit=3, out=out))
    execute_run(RunConfig(agent=AgentConfig(llm="stop"), limit=5, out=out))
    assert len(_ids(out)) == 5
    with pytest.raises(ConfigError, match="already holds 2 finished episodes this selection leaves out .*--limit 5"):
        execute_run(RunConfig(agent=AgentConfig(llm="stop"), limit=3, out=out))
    assert len(_ids(out)) == 5 and json.loads((out / "manifest.json").read_text())["selection"]["limit"] == 5


def test_out_that_is_a_file_is_one_line(tmp_path):
    target = tmp_path / "file.txt"
    target.write_text("x")
    with pytest.raises(ConfigError, match="--out .*file.txt is a file, not a folder"):
        execute_run(RunConfig(agent=AgentConfig(llm="stop"), limit=1, out=target))


def test_a_run_failing_before_its_first_episode_leaves_no_directory(tmp_path):
    out = tmp_path / "run"
    images = tmp_path / "images"
    images.mkdir()  # exists, but holds no image: the first prompt fails on a missing file
    args = ["run", "--llm", "openai:m", "--observations", "images"]
    args += ["--images", str(images), "--base-url", "http://127.0.0.1:9/v1", "--limit", "1", "--out", str(out)]
    result = run_mapgpt(*args)
    assert result.returncode == 1 and result.stderr.startswith("error: image ") and "is missing" in result.stderr
    assert not out.exists()
