"""Episode loading on the real annotations: official ids, split sizes, seeded subsets, errors."""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from pathlib import Path

import pytest

from mapgpt_cli.data.episodes import load_episodes, select_episodes
from mapgpt_cli.data.paths import resolve_data_dir
from mapgpt_cli.errors import DataError


def _digest(episodes) -> str:
    return hashlib.sha256(",".join(e.instr_id for e in episodes).encode()).hexdigest()[:16]


def test_r2r_val_unseen_expands_per_instruction_with_official_ids(data_dir: Path) -> None:
    episodes = load_episodes(data_dir, "r2r", "val_unseen")
    assert len(episodes) == 2349
    assert len({e.scan for e in episodes}) == 11
    first = episodes[0]
    assert first.instr_id == "4332_0" and first.scan == "8194nk5LbLH"
    assert first.start_viewpoint == first.gt_path[0] == "c9e8dc09263e4d0da77d16de0ecddd39"
    assert first.goal_viewpoint == "6776097c17ed4b93aee61704eb32f06c"
    assert [e.instr_id for e in episodes[:3]] == ["4332_0", "4332_1", "4332_2"]


def test_reverie_goal_viewpoints_come_from_the_object_annotations(data_dir: Path) -> None:
    episodes = load_episodes(data_dir, "reverie", "val_unseen")
    assert len(episodes) == 3521
    ep = episodes[0]
    assert ep.instr_id == "4634_215_0" and ep.target_obj_id == "215"
    bbox = json.loads((data_dir / "REVERIE" / "bbox" / f"{ep.scan}.json").read_text())
    # The official rule: an entry counts only with a non-empty visible_pos.
    expected = {vp for vp, objects in bbox.items() if objects.get("215", {}).get("visible_pos")}
    assert set(ep.goal_viewpoints) == expected
    # 272 of the 3521 targets also have empty entries somewhere: those viewpoints are no goals.
    boxes = {
        scan: json.loads((data_dir / "REVERIE" / "bbox" / f"{scan}.json").read_text())
        for scan in {e.scan for e in episodes}
    }
    fewer = [e for e in episodes if len(e.goal_viewpoints) < sum(e.target_obj_id in o for o in boxes[e.scan].values())]
    assert len(fewer) == 272
    # In the original release every val path ends where the target is visible.
    assert all(e.gt_path[-1] in e.goal_viewpoints for e in episodes)


def _write_reverie(root: Path, annotations: dict) -> None:
    (root / "REVERIE" / "bbox").mkdir(parents=True)
    (root / "REVERIE" / "bbox" / "toy.json").write_text(json.dumps(annotations))
    record = {"id": "7_3", "path_id": 7, "scan": "toy", "objId": 3, "heading": 0.5, "path": ["a", "b"]}
    (root / "REVERIE" / "REVERIE_val_unseen.json").write_text(json.dumps([record | {"instructions": ["go"]}]))


def _entry(views: list[int]) -> dict:
    return {"name": "sofa", "visible_pos": views, "bbox2d": [[0, 0, 5, 5] for _ in views]}


def test_reverie_goals_leave_out_entries_with_an_empty_visible_pos(tmp_path: Path) -> None:
    # Official eval_release.py / MapGPT load_obj2vps: an entry without visible views is no goal.
    _write_reverie(tmp_path, {"a": {"3": _entry([])}, "b": {"3": _entry([4, 16])}, "c": {"3": _entry([])}, "d": {}})
    (episode,) = load_episodes(tmp_path, "reverie", "val_unseen")
    assert episode.goal_viewpoints == ("b",)


def test_reverie_target_with_only_empty_entries_is_visible_from_nowhere(tmp_path: Path) -> None:
    _write_reverie(tmp_path, {"a": {"3": _entry([])}, "b": {"3": _entry([]), "4": _entry([1])}})
    with pytest.raises(DataError, match="target object 3 of episode 7_3 is visible from no viewpoint"):
        load_episodes(tmp_path, "reverie", "val_unseen")


def test_72scenes_subset_is_216_episodes_three_per_scene_and_stable(data_dir: Path) -> None:
    subset = load_episodes(data_dir, "r2r", "72scenes")
    assert len(subset) == 216 and len({e.instr_id for e in subset}) == 216
    assert set(Counter(e.scan for e in subset).values()) == {3}
    # Recorded once: the same seed must give the same subset on every machine.
    assert _digest(subset) == "a703fe6942d72b09"
    assert _digest(load_episodes(data_dir, "r2r", "72scenes", seed=1)) != _digest(subset)


def test_reverie_val_unseen_500_is_stable(data_dir: Path) -> None:
    subset = load_episodes(data_dir, "reverie", "val_unseen_500")
    assert len(subset) == 500 and len({e.instr_id for e in subset}) == 500
    assert _digest(subset) == "c352e733f16d7d8a"


def test_test_split_has_no_goal(data_dir: Path) -> None:
    episodes = load_episodes(data_dir, "r2r", "test")
    assert episodes and not episodes[0].has_goal


@pytest.mark.parametrize(
    "dataset, split, message",
    [
        ("r2r", "val_unknown", "unknown split 'val_unknown'"),
        ("r3r", "val_unseen", "unknown dataset 'r3r'"),
        ("reverie", "train", "use --dataset reverie-v2"),
    ],
)
def test_bad_splits_name_the_problem(data_dir: Path, dataset: str, split: str, message: str) -> None:
    with pytest.raises(DataError, match=message):
        load_episodes(data_dir, dataset, split)


def test_select_episodes_by_id_and_limit(data_dir: Path) -> None:
    episodes = load_episodes(data_dir, "r2r", "val_unseen")
    assert [e.instr_id for e in select_episodes(episodes, ["4332_2", "4332_0"])] == ["4332_2", "4332_0"]
    assert len(select_episodes(episodes, limit=5)) == 5
    with pytest.raises(DataError, match="unknown episode id"):
        select_episodes(episodes, ["nope_0"])
    with pytest.raises(DataError, match="positive"):
        select_episodes(episodes, limit=0)


def test_truncated_annotation_file_is_a_named_error(tmp_path: Path, data_dir: Path) -> None:
    (tmp_path / "connectivity").mkdir()
    (tmp_path / "R2R").mkdir()
    text = (data_dir / "R2R" / "R2R_val_seen.json").read_text()
    (tmp_path / "R2R" / "R2R_val_seen.json").write_text(text[: len(text) // 2])
    with pytest.raises(DataError, match=r"R2R_val_seen.json is not valid JSON"):
        load_episodes(tmp_path, "r2r", "val_seen")


def test_data_dir_resolution(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MAPGPT_DATA", str(tmp_path / "absent"))
    with pytest.raises(DataError, match="does not exist"):
        resolve_data_dir()
    monkeypatch.setenv("MAPGPT_DATA", str(tmp_path))
    with pytest.raises(DataError, match="no connectivity"):
        resolve_data_dir()
    (tmp_path / "connectivity").mkdir()
    assert resolve_data_dir() == tmp_path
    assert resolve_data_dir(tmp_path / "x", must_exist=False) == tmp_path / "x"


def test_misspelled_split_or_dataset_suggests_the_closest(tmp_path: Path) -> None:
    with pytest.raises(
        DataError, match=r"unknown split 'val_unsen' for r2r \(did you mean val_unseen\?\); choose one of"
    ):
        load_episodes(tmp_path, "r2r", "val_unsen")
    with pytest.raises(DataError, match=r"unknown dataset 'revere' \(did you mean reverie\?\); choose one of r2r"):
        load_episodes(tmp_path, "revere", "val_unseen")
    with pytest.raises(DataError) as far:
        load_episodes(tmp_path, "r2r", "everything")
    assert "did you mean" not in str(far.value)
