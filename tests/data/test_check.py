"""`check_data` on the real data folder and on small hand-made folders with one fault each."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mapgpt_cli.data.check import check_data
from mapgpt_cli.errors import DataError

SCAN_A, SCAN_B = "gZ6f7yhEvPG", "YmJkqBEsHnH"


@pytest.mark.slow
def test_real_data_counts_and_integrity(data_dir: Path) -> None:
    report = check_data(data_dir)
    assert report.ok and report.problems == () and report.warnings == ()
    val_unseen = report.split("r2r", "val_unseen")
    assert (val_unseen.paths, val_unseen.instructions, len(val_unseen.scans)) == (783, 2349, 11)
    reverie = report.split("reverie", "val_unseen")
    assert (reverie.paths, reverie.instructions, len(reverie.scans)) == (1328, 3521, 10)
    seen = report.split("reverie", "val_seen")
    assert (seen.paths, seen.instructions) == (515, 1423)
    v2 = report.split("reverie-v2", "val_unseen")
    assert (v2.paths, v2.instructions) == (1292, 3433)
    assert [(s.dataset, s.split) for s in report.splits] == [
        ("r2r", "train"),
        ("r2r", "val_seen"),
        ("r2r", "val_unseen"),
        ("r2r", "test"),
        ("reverie", "val_seen"),
        ("reverie", "val_unseen"),
        ("reverie", "test"),
        ("reverie-v2", "train"),
        ("reverie-v2", "val_seen"),
        ("reverie-v2", "val_unseen"),
        ("reverie-v2", "test"),
    ]
    assert len(report.scans.listed) == len(report.scans.graphs) == len(report.scans.bbox) == 90
    assert report.scans.missing_graphs == report.scans.missing_bbox == ()
    assert check_data(data_dir, strict=True).ok


def _episode(scan: str, path_id: int, path: list[str], n_instructions: int, obj_id: int | None = None) -> dict:
    record = {
        "scan": scan,
        "path_id": path_id,
        "path": path,
        "heading": 0.0,
        "instructions": [f"go {k}" for k in range(n_instructions)],
    }
    if obj_id is not None:
        record.update(id=f"{path_id}_{obj_id}", objId=obj_id)
    return record


@pytest.fixture()
def mini(data_dir: Path, tmp_path: Path) -> Path:
    """A data folder with two real scans and hand-made R2R / REVERIE episode files over them."""
    root = tmp_path / "data"
    (root / "connectivity").mkdir(parents=True)
    (root / "R2R").mkdir()
    (root / "REVERIE" / "bbox").mkdir(parents=True)
    viewpoints = {}
    for scan in (SCAN_A, SCAN_B):
        shutil.copyfile(
            data_dir / "connectivity" / f"{scan}_connectivity.json", root / "connectivity" / f"{scan}_connectivity.json"
        )
        shutil.copyfile(data_dir / "REVERIE" / "bbox" / f"{scan}.json", root / "REVERIE" / "bbox" / f"{scan}.json")
        viewpoints[scan] = sorted(json.loads((data_dir / "REVERIE" / "bbox" / f"{scan}.json").read_text()))
    (root / "connectivity" / "scans.txt").write_text(f"{SCAN_A}\n{SCAN_B}\n")
    r2r = [_episode(SCAN_A, 1, viewpoints[SCAN_A][:2], 3), _episode(SCAN_B, 2, viewpoints[SCAN_B][:3], 2)]
    (root / "R2R" / "R2R_val_unseen.json").write_text(json.dumps(r2r))
    reverie = [_episode(SCAN_B, 3, viewpoints[SCAN_B][:2], 1, obj_id=7)]
    (root / "REVERIE" / "REVERIE_val_seen.json").write_text(json.dumps(reverie))
    return root


def _messages(report) -> list[str]:
    return [f"{f.path} {f.message}" for f in report.problems]


def test_a_consistent_subset_is_ok_and_absent_splits_are_only_listed(mini: Path) -> None:
    report = check_data(mini)
    assert report.ok, _messages(report)
    r2r = report.split("r2r", "val_unseen")
    assert (r2r.present, r2r.paths, r2r.instructions, r2r.scans) == (True, 2, 5, tuple(sorted((SCAN_A, SCAN_B))))
    assert report.split("reverie", "val_seen").instructions == 1
    assert not report.split("r2r", "train").present
    assert report.scans.graphs == report.scans.bbox == tuple(sorted((SCAN_A, SCAN_B)))
    # The copied graphs and object files are the published ones; the hand-made files are not.
    assert {w.path for w in report.warnings} == {
        "connectivity/scans.txt",
        "R2R/R2R_val_unseen.json",
        "REVERIE/REVERIE_val_seen.json",
    }
    strict = check_data(mini, strict=True)
    assert not strict.ok
    assert "R2R/R2R_train.json is missing; run `mapgpt data download` to fetch it" in _messages(strict)


def test_a_split_referencing_a_scan_without_graph_is_a_problem(mini: Path) -> None:
    (mini / "connectivity" / f"{SCAN_B}_connectivity.json").unlink()
    report = check_data(mini)
    assert not report.ok
    assert report.split("r2r", "val_unseen").missing_graphs == (SCAN_B,)
    assert report.split("reverie", "val_seen").missing_graphs == (SCAN_B,)
    assert report.scans.missing_graphs == (SCAN_B,)  # listed in scans.txt
    assert any(
        m.startswith("R2R/R2R_val_unseen.json references 1 scan(s) without a readable connectivity graph: YmJkqBEsHnH")
        for m in _messages(report)
    )


def test_reverie_needs_object_files_but_r2r_does_not(mini: Path) -> None:
    (mini / "REVERIE" / "bbox" / f"{SCAN_B}.json").unlink()
    report = check_data(mini)
    assert report.split("reverie", "val_seen").missing_bbox == (SCAN_B,)
    assert report.split("r2r", "val_unseen").missing_bbox == ()
    assert _messages(report) == [
        "REVERIE/REVERIE_val_seen.json references 1 scan(s) without a readable object file in REVERIE/bbox/: YmJkqBEsHnH"
    ]


def test_a_truncated_graph_is_named_and_its_scan_counts_as_missing(mini: Path) -> None:
    graph = mini / "connectivity" / f"{SCAN_A}_connectivity.json"
    graph.write_bytes(graph.read_bytes()[:500])
    report = check_data(mini)
    messages = _messages(report)
    assert messages[0].startswith(f"connectivity/{SCAN_A}_connectivity.json is not valid JSON (line 1, column 501")
    assert report.scans.graphs == (SCAN_B,)
    assert report.split("r2r", "val_unseen").missing_graphs == (SCAN_A,)
    assert any(
        w.path == f"connectivity/{SCAN_A}_connectivity.json" and "differs from the published release" in w.message
        for w in report.warnings
    )


def test_a_graph_with_a_dangling_reference_is_a_problem(mini: Path) -> None:
    graph = mini / "connectivity" / f"{SCAN_A}_connectivity.json"
    records = json.loads(graph.read_text())
    records[0]["unobstructed"] = records[0]["unobstructed"][:-1]
    graph.write_text(json.dumps(records))
    report = check_data(mini)
    assert any(
        "'unobstructed' flags" in m and m.startswith(f"connectivity/{SCAN_A}_connectivity.json")
        for m in _messages(report)
    )


def test_malformed_annotation_files_are_named(mini: Path) -> None:
    (mini / "R2R" / "R2R_val_unseen.json").write_text(json.dumps({"scan": SCAN_A}))
    (mini / "REVERIE" / "REVERIE_val_seen.json").write_text(json.dumps([{"path": []}]))
    report = check_data(mini)
    assert not report.split("r2r", "val_unseen").readable
    assert _messages(report) == [
        "R2R/R2R_val_unseen.json is not an episode file (the file must hold a JSON list of episodes)",
        "REVERIE/REVERIE_val_seen.json is not an episode file (a record lacks 'scan')",
    ]


def test_a_folder_without_annotations_or_graphs_is_a_problem(tmp_path: Path) -> None:
    report = check_data(tmp_path)
    assert [f.path for f in report.problems] == ["connectivity", "."]
    with pytest.raises(DataError, match="does not exist"):
        check_data(tmp_path / "nowhere")


def test_interrupted_downloads_and_changed_files_are_warnings(mini: Path, data_dir: Path) -> None:
    (mini / "R2R" / "R2R_train.json.part").write_bytes(b"[{")
    shutil.copyfile(data_dir / "connectivity" / "README.md", mini / "connectivity" / "README.md")
    report = check_data(mini)
    assert report.ok
    paths = {w.path: w.message for w in report.warnings}
    assert paths["R2R/R2R_train.json.part"].startswith("is an interrupted download")
    assert "connectivity/README.md" not in paths  # identical to the published file
    assert paths["connectivity/scans.txt"].startswith("differs from the published release")


def test_graphs_listed_in_scans_txt_but_used_by_no_split_are_only_a_warning(mini: Path, data_dir: Path) -> None:
    # As after `mapgpt data download --scans ...`: the published scans.txt lists all 90 scans.
    shutil.copyfile(data_dir / "connectivity" / "scans.txt", mini / "connectivity" / "scans.txt")
    report = check_data(mini)
    assert report.ok
    assert len(report.scans.missing_graphs) == 88
    assert any(
        w.path == "connectivity" and w.message.startswith("lacks the graphs of 88 scan(s) listed in scans.txt")
        for w in report.warnings
    )


def test_checking_the_data_folder_does_not_import_the_http_client():
    # `mapgpt data check` must work (and start fast) without the downloader's HTTP stack.
    code = "import sys, mapgpt_cli.data.check, mapgpt_cli.data; print('httpx' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
