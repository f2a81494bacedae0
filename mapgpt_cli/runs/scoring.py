"""Score a run directory or a submission file: what `mapgpt score PATH` and `mapgpt run` print.

It lives above the run store and the evaluation so that eval/ never reads run directories.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from mapgpt_cli.data.episodes_file import recorded_episodes
from mapgpt_cli.data.paths import resolve_data_dir
from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.eval.submission import ScoreReport, parse_submission, score_trajectories, trajectories_from_records
from mapgpt_cli.runs.lookup import load_run_quietly
from mapgpt_cli.runs.run_usage import run_usage
from mapgpt_cli.runs.store import LoadedRun, read_summary


@dataclass(frozen=True)
class ScoreOptions:
    """How to score: against which dataset and split (a run's manifest sets them), whose data, which SPL."""

    dataset: str | None = None  # None: the run's, or r2r for a submission file
    split: str | None = None  # None: the run's, or val_unseen for a submission file
    data_dir: Path | str | None = None
    allow_partial: bool = False  # score the episodes present instead of refusing an unfinished run
    reverie_spl: str = "annotated"


def run_data_dir(flag: Path | str | None, manifest: Mapping[str, Any]) -> Path | str | None:
    """--data-dir, else the folder the run was made with if it exists here, else the usual lookup."""
    if flag is not None:
        return flag
    recorded = manifest.get("data_dir")
    if isinstance(recorded, str) and Path(recorded).expanduser().is_dir():
        return recorded
    return None  # resolve_data_dir: the demo house for split demo, else $MAPGPT_DATA, else the default


def score_path(path: Path | str, options: ScoreOptions = ScoreOptions(), *, name: str | None = None) -> ScoreReport:
    """Score a submission JSON file or a run directory.

    A run directory's manifest sets dataset and split; `options.dataset` / `.split` must agree
    with it. For a submission file they default to r2r / val_unseen.
    """
    path = Path(path)
    label = name or path.resolve().name or str(path)
    if path.is_dir():
        run, notes = load_run_quietly(path)
        return score_run(run, options, name=label, notes=notes)
    if not path.exists():
        raise DataError(f"{path} does not exist; give a submission JSON file or a run directory")
    submission = parse_submission(path)
    report = score_trajectories(
        options.data_dir,
        options.dataset or "r2r",
        options.split or "val_unseen",
        submission.trajectories,
        allow_partial=options.allow_partial,
        reverie_spl=options.reverie_spl,
        name=label,
        pred_obj_ids=submission.pred_obj_ids,
    )
    return replace(report, duplicate_ids=submission.duplicate_ids)


def score_run(
    run: LoadedRun, options: ScoreOptions = ScoreOptions(), *, name: str | None = None, notes: tuple[str, ...] = ()
) -> ScoreReport:
    """Score the episodes of a run already in memory (read back by load_run, or just written)."""
    manifest = run.manifest
    for flag, key, given in (("--dataset", "dataset", options.dataset), ("--split", "split", options.split)):
        recorded = manifest.get(key)
        if given is not None and recorded is not None and given != recorded:
            raise ConfigError(
                f"run {run.path} was made on {key} {recorded}, but {flag} {given} was given; drop {flag} to use the run's"
            )
    submission = trajectories_from_records(run.episodes, f"run {run.path}")
    # A run over --limit / --episodes is expected to hold what it selected, not the whole split.
    selection = manifest.get("selection") or {}
    folder = run_data_dir(options.data_dir, manifest)
    own_episodes = None
    if manifest.get("episodes_file"):
        # Scored against the file's own paths, the file checked against the sha256 the run recorded.
        own_episodes = recorded_episodes(manifest, resolve_data_dir(folder, split=manifest.get("split")))

    def scored(allow_partial: bool) -> ScoreReport:
        return score_trajectories(
            folder,
            options.dataset or manifest.get("dataset") or "r2r",
            options.split or manifest.get("split") or "val_unseen",
            submission.trajectories,
            episodes=own_episodes,
            allow_partial=allow_partial,
            reverie_spl=options.reverie_spl,
            name=name or run.path.resolve().name,
            selected_ids=list(selection.get("episodes") or ()),
            limit=selection.get("limit"),
            pred_obj_ids=submission.pred_obj_ids,
        )

    # The episodes of unreadable lines are left out with a note; any other gap is refused as usual.
    report = scored(options.allow_partial or bool(run.unreadable))
    unreadable = tuple(i for i in report.missing_ids if i in {line.instr_id for line in run.unreadable})
    unexplained = len(report.missing_ids) - len(unreadable)
    if not options.allow_partial and (report.unknown_ids or unexplained > sum(not x.instr_id for x in run.unreadable)):
        report = scored(False)  # raises the usual one-line error
    # Merged shards each have their own summary: their usage is not one run's.
    usage = None if selection.get("merged_shards") else run_usage(read_summary(run.path))
    return replace(
        report,
        duplicate_ids=submission.duplicate_ids,
        notes=notes,
        usage=usage.as_dict() if usage else None,
        unreadable_ids=unreadable,
    )
