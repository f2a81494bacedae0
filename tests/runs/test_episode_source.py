"""`mapgpt run --episodes-file`: a file's own episodes scored against its own paths, resumable; or ids within a split."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from mapgpt_cli.config import AgentConfig, Dataset, ImageOverflow, RunConfig
from mapgpt_cli.data.episodes_file import FILE_SPLIT
from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.runs.episode_source import resolve_episodes_file
from mapgpt_cli.runs.execute import default_run_dir, execute_run
from mapgpt_cli.runs.retry_failed import retry_config
from mapgpt_cli.runs.scoring import score_path
from tests.data.test_episodes_file import annotation_file


def _config(data_dir: Path, episodes_file: Path, out: Path, **kwargs) -> RunConfig:
    return RunConfig(agent=AgentConfig(llm="oracle"), data_dir=data_dir, episodes_file=episodes_file, out=out, **kwargs)


def test_the_oracle_scores_100_against_the_files_own_paths(data_dir, tmp_path):
    path, items = annotation_file(data_dir, tmp_path)
    result = execute_run(_config(data_dir, path, tmp_path / "run"))
    ids = [line["instr_id"] for line in result.run.episodes]
    assert ids == [f"{item['path_id']}_{j}" for item in items for j in range(len(item["instructions"]))]
    assert result.summary["sr"] == 100.0 and result.summary["episodes"] == len(ids)
    # The hand-made 9990001_0 ends at 4332's start: its own goal, not any split's.
    made = next(line for line in result.run.episodes if line["instr_id"] == "9990001_0")
    assert made["trajectory"][-1][0] == items[0]["path"][0]
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["split"] == FILE_SPLIT and manifest["config"]["episodes_file"] == str(path.resolve())
    assert manifest["episodes_file"] == {
        "path": str(path.resolve()),
        "sha256": manifest["config"]["episodes_file_sha256"],
    }
    # `mapgpt score RUN` reads the file the manifest names.
    report = score_path(tmp_path / "run")
    assert report.summary["sr"] == 100.0 and report.split_size == len(ids) and not report.missing_ids


def test_a_resume_repeats_the_file_and_another_file_is_refused(data_dir, tmp_path):
    path, items = annotation_file(data_dir, tmp_path)
    config = _config(data_dir, path, tmp_path / "run")
    execute_run(replace(config, limit=2))
    resumed = execute_run(config)
    assert resumed.progress.skipped == 2 and resumed.progress.done == len(resumed.run.episodes)
    # A retry reads the file back from the manifest.
    assert retry_config(RunConfig(), tmp_path / "run").episodes_file == path.resolve()
    path.write_text(json.dumps(items[:1]))
    with pytest.raises(ConfigError, match="differs in: episodes_file_sha256"):
        execute_run(config)
    with pytest.raises(DataError, match="has changed since the run was made"):
        score_path(tmp_path / "run")
    other = tmp_path / "other.json"
    other.write_text(json.dumps(items))
    with pytest.raises(ConfigError, match="differs in: episodes_file"):
        execute_run(replace(config, episodes_file=other))


def test_a_list_of_ids_selects_within_the_split(data_dir, tmp_path):
    ids = tmp_path / "ids.json"
    ids.write_text('["4332_2", "4332_0"]')
    config = _config(data_dir, ids, tmp_path / "run", split="val_unseen")
    assert resolve_episodes_file(config) == replace(config, episodes_file=None, episode_ids=("4332_2", "4332_0"))
    result = execute_run(config)
    assert [line["instr_id"] for line in result.run.episodes] == ["4332_2", "4332_0"]
    assert result.run.manifest["split"] == "val_unseen" and "episodes_file" not in result.run.manifest
    assert default_run_dir(replace(config, out=None)) == default_run_dir(
        replace(config, out=None, episodes_file=None, episode_ids=("4332_2", "4332_0"))
    )
    with pytest.raises(ConfigError, match="not both"):
        resolve_episodes_file(replace(config, episode_ids=("4332_1",)))


def test_a_file_with_its_own_episodes_refuses_a_split_and_another_dataset(data_dir, tmp_path):
    path, _ = annotation_file(data_dir, tmp_path)
    with pytest.raises(ConfigError, match="holds its own episodes; drop --split val_unseen"):
        resolve_episodes_file(_config(data_dir, path, tmp_path / "run", split="val_unseen"))
    with pytest.raises(ConfigError, match="drop --dataset reverie"):
        resolve_episodes_file(_config(data_dir, path, tmp_path / "run", dataset=Dataset.REVERIE))
    with pytest.raises(ConfigError, match="does not exist"):
        resolve_episodes_file(_config(data_dir, tmp_path / "absent.json", tmp_path / "run"))


def test_new_flags_stay_out_of_the_identity_at_their_defaults():
    assert "image_overflow" not in RunConfig().identity() and "episodes_file" not in RunConfig().identity()
    stop = RunConfig(agent=AgentConfig(llm="gpt-4o", image_overflow=ImageOverflow.STOP))
    assert stop.identity()["image_overflow"] == "stop"
    with pytest.raises(ConfigError, match="--image-overflow must be describe or stop"):
        AgentConfig(image_overflow="halt")
