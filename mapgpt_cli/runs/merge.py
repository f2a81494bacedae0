"""`mapgpt score DIR... --merge`: the shards of one run, scored as the run they split.

Shards of one run share the configuration (the part of the manifest a resume must repeat) and
the selection they partition; only the shard differs. Anything else is refused: merging two
different experiments would print one number for neither.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, cast

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.records import EpisodeRecord, Manifest
from mapgpt_cli.runs.store import LoadedRun, load_run


def _shard_of(run: LoadedRun) -> str | None:
    shard = (run.manifest.get("selection") or {}).get("shard")
    return str(shard) if shard else None


def _differing(a: Mapping[str, Any], b: Mapping[str, Any]) -> list[str]:
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))


def load_shard_runs(paths: Sequence[Path]) -> list[LoadedRun]:
    """Read the run directories to merge; a path that is not one is a one-line error."""
    for path in paths:
        if not (Path(path) / "manifest.json").is_file():
            raise ConfigError(
                f"--merge: {path} is not a run directory (no manifest.json); merge the shards' run directories"
            )
    return [load_run(p) for p in paths]


def merge_runs(runs: Sequence[LoadedRun], *, allow_partial: bool = False) -> LoadedRun:
    """One LoadedRun holding the episodes of every shard, in shard order; refuses mismatched or overlapping runs."""
    if len(runs) < 2:
        raise ConfigError("--merge needs at least two run directories (the shards of one run)")
    first = runs[0]
    base_config = first.manifest.get("config") or {}
    base_selection = {k: v for k, v in (first.manifest.get("selection") or {}).items() if k not in ("shard", "count")}
    shards: dict[str, Path] = {}
    for run in runs:
        differ = _differing(base_config, run.manifest.get("config") or {})
        if differ:
            raise ConfigError(
                f"--merge: {run.path} and {first.path} differ in {', '.join(differ)}; only shards of one run can be merged"
            )
        selection = {k: v for k, v in (run.manifest.get("selection") or {}).items() if k not in ("shard", "count")}
        differ = _differing(base_selection, selection)
        if differ:
            raise ConfigError(
                f"--merge: {run.path} and {first.path} select different episodes ({', '.join(differ)}); "
                "merge shards of one selection"
            )
        shard = _shard_of(run) or "whole run"
        if shard in shards:
            raise ConfigError(f"--merge: {run.path} and {shards[shard]} are both shard {shard}")
        shards[shard] = run.path
    owner: dict[str, Path] = {}
    episodes: list[EpisodeRecord] = []
    for run in runs:
        for line in run.episodes:
            iid = str(line.get("instr_id"))
            if iid in owner:
                raise ConfigError(
                    f"--merge: episode {iid} is in both {owner[iid]} and {run.path}; shards must not overlap"
                )
            owner[iid] = run.path
            episodes.append(line)
    counts = {_shard_of(r): r.manifest.get("selection", {}).get("count") for r in runs}
    total_parts = {int(s.split("/")[1]) for s in counts if s}
    if len(total_parts) > 1 or (total_parts and None in counts):
        raise ConfigError("--merge: the runs are shards of different partitions (mixed N in I/N)")
    missing: list[str] = []
    if total_parts:
        n = total_parts.pop()
        missing = [f"{i}/{n}" for i in range(1, n + 1) if f"{i}/{n}" not in counts]
        if missing and not allow_partial:
            raise ConfigError(
                f"--merge: shard{'s' if len(missing) > 1 else ''} {', '.join(missing)} missing; "
                "add the run directories, or pass --allow-partial"
            )
    selection = dict(base_selection)
    selection["count"] = sum(int(c or 0) for c in counts.values())
    selection["merged_shards"] = sorted(s for s in counts if s)
    manifest = cast(Manifest, {**first.manifest, "selection": selection})
    return LoadedRun(path=first.path, manifest=manifest, episodes=episodes)
