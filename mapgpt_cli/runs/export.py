"""`mapgpt export RUN --out FILE`: a run's trajectories as a leaderboard submission file.

R2R (the EvalAI test server, and `mapgpt score FILE`): a JSON list of
`{"instr_id": "4332_0", "trajectory": [[viewpoint, heading, elevation], ...]}`, start first.
REVERIE: the same navigation entries under its `<id>_<k>` instruction ids, each with the
`predObjId` its leaderboard reads for RGS / RGSPL (an integer, or null where the agent named none)
when the run grounded (`--grounding`). A run without grounding (MapGPT's own setting: it
navigates only) has no object to write: its entries leave the key out and score navigation alone.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mapgpt_cli.data.episodes_file import recorded_episodes
from mapgpt_cli.data.paths import resolve_data_dir
from mapgpt_cli.errors import DataError
from mapgpt_cli.records import FAILED_STATUSES, EpisodeRecord
from mapgpt_cli.runs.lookup import load_run_quietly
from mapgpt_cli.runs.scoring import run_data_dir
from mapgpt_cli.runs.store import atomic_write_json


@dataclass(frozen=True)
class Export:
    """What an export wrote: how many entries of how many episodes of which split, and what to warn about."""

    path: Path
    dataset: str
    split: str
    entries: int
    split_size: int
    failed: int  # entries of episodes that ended with an API error or a parse fallback
    notes: tuple[str, ...] = ()
    grounded: bool = False  # the entries hold predObjId (a REVERIE run made with --grounding)


def submission_entries(lines: list[EpisodeRecord], order: list[str], *, grounded: bool = False) -> list[dict[str, Any]]:
    """One `{"instr_id", "trajectory"}` per finished episode, in the split's order (unknown ids last).

    `grounded`: each entry also holds `predObjId`, the episode's `pred_obj_id` (null when it named none).
    """
    rank = {instr_id: k for k, instr_id in enumerate(order)}
    ordered = sorted(lines, key=lambda line: rank.get(str(line["instr_id"]), len(rank)))
    entries: list[dict[str, Any]] = []
    for line in ordered:
        entry: dict[str, Any] = {
            "instr_id": str(line["instr_id"]),
            "trajectory": [[str(vp), float(h), float(e)] for vp, h, e in line["trajectory"]],
        }
        if grounded:
            entry["predObjId"] = line.get("pred_obj_id")
        entries.append(entry)
    return entries


def run_grounds(manifest: Mapping[str, Any], lines: list[EpisodeRecord]) -> bool:
    """Whether a run named objects: its configuration says --grounding, or a record holds pred_obj_id."""
    config = manifest.get("config") or {}
    return bool(config.get("grounding")) or any("pred_obj_id" in line for line in lines)


def export_run(run_dir: Path, out: Path, *, data_dir: Path | None = None) -> Export:
    """Write the submission file of `run_dir` to `out` (atomically) and say what it holds."""
    run, notes = load_run_quietly(run_dir)
    if not run.episodes:
        raise DataError(f"{run_dir} holds no finished episode yet; nothing to export")
    if out.resolve().parent == run_dir.resolve() or out.is_dir():
        raise DataError(f"--out {out} must be a file outside the run directory, e.g. submission.json")
    manifest = run.manifest
    dataset, split = str(manifest.get("dataset") or "r2r"), str(manifest.get("split") or "")
    episodes = recorded_episodes(manifest, resolve_data_dir(run_data_dir(data_dir, manifest), split=split))
    grounded = dataset.startswith("reverie") and run_grounds(manifest, run.episodes)
    entries = submission_entries(run.episodes, [ep.instr_id for ep in episodes], grounded=grounded)
    atomic_write_json(out, entries)
    failed = sum(1 for line in run.episodes if line.get("status") in FAILED_STATUSES)
    return Export(
        path=out,
        dataset=dataset,
        split=split,
        entries=len(entries),
        split_size=len(episodes),
        failed=failed,
        notes=notes,
        grounded=grounded,
    )
