"""A sweep's shards: `--merge` (shards -> whole cells).

With `--shard I/N` every cell runs part I of its episodes in `OUT/shards/IofN/<cell>`; `--merge`
checks each cell's N parts as `score --merge` does (runs/merge.py: one configuration, no overlap,
no part missing) and writes the whole cell as an ordinary run directory `OUT/<cell>`, as if the
sweep had run unsharded. Merging again after more shards finished adds their episodes, and replaces
the records of episodes a shard has re-run since (appended, so a crash leaves the old or the new one).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.runs.execute import finish_run, plan_run
from mapgpt_cli.runs.merge import load_shard_runs, merge_runs
from mapgpt_cli.runs.store import MANIFEST, RunStore
from mapgpt_cli.sweep.scheduling import write_spec_record
from mapgpt_cli.sweep.sweep_spec import SHARDS_DIR, SweepCell, SweepSpec

_SHARD_DIR = re.compile(r"(\d+)of(\d+)")


def shard_count(spec: SweepSpec) -> int:
    """N of the shard folders OUT/shards/IofN; a one-line error when there are none or several N."""
    root = spec.out / SHARDS_DIR
    found = {int(m.group(2)) for p in (root.iterdir() if root.is_dir() else ()) if (m := _SHARD_DIR.fullmatch(p.name))}
    if not found:
        raise ConfigError(f"--merge: {root} holds no shard folder (IofN); run the sweep with --shard I/N first")
    if len(found) > 1:
        raise ConfigError(
            f"--merge: {root} holds shards of different partitions ({', '.join(map(str, sorted(found)))})"
        )
    return found.pop()


@dataclass(frozen=True)
class MergedCell:
    cell: SweepCell
    episodes: int
    shards: int


def merge_sweep(spec: SweepSpec) -> list[MergedCell]:
    """Write every whole cell OUT/<cell> from its shards' run directories; refuses a cell with a shard missing."""
    if spec.shard is not None:
        raise ConfigError("--merge combines the shards of the sweep; drop --shard")
    n = shard_count(spec)
    cells = spec.cells(sharded=False)
    parts: list[tuple[SweepCell, list[Path]]] = []
    for cell in cells:
        paths = [spec.out / SHARDS_DIR / f"{i}of{n}" / cell.name for i in range(1, n + 1)]
        missing = [f"{i}/{n}" for i, p in enumerate(paths, start=1) if not (p / MANIFEST).is_file()]
        if missing:
            raise ConfigError(
                f"--merge: cell {cell.name} has no run for shard{'s' if len(missing) > 1 else ''} {', '.join(missing)}; "
                "run those shards first"
            )
        parts.append((cell, paths))
    merged_cells = []
    for cell, paths in parts:
        merged = merge_runs(load_shard_runs(paths))
        plan = plan_run(cell.config)
        by_id = {str(line.get("instr_id")): line for line in merged.episodes}
        stray = sorted(set(by_id) - {ep.instr_id for ep in plan.episodes})
        if stray:
            raise ConfigError(
                f"--merge: the shards of {cell.name} hold episodes the spec does not select (e.g. {stray[0]}); "
                "merge with the spec the shards were run with"
            )
        plan.manifest["model"] = merged.manifest.get("model")
        store = RunStore.open(plan.run_dir, plan.manifest, selected_ids={ep.instr_id for ep in plan.episodes})
        try:
            # A shard re-run since the last merge (--retry-failed) replaces its records, each old one kept until then.
            store.replace_records([iid for iid, line in by_id.items() if store.finished.get(iid, line) != line])
            for ep in plan.episodes:
                if ep.instr_id in by_id:
                    store.append(by_id[ep.instr_id])
            finish_run(
                store,
                plan.episodes,
                stopped_by_cost_limit=False,
                stats={"merged_shards": [str(p) for p in paths]},
                request=merged.manifest.get("request") or {},
            )
        finally:
            store.close()
        merged_cells.append(MergedCell(cell=cell, episodes=len(store.finished), shards=n))
    write_spec_record(spec, cells)
    return merged_cells
