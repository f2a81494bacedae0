"""Merging shard run directories: refuses what is not the shards of one run."""

from __future__ import annotations

from pathlib import Path

import pytest

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.runs.merge import load_shard_runs, merge_runs
from mapgpt_cli.runs.store import LoadedRun

CONFIG = {"dataset": "r2r", "split": "val_unseen", "llm": "heuristic"}


def _run(name: str, shard: str | None, ids: list[str], **config: object) -> LoadedRun:
    selection = {"limit": None, "episodes": [], "count": len(ids), **({"shard": shard} if shard else {})}
    manifest = {"config": {**CONFIG, **config}, "selection": selection}
    return LoadedRun(path=Path(name), manifest=manifest, episodes=[{"instr_id": i} for i in ids])


def test_shards_merge_in_order_with_the_whole_count():
    merged = merge_runs([_run("a", "1/2", ["x_0", "z_0"]), _run("b", "2/2", ["y_0"])])
    assert [e["instr_id"] for e in merged.episodes] == ["x_0", "z_0", "y_0"]
    assert merged.manifest["selection"]["count"] == 3
    assert merged.manifest["selection"]["merged_shards"] == ["1/2", "2/2"]


def test_refuses_other_configurations_overlaps_duplicates_and_gaps():
    with pytest.raises(ConfigError, match="differ in llm"):
        merge_runs([_run("a", "1/2", ["x_0"]), _run("b", "2/2", ["y_0"], llm="random")])
    with pytest.raises(ConfigError, match="episode x_0 is in both a and b"):
        merge_runs([_run("a", "1/2", ["x_0"]), _run("b", "2/2", ["x_0"])])
    with pytest.raises(ConfigError, match="both shard 1/2"):
        merge_runs([_run("a", "1/2", ["x_0"]), _run("b", "1/2", ["y_0"])])
    with pytest.raises(ConfigError, match="shard 3/3 missing"):
        merge_runs([_run("a", "1/3", ["x_0"]), _run("b", "2/3", ["y_0"])])
    partial = merge_runs([_run("a", "1/3", ["x_0"]), _run("b", "2/3", ["y_0"])], allow_partial=True)
    assert len(partial.episodes) == 2
    with pytest.raises(ConfigError, match="different partitions"):
        merge_runs([_run("a", "1/2", ["x_0"]), _run("b", "2/3", ["y_0"])])
    with pytest.raises(ConfigError, match="at least two"):
        merge_runs([_run("a", "1/1", ["x_0"])])


def test_paths_that_are_not_run_directories_are_named(tmp_path):
    with pytest.raises(ConfigError, match=f"{tmp_path} is not a run directory"):
        load_shard_runs([tmp_path])
