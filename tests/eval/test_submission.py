"""Reading submissions and run directories, and scoring them against a split."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.eval.submission import (
    DuplicateEntryWarning,
    parse_submission,
    read_submission,
    score_trajectories,
)
from mapgpt_cli.eval.summary import episodes_frame, summarize_lines, summary_frame
from tests.support.trajectories import oracle_entries


def write(path: Path, payload) -> Path:
    path.write_text(json.dumps(payload))
    return path


@pytest.fixture(scope="module")
def r2r_episodes(data_dir: Path):
    return load_episodes(data_dir, "r2r", "val_unseen")


# -- reading --------------------------------------------------------------------------------------
def test_reads_viewpoints_and_keeps_the_first_entry_of_an_id(tmp_path: Path) -> None:
    path = write(
        tmp_path / "sub.json",
        [
            {"instr_id": "1_0", "trajectory": [["a", 0.0, 0.0], ["a", 0.5, 0.0], ["b", 0.5, 0.0]]},
            {"instr_id": "1_1", "trajectory": [["c", 0.0, 0.0]]},
            {"instr_id": "1_0", "trajectory": [["z", 0.0, 0.0]]},
        ],
    )
    with pytest.warns(DuplicateEntryWarning, match="1_0"):
        trajectories = read_submission(path)
    assert trajectories == {"1_0": ["a", "a", "b"], "1_1": ["c"]}
    assert parse_submission(path).duplicate_ids == ("1_0",)


@pytest.mark.parametrize(
    ("content", "fragment"),
    [
        ('[{"instr_id": "1_0", "trajectory": [["a", 0, 0]]', "not valid JSON"),  # truncated
        ("instr_id,trajectory\n1_0,a", "not valid JSON"),  # a CSV by mistake
        ("\x00\x01garbage", "cannot be read"),  # binary
        ('{"instr_id": "1_0"}', "must hold a JSON list"),
        ('[{"instr_id": "1_0"}]', "entry 0 must be an object with 'instr_id' and 'trajectory'"),
        ('[["1_0", []]]', "entry 0 must be an object"),
        ('[{"instr_id": "1_0", "trajectory": "a"}]', "'trajectory' must be a list"),
        ('[{"instr_id": "1_0", "trajectory": [[3, 0, 0]]}]', "trajectory entry 0"),
        ('[{"instr_id": null, "trajectory": []}]', "instr_id None"),
    ],
)
def test_bad_files_raise_data_error_naming_the_file(tmp_path: Path, content: str, fragment: str) -> None:
    path = tmp_path / "broken.json"
    path.write_text(content)
    with pytest.raises(DataError) as info:
        parse_submission(path)
    assert str(path) in str(info.value) and fragment in str(info.value)


def test_missing_file_is_a_data_error(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="missing"):
        parse_submission(tmp_path / "absent.json")


# -- scoring a split ----------------------------------------------------------------------------
def test_scores_every_episode_of_the_split(data_dir: Path, r2r_episodes) -> None:
    trajectories = {e["instr_id"]: [t[0] for t in e["trajectory"]] for e in oracle_entries(data_dir, r2r_episodes)}
    report = score_trajectories(data_dir, "r2r", "val_unseen", trajectories, name="oracle")
    assert report.summary["episodes"] == 2349 == report.split_size
    assert report.summary["sr"] == 100.0 and report.summary["spl"] == pytest.approx(100.0)
    assert report.missing_ids == () and report.unknown_ids == ()
    per_scan = report.by("scan")
    assert sum(s["episodes"] for s in per_scan.values()) == 2349 and len(per_scan) == 11
    frame = episodes_frame(report.metrics)
    assert len(frame) == 2349 and frame["success"].sum() == 2349
    assert list(summary_frame(report.metrics).index) == sorted(per_scan)


def test_unknown_and_missing_ids_fail_unless_partial(data_dir: Path, r2r_episodes) -> None:
    some = oracle_entries(data_dir, r2r_episodes[:3])
    trajectories = {e["instr_id"]: [t[0] for t in e["trajectory"]] for e in some}
    with pytest.raises(DataError) as info:
        score_trajectories(data_dir, "r2r", "val_unseen", trajectories)
    assert "2346 of the 2349" in str(info.value) and "--allow-partial" in str(info.value)

    stranger = dict(trajectories, **{"999999_0": ["x"], "999999_1": ["y"]})
    with pytest.raises(DataError) as info:
        score_trajectories(data_dir, "r2r", "val_unseen", stranger)
    assert "999999_0" in str(info.value) and "not in r2r val_unseen" in str(info.value)

    report = score_trajectories(data_dir, "r2r", "val_unseen", stranger, allow_partial=True)
    assert report.summary["episodes"] == 3 and report.summary["sr"] == 100.0
    assert len(report.missing_ids) == 2346 and set(report.unknown_ids) == {"999999_0", "999999_1"}


def test_nothing_in_common_with_the_split_fails_even_when_partial(data_dir: Path) -> None:
    with pytest.raises(DataError, match="no trajectory matches"):
        score_trajectories(data_dir, "r2r", "val_seen", {"1_0": ["x"]}, allow_partial=True)


def test_test_split_and_unknown_split_are_refused(data_dir: Path) -> None:
    with pytest.raises(DataError, match="no ground-truth goals"):
        score_trajectories(data_dir, "r2r", "test", {})
    with pytest.raises(DataError, match="unknown split 'val_nowhere'"):
        score_trajectories(data_dir, "r2r", "val_nowhere", {})
    with pytest.raises(ConfigError, match="REVERIE SPL"):
        score_trajectories(data_dir, "reverie", "val_unseen", {}, reverie_spl="best")


def test_missing_data_folder_is_a_data_error(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="does not exist"):
        score_trajectories(tmp_path / "no-data", "r2r", "val_unseen", {})


def test_reverie_scores_use_goal_viewpoints(data_dir: Path) -> None:
    episodes = load_episodes(data_dir, "reverie", "val_unseen")[:40]
    trajectories = {}
    for ep in episodes:
        trajectories[ep.instr_id] = list(ep.gt_path)  # the annotated paths end at goal viewpoints
    report = score_trajectories(data_dir, "reverie", "val_unseen", trajectories, allow_partial=True)
    assert report.summary["sr"] == 100.0 and report.summary["spl"] == pytest.approx(100.0)
    stay = {ep.instr_id: [ep.start_viewpoint] for ep in episodes}
    stayed = score_trajectories(data_dir, "reverie", "val_unseen", stay, allow_partial=True)
    assert stayed.summary["sr"] == 0.0 and stayed.summary["ne"] > 0.0


def test_summarize_lines_reads_run_records(data_dir: Path, r2r_episodes) -> None:
    entries = oracle_entries(data_dir, r2r_episodes[:4])
    report = score_trajectories(
        data_dir,
        "r2r",
        "val_unseen",
        {e["instr_id"]: [t[0] for t in e["trajectory"]] for e in entries},
        allow_partial=True,
    )
    lines = [{"instr_id": m.instr_id, "metrics": m.as_dict()} for m in report.metrics] + [
        {"instr_id": "t", "metrics": None}
    ]
    assert summarize_lines(lines) == report.summary
