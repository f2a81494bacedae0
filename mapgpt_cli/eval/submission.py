"""Reading R2R-format submissions and scoring trajectories against a split.

A submission is `[{"instr_id": ..., "trajectory": [[viewpoint, heading, elevation], ...]}, ...]`.
As the official evaluation does, only the first entry of an instruction id counts. A REVERIE
entry may carry `predObjId` (an integer, or null: none named), the object it grounds; when any
entry does, the score adds RGS and RGSPL, entries without one naming none.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mapgpt_cli.data.episodes import Episode, load_episodes, select_episodes
from mapgpt_cli.data.jsonio import read_json
from mapgpt_cli.data.paths import resolve_data_dir
from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.eval.metrics import REVERIE_SPL_MODES, EpisodeMetrics, score_episode
from mapgpt_cli.eval.summary import summarize, summarize_by
from mapgpt_cli.sim.scan import load_scan

_MAX_LISTED = 5  # ids quoted in one error message


class DuplicateEntryWarning(UserWarning):
    """A submission names an instruction id more than once; only the first entry counts."""


@dataclass(frozen=True)
class Submission:
    """Trajectories by instruction id (viewpoints only, start first), and the ids given twice or more."""

    source: str
    trajectories: dict[str, list[str]]
    duplicate_ids: tuple[str, ...] = ()
    # instr_id -> predObjId (None: none named) when any entry grounds; None when none does (navigation only).
    pred_obj_ids: dict[str, int | None] | None = None


@dataclass(frozen=True)
class ScoreReport:
    """The scores of one set of trajectories against one split."""

    name: str
    dataset: str
    split: str
    reverie_spl: str
    metrics: tuple[EpisodeMetrics, ...]
    summary: dict[str, float | int | None]
    missing_ids: tuple[str, ...] = ()  # in the split, absent from the trajectories
    unknown_ids: tuple[str, ...] = ()  # in the trajectories, not in the split
    duplicate_ids: tuple[str, ...] = ()
    split_size: int = 0  # episodes expected (the split, or the run's selection), scored or not
    notes: tuple[str, ...] = ()  # warnings raised while reading the input (e.g. a torn last line)
    usage: dict[str, Any] | None = None  # a model run's cost, tokens and requests (runs/run_usage.py); None otherwise
    unreadable_ids: tuple[
        str, ...
    ] = ()  # of missing_ids, those whose run record is an unreadable line (a note says so)

    def by(self, key: str = "scan") -> dict[str, dict[str, float | int | None]]:
        """Summary per group of episodes, e.g. per scan."""
        return summarize_by(self.metrics, key)


def _listed(ids: list[str]) -> str:
    return ", ".join(ids[:_MAX_LISTED]) + (f" (and {len(ids) - _MAX_LISTED} more)" if len(ids) > _MAX_LISTED else "")


def _viewpoints(trajectory: Any, where: str) -> list[str]:
    if not isinstance(trajectory, list):
        raise DataError(f"{where}: 'trajectory' must be a list of [viewpoint, heading, elevation] entries")
    viewpoints: list[str] = []
    for k, entry in enumerate(trajectory):
        # The standard entry is [viewpoint, heading, elevation]; a bare viewpoint id is accepted too.
        if isinstance(entry, str):
            viewpoints.append(entry)
        elif isinstance(entry, (list, tuple)) and entry and isinstance(entry[0], str):
            viewpoints.append(entry[0])
        else:
            raise DataError(f"{where}: trajectory entry {k} is {entry!r}, expected [viewpoint, heading, elevation]")
    return viewpoints


# The grounded object's key: the leaderboard's in a submission file, the run record's in episodes.jsonl.
PRED_OBJ_KEYS = ("predObjId", "pred_obj_id")


def _pred_obj_id(value: Any, where: str) -> int | None:
    """predObjId as an integer (digits in a string accepted, as the official script compares strings); None stays."""
    if value is None:
        return None
    if isinstance(value, str) and value.strip().lstrip("-").isdigit():
        return int(value.strip())
    if isinstance(value, bool) or not isinstance(value, int):
        raise DataError(f"{where}: predObjId is {value!r}; expected an object id (an integer) or null")
    return value


def trajectories_from_records(records: Iterable[Any], source: str) -> Submission:
    """Collect `{"instr_id", "trajectory"}` records (and `predObjId`); a malformed one raises DataError naming `source`."""
    trajectories: dict[str, list[str]] = {}
    duplicates: dict[str, None] = {}
    named: dict[str, int | None] = {}
    grounds = False
    for n, record in enumerate(records):
        if not isinstance(record, Mapping) or "instr_id" not in record or "trajectory" not in record:
            raise DataError(f"{source}: entry {n} must be an object with 'instr_id' and 'trajectory'")
        instr_id = record["instr_id"]
        if isinstance(instr_id, bool) or not isinstance(instr_id, (str, int)):
            raise DataError(f'{source}: entry {n} has instr_id {instr_id!r}; expected a string such as "4332_0"')
        instr_id = str(instr_id)
        viewpoints = _viewpoints(record["trajectory"], f"{source}: entry {n} (instr_id {instr_id})")
        if instr_id in trajectories:
            duplicates[instr_id] = None
            continue
        trajectories[instr_id] = viewpoints
        key = next((k for k in PRED_OBJ_KEYS if k in record), None)
        if key is not None:
            grounds = True
            named[instr_id] = _pred_obj_id(record[key], f"{source}: entry {n} (instr_id {instr_id})")
    return Submission(
        source=source,
        trajectories=trajectories,
        duplicate_ids=tuple(duplicates),
        pred_obj_ids={i: named.get(i) for i in trajectories} if grounds else None,
    )


def parse_submission(path: Path | str) -> Submission:
    """Read a submission JSON file; corrupt, truncated or wrongly shaped files raise DataError naming it."""
    path = Path(path)
    records = read_json(path, "submission file")
    if not isinstance(records, list):
        raise DataError(f'submission file {path} must hold a JSON list of {{"instr_id", "trajectory"}} objects')
    return trajectories_from_records(records, f"submission file {path}")


def read_submission(path: Path | str) -> dict[str, list[str]]:
    """instr_id -> viewpoints of a submission file; warns (DuplicateEntryWarning) about repeated ids."""
    submission = parse_submission(path)
    if submission.duplicate_ids:
        warnings.warn(
            f"{submission.source}: {len(submission.duplicate_ids)} instruction id(s) appear more than once "
            f"({_listed(list(submission.duplicate_ids))}); only the first entry counts",
            DuplicateEntryWarning,
            stacklevel=2,
        )
    return submission.trajectories


def score_trajectories(
    data_dir: Path | str | None,
    dataset: str,
    split: str,
    trajectories: Mapping[str, list[str]],
    *,
    allow_partial: bool = False,
    reverie_spl: str = "annotated",
    name: str = "",
    selected_ids: Sequence[str] | None = None,
    limit: int | None = None,
    episodes: Sequence[Episode] | None = None,
    pred_obj_ids: Mapping[str, int | None] | None = None,
) -> ScoreReport:
    """Score trajectories (instr_id -> viewpoints) against every episode of a split, or of `episodes` when given.

    Ids absent from the split, or episodes of the split without a trajectory, raise DataError
    unless `allow_partial`, which scores the episodes that have one and reports both id lists.
    `selected_ids` / `limit` (a run's --episodes / --limit) narrow the episodes expected to those.
    `episodes` (an --episodes-file's) replaces the split's; `split` then only names them in messages.
    `pred_obj_ids` (instr_id -> the object named, None = none): REVERIE episodes also get RGS / RGSPL.
    """
    if reverie_spl not in REVERIE_SPL_MODES:
        raise ConfigError(
            f"unknown REVERIE SPL reference {reverie_spl!r}; choose one of {', '.join(REVERIE_SPL_MODES)}"
        )
    data_path = resolve_data_dir(data_dir, split=split)
    episodes = list(episodes) if episodes is not None else load_episodes(data_path, dataset, split)
    if episodes and not any(ep.has_goal for ep in episodes):
        raise DataError(
            f"split {split} of {dataset} has no ground-truth goals (a test split); it cannot be scored locally"
        )
    by_id: dict[str, Episode] = {ep.instr_id: ep for ep in episodes}
    unknown = [i for i in trajectories if i not in by_id]
    narrowed = bool(selected_ids) or limit is not None
    expected = select_episodes(episodes, list(selected_ids or ()) or None, limit) if narrowed else episodes
    missing = [ep.instr_id for ep in expected if ep.instr_id not in trajectories]
    label = name or "the trajectories"
    of_what = f"{len(expected)} selected episodes" if narrowed else f"{len(episodes)} episodes"
    if not allow_partial:
        if unknown:
            raise DataError(
                f"{label}: {len(unknown)} instruction id(s) are not in {dataset} {split}: {_listed(unknown)}; "
                "check --dataset / --split, or pass --allow-partial to score the rest"
            )
        if missing:
            raise DataError(
                f"{label}: {len(missing)} of the {of_what} of {dataset} {split} have no trajectory: "
                f"{_listed(missing)}; pass --allow-partial to score the ones present"
            )
    scored = [ep for ep in episodes if ep.instr_id in trajectories]
    if not scored:
        raise DataError(f"{label}: no trajectory matches an episode of {dataset} {split}; check --dataset / --split")
    grounding = pred_obj_ids is not None and dataset.startswith("reverie")
    named = pred_obj_ids or {}
    metrics = tuple(
        score_episode(
            load_scan(data_path, ep.scan),
            ep,
            list(trajectories[ep.instr_id]),
            reverie_spl=reverie_spl,
            grounding=grounding,
            pred_obj_id=named.get(ep.instr_id),
        )
        for ep in scored
    )
    return ScoreReport(
        name=name,
        dataset=dataset,
        split=split,
        reverie_spl=reverie_spl,
        metrics=metrics,
        summary=summarize(metrics),
        missing_ids=tuple(missing),
        unknown_ids=tuple(unknown),
        split_size=len(expected),
    )
