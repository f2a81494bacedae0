"""REVERIE object annotations per view: readable names, salience order, missing and broken files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mapgpt_cli.data.objects import objects_at, objects_in_view, readable_name, sightings_at
from mapgpt_cli.errors import DataError


def _write_bbox(root: Path, scan: str, content: object) -> Path:
    folder = root / "REVERIE" / "bbox"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{scan}.json"
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    return path


def _obj(name: str, boxes: dict[int, tuple[int, int]]) -> dict:
    return {"name": name, "visible_pos": list(boxes), "bbox2d": [[3, 4, w, h] for w, h in boxes.values()]}


@pytest.fixture()
def toy(tmp_path: Path) -> Path:
    _write_bbox(
        tmp_path,
        "toy",
        {
            "vp1": {
                "1": _obj("kitchen#cabinet", {0: (10, 10), 12: (100, 50)}),  # 5000 px in view 12
                "2": _obj("chair", {12: (80, 80)}),  # 6400 px
                "3": _obj("chair", {12: (5, 5), 13: (300, 300)}),  # a second chair, small in view 12
                "4": _obj("wall##object", {}),  # annotated here but inside none of the 36 views
                "5": _obj("lamp", {13: (10, 30)}),
            },
            "vp2": {},
        },
    )
    return tmp_path


def test_names_are_readable() -> None:
    assert readable_name("kitchen#cabinet") == "kitchen cabinet"
    assert readable_name("#wall##object#") == "wall object"


def test_objects_in_view_are_unique_and_most_salient_first(toy: Path) -> None:
    assert objects_in_view(toy, "toy", "vp1", 12) == ["chair", "kitchen cabinet"]
    assert objects_in_view(toy, "toy", "vp1", 13) == ["chair", "lamp"]
    assert objects_in_view(toy, "toy", "vp1", 0) == ["kitchen cabinet"]
    assert objects_in_view(toy, "toy", "vp1", 35) == []


def test_objects_at_ranks_by_the_largest_box_in_any_view(toy: Path) -> None:
    # chair: 90000 px in view 13; kitchen cabinet: 5000; lamp: 300; the unseen wall object is left out.
    assert objects_at(toy, "toy", "vp1") == ["chair", "kitchen cabinet", "lamp"]
    assert len(sightings_at(toy, "toy", "vp1")) == 5


def test_empty_and_unknown_viewpoints_and_scans_without_annotations(toy: Path) -> None:
    assert objects_at(toy, "toy", "vp2") == []
    assert objects_in_view(toy, "toy", "not-there", 12) == []
    assert objects_at(toy, "r2r_only_scan", "vp1") == []  # no bbox file at all
    with pytest.raises(ValueError, match="view index 36"):
        objects_in_view(toy, "toy", "vp1", 36)


def test_broken_files_raise_data_errors_naming_the_file(tmp_path: Path) -> None:
    path = _write_bbox(tmp_path, "cut", '{"vp1": {"1": {"name": "ch')
    with pytest.raises(DataError, match=f"{path}.*not valid JSON"):
        objects_at(tmp_path, "cut", "vp1")
    bad = {"vp1": {"7": {"name": "chair", "visible_pos": [1, 2], "bbox2d": [[0, 0, 1, 1]]}}}
    path = _write_bbox(tmp_path, "mismatch", bad)
    with pytest.raises(DataError, match=f"{path}: object 7 at viewpoint vp1 is malformed"):
        objects_at(tmp_path, "mismatch", "vp1")
    _write_bbox(tmp_path, "listy", [1, 2])
    with pytest.raises(DataError, match="keyed by viewpoint"):
        objects_at(tmp_path, "listy", "vp1")


def test_real_annotations(data_dir: Path) -> None:
    scan, viewpoint = "17DRP5sb8fy", "8ccf449f599a4cd88648e1d0ff39fdd0"
    raw = json.loads((data_dir / "REVERIE" / "bbox" / f"{scan}.json").read_text())[viewpoint]
    everywhere = objects_at(data_dir, scan, viewpoint)
    assert len(everywhere) == len(set(everywhere)) >= 10
    assert not any("#" in name for name in everywhere)
    # The largest box of the viewpoint names the first object.
    largest = max((w * h, rec["name"]) for rec in raw.values() for _, _, w, h in rec["bbox2d"])
    assert everywhere[0] == readable_name(largest[1])
    per_view = [objects_in_view(data_dir, scan, viewpoint, v) for v in range(36)]
    assert set().union(*map(set, per_view)) == set(everywhere)
    assert sum(map(len, per_view)) > len(everywhere)  # objects span several views
