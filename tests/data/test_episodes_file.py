"""--episodes-file: R2R-format annotation files (as MapGPT's released 72-scenes file) and id lists, read and checked."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.data.episodes_file import read_episodes_file, recorded_episodes
from mapgpt_cli.errors import DataError


def _val_unseen_items(data_dir: Path) -> list[dict]:
    return json.loads((data_dir / "R2R" / "R2R_val_unseen.json").read_text())


def annotation_file(data_dir: Path, folder: Path) -> tuple[Path, list[dict]]:
    """Two real val_unseen trajectories (with DUET's `instr_encodings`) and one hand-made item.

    The hand-made one walks 4332's path backwards under path_id 9990001, so its goal is 4332's start.
    """
    real = [dict(item, instr_encodings=[[101, 2000, 102]]) for item in _val_unseen_items(data_dir)[:2]]
    first = real[0]
    hand_made = {
        "scan": first["scan"],
        "path_id": 9990001,
        "path": list(reversed(first["path"])),
        "heading": 1.5,
        "instructions": ["Walk back the way you came and stop at the start. "],
    }
    items = [*real, hand_made]
    path = folder / "episodes.json"
    path.write_text(json.dumps(items))
    return path, items


def test_an_annotation_file_becomes_one_episode_per_instruction_with_official_ids(data_dir, tmp_path):
    path, items = annotation_file(data_dir, tmp_path)
    source = read_episodes_file(path, data_dir)
    assert source.is_annotations and len(source.sha256) == 64
    expected = [f"{item['path_id']}_{j}" for item in items for j in range(len(item["instructions"]))]
    assert [ep.instr_id for ep in source.episodes] == expected
    made = source.episodes[-1]
    assert (made.instr_id, made.goal_viewpoint, made.start_heading_rad) == ("9990001_0", items[0]["path"][0], 1.5)
    assert made.instruction == "Walk back the way you came and stop at the start. "  # the annotation's own text
    # The real items read exactly as the split's loader reads them.
    split = {ep.instr_id: ep for ep in load_episodes(data_dir, "r2r", "val_unseen")}
    assert all(ep == split[ep.instr_id] for ep in source.episodes[:-1])


def test_a_list_of_strings_is_a_list_of_instruction_ids(data_dir, tmp_path):
    path = tmp_path / "ids.json"
    path.write_text('["4332_0", "4332_2"]')
    source = read_episodes_file(path, data_dir)
    assert not source.is_annotations and source.instr_ids == ("4332_0", "4332_2") and source.episodes == ()


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ({"scan": "x"}, "must hold a non-empty JSON list"),
        ([], "must hold a non-empty JSON list"),
        (["4332_0", 7], 'item 1 is 7, expected an instruction id like "4332_0"'),
        ([{"scan": "8194nk5LbLH"}, "4332_0"], "item 0 has no 'path_id', 'path', 'heading', 'instructions'"),
        (
            [{"scan": "8194nk5LbLH", "path_id": 5, "heading": 0, "instructions": ["go"]}],
            r"item 0 \(path_id 5\) has no 'path'",
        ),
        (
            [{"scan": "8194nk5LbLH", "path_id": 5, "path": [], "heading": 0, "instructions": ["go"]}],
            "'path' must be a non-empty",
        ),
        (
            [{"scan": "noSuchScan", "path_id": 5, "path": ["a"], "heading": 0, "instructions": ["go"]}],
            "names scan 'noSuchScan'",
        ),
        (
            [{"scan": "8194nk5LbLH", "path_id": 5, "path": ["a"], "heading": "north", "instructions": ["go"]}],
            "'heading' must be",
        ),
    ],
)
def test_a_malformed_file_is_one_line_naming_the_file_and_the_item(data_dir, tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(content))
    with pytest.raises(DataError, match=message) as caught:
        read_episodes_file(path, data_dir)
    assert str(path) in str(caught.value) and "\n" not in str(caught.value)


def test_a_path_id_given_twice_and_a_missing_file_are_refused(data_dir, tmp_path):
    item = _val_unseen_items(data_dir)[0]
    path = tmp_path / "twice.json"
    path.write_text(json.dumps([item, item]))
    with pytest.raises(DataError, match=f"path_id {item['path_id']} appears twice"):
        read_episodes_file(path, data_dir)
    with pytest.raises(DataError, match="does not exist"):
        read_episodes_file(tmp_path / "absent.json", data_dir)


def test_recorded_episodes_refuse_a_file_changed_since_the_run(data_dir, tmp_path):
    path, _ = annotation_file(data_dir, tmp_path)
    source = read_episodes_file(path, data_dir)
    manifest = {
        "dataset": "r2r",
        "split": "episodes-file",
        "episodes_file": {"path": str(path), "sha256": source.sha256},
    }
    assert recorded_episodes(manifest, data_dir) == list(source.episodes)
    path.write_text(path.read_text().replace("stop at the start", "stop at the door"))
    with pytest.raises(DataError, match="has changed since the run was made"):
        recorded_episodes(manifest, data_dir)
