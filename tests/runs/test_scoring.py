"""Scoring run directories: dataset and split from the manifest, partial runs, bad folders."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.runs.scoring import ScoreOptions, score_path
from tests.support.trajectories import oracle_entries


@pytest.fixture(scope="module")
def r2r_episodes(data_dir: Path):
    return load_episodes(data_dir, "r2r", "val_unseen")


def write(path: Path, payload) -> Path:
    path.write_text(json.dumps(payload))
    return path


def write_run(folder: Path, entries: list[dict], **manifest) -> Path:
    folder.mkdir()
    write(folder / "manifest.json", {"config": {}, "dataset": "r2r", "split": "val_unseen", **manifest})
    (folder / "episodes.jsonl").write_text("".join(json.dumps(e) + "\n" for e in entries))
    return folder


def test_run_directory_takes_dataset_and_split_from_its_manifest(tmp_path: Path, data_dir: Path, r2r_episodes) -> None:
    run = write_run(tmp_path / "run", oracle_entries(data_dir, r2r_episodes[:5]), data_dir=str(data_dir))
    report = score_path(run, ScoreOptions(allow_partial=True, data_dir=data_dir))
    assert (report.name, report.dataset, report.split, report.summary["episodes"]) == ("run", "r2r", "val_unseen", 5)
    with pytest.raises(DataError, match="--allow-partial"):
        score_path(run, ScoreOptions(data_dir=data_dir))
    with pytest.raises(ConfigError, match="--split val_seen"):
        score_path(run, ScoreOptions(split="val_seen", data_dir=data_dir, allow_partial=True))


def test_run_directory_with_reverie_manifest(tmp_path: Path, data_dir: Path) -> None:
    episodes = load_episodes(data_dir, "reverie", "val_seen")[:4]
    entries = [
        {"instr_id": ep.instr_id, "trajectory": [[v, 0.0, 0.0] for v in ep.gt_path], "metrics": None} for ep in episodes
    ]
    run = write_run(tmp_path / "rev", entries, dataset="reverie", split="val_seen")
    report = score_path(run, ScoreOptions(allow_partial=True, data_dir=data_dir))
    assert (report.dataset, report.split, report.summary["sr"]) == ("reverie", "val_seen", 100.0)


def test_folder_without_manifest_is_not_a_run(tmp_path: Path, data_dir: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="not a run directory"):
        score_path(tmp_path / "empty", ScoreOptions(data_dir=data_dir))
    with pytest.raises(DataError, match="does not exist"):
        score_path(tmp_path / "nothing.json", ScoreOptions(data_dir=data_dir))


def test_limited_run_expects_only_what_it_selected(tmp_path: Path, data_dir: Path, r2r_episodes) -> None:
    entries = oracle_entries(data_dir, r2r_episodes[:5])
    selection = {"limit": 5, "episodes": [], "count": 5}
    finished = score_path(write_run(tmp_path / "done", entries, selection=selection), ScoreOptions(data_dir=data_dir))
    assert (finished.split_size, finished.missing_ids, finished.summary["episodes"]) == (5, (), 5)
    unfinished = write_run(tmp_path / "cut", entries[:3], selection=selection)
    with pytest.raises(DataError, match="2 of the 5 selected episodes of r2r val_unseen have no trajectory"):
        score_path(unfinished, ScoreOptions(data_dir=data_dir))
    partial = score_path(unfinished, ScoreOptions(data_dir=data_dir, allow_partial=True))
    assert partial.missing_ids == tuple(e["instr_id"] for e in entries[3:]) and partial.split_size == 5


def test_run_over_chosen_ids_expects_those_ids(tmp_path: Path, data_dir: Path, r2r_episodes) -> None:
    chosen = [r2r_episodes[9], r2r_episodes[2], r2r_episodes[40]]
    selection = {"limit": None, "episodes": [e.instr_id for e in chosen], "count": 3}
    run = write_run(tmp_path / "ids", oracle_entries(data_dir, chosen[:2]), selection=selection)
    report = score_path(run, ScoreOptions(data_dir=data_dir, allow_partial=True))
    assert (report.missing_ids, report.split_size) == ((chosen[2].instr_id,), 3)
