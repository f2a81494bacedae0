"""`--views needed` is exactly the set of views the simulator's MapGPT candidates use."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.sim.geometry import VIEW_COUNT
from mapgpt_cli.views.select import needed_views, resolve_scans, select_views


def test_needed_views_equal_the_simulators_candidate_views(data_dir: Path, golden_dir: Path) -> None:
    with gzip.open(golden_dir / "candidates_sample.jsonl.gz", "rt") as handle:
        lines = [json.loads(line) for line in handle]
    assert len(lines) == 86
    by_scan: dict[str, dict[str, tuple[int, ...]]] = {}
    for line in lines:
        views = by_scan.setdefault(line["scan"], needed_views(data_dir, line["scan"]))
        expected = tuple(sorted({c["pointId"] for c in line["candidates"]}))
        assert views[line["viewpoint"]] == expected, (line["scan"], line["viewpoint"])
    counts = [len(v) for views in by_scan.values() for v in views.values()]
    assert 3 <= sum(counts) / len(counts) <= 6  # about 4-5 of the 36 views


def test_all_is_the_full_sweep_and_viewpoints_filter(data_dir: Path) -> None:
    scan = "gZ6f7yhEvPG"
    everything = select_views(data_dir, [scan], "all")
    assert len(everything) == 8 and all(v.view_indices == tuple(range(VIEW_COUNT)) for v in everything)
    one = select_views(data_dir, [scan], "needed", [everything[0].viewpoint])
    assert [v.viewpoint for v in one] == [everything[0].viewpoint]
    assert one[0].rotation == everything[0].rotation


def test_unknown_viewpoint_and_mode_are_config_errors(data_dir: Path) -> None:
    with pytest.raises(ConfigError, match="is not an included viewpoint"):
        select_views(data_dir, ["gZ6f7yhEvPG"], "needed", ["deadbeef"])
    with pytest.raises(ConfigError, match="unknown --views"):
        select_views(data_dir, ["gZ6f7yhEvPG"], "some")


def test_scans_come_from_the_split_or_the_flag(data_dir: Path) -> None:
    assert resolve_scans(data_dir, "r2r", None, ["b", "a", "b"]) == ["b", "a"]
    scans = resolve_scans(data_dir, "r2r", "val_unseen", None)
    assert len(scans) == 11 and scans == sorted(scans)
    with pytest.raises(ConfigError):
        resolve_scans(data_dir, "r2r", None, None)
    with pytest.raises(ConfigError):
        resolve_scans(data_dir, "r2r", "val_unseen", ["a"])
