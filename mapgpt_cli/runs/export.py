"""`mapgpt export RUN --out FILE`: a run's trajectories as a leaderboard submission file.

R2R (the EvalAI test server, and `mapgpt score FILE`): a JSON list of
`{"instr_id": "4332_0", "trajectory": [[viewpoint, heading, elevation], ...]}`, start first.
REVERIE: the same navigation entries under its `<id>_<k>` instruction ids. Its leaderboard
also reads a `predObjId` (the object the agent grounds) for the grounding metrics; MapGPT
navigates only, so the export leaves that key out and the file scores navigation alone.
"""

from __future__ import annotations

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


def submission_entries(lines: list[EpisodeRecord], order: list[str]) -> list[dict[str, Any]]:
    """One `{"instr_id", "trajectory"}` per finished episode, in the split's order (unknown ids last)."""
    rank = {instr_id: k for k, instr_id in enumerate(order)}
    ordered = sorted(lines, key=lambda line: rank.get(str(line["instr_id"]), len(rank)))
    return [
        {
            "instr_id": str(line["instr_id"]),
            "trajectory": [[str(vp), float(h), float(e)] for vp, h, e in line["trajectory"]],
        }
        for line in ordered
    ]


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
    entries = submission_entries(run.episodes, [ep.instr_id for ep in episodes])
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
    )
