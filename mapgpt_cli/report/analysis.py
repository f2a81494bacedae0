"""`mapgpt analyze`: the outcome classes of runs, their shares with intervals, and how runs move between them.

A run's episodes are classified by `mapgpt_cli.eval.outcomes`. Several runs must hold the same
episodes of one dataset and split; the first is the baseline: the transition matrix counts
(class in the baseline, class in the run) pairs, and an episode is *fixed* when the baseline
failed it and the run succeeded, *broken* the other way round, each with the first step at which
the two runs' decisions differ. `analysis_render.py` lays it out.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.eval.outcomes import OUTCOMES, TAGS, EpisodeOutcome, Move, classify_episode, first_difference, moves
from mapgpt_cli.eval.stats import DEFAULT_BOOTSTRAP, Bootstrap, Interval, bootstrap_means, percentile_interval
from mapgpt_cli.runs.lookup import load_run_quietly, run_episodes
from mapgpt_cli.runs.store import LoadedRun
from mapgpt_cli.sim.scan import Scan, load_scan

EXAMPLES = 3  # episode ids shown per class
RGS_TAG = "rgs"  # the tag of a --grounding run's episodes that named the target object
SUCCESS = "success"


@dataclass(frozen=True)
class RunOutcomes:
    """One run's episodes classified, in the run's order, with each episode's decisions for pairing."""

    name: str
    dataset: str
    split: str
    outcomes: tuple[EpisodeOutcome, ...]
    moves: dict[str, tuple[Move, ...]]
    notes: tuple[str, ...] = ()
    rgs: tuple[int, ...] | None = None  # a --grounding run's RGS per episode (1: it named the target); None otherwise


@dataclass(frozen=True)
class ClassRow:
    """One class of one run: how many, their share (percent, with its bootstrap interval), mean steps and cost."""

    outcome: str
    count: int
    share: float
    ci: Interval
    mean_steps: float | None  # None when no episode has the class
    mean_cost_usd: float | None
    examples: tuple[str, ...]


@dataclass(frozen=True)
class RunSummary:
    """The class table and tag counts of one run."""

    name: str
    dataset: str
    split: str
    episodes: int
    rows: tuple[ClassRow, ...]
    tags: dict[str, int]


@dataclass(frozen=True)
class Change:
    """An episode one run fixed or broke against the baseline, and the first step at which they differ."""

    instr_id: str
    before: str
    after: str
    first_difference: int | None


@dataclass(frozen=True)
class Transition:
    """The baseline's classes against one run's: matrix[baseline class][run class] = episodes."""

    baseline: str
    run: str
    matrix: dict[str, dict[str, int]]
    fixed: tuple[Change, ...]
    broke: tuple[Change, ...]


@dataclass(frozen=True)
class Analysis:
    """What `mapgpt analyze` shows: every run's summary and outcomes, and the transitions from the first."""

    runs: tuple[RunOutcomes, ...]
    summaries: tuple[RunSummary, ...]
    transitions: tuple[Transition, ...]
    bootstrap: Bootstrap


def classify_run(run: LoadedRun, name: str, data_dir: Path | None = None) -> RunOutcomes:
    """Classify every finished episode of a loaded run against the data it was made with."""
    if not run.episodes:
        raise DataError(f"run {run.path} has no finished episode yet; nothing to analyse")
    folder, episodes = run_episodes(run, data_dir)
    by_id = {ep.instr_id: ep for ep in episodes}
    scans: dict[str, Scan] = {}
    outcomes: list[EpisodeOutcome] = []
    for line in run.episodes:
        instr_id = str(line.get("instr_id"))
        episode = by_id.get(instr_id)
        if episode is None:
            raise DataError(f"episode {instr_id} of run {run.path} is not in its split under {folder}; pass --data-dir")
        if episode.scan not in scans:
            scans[episode.scan] = load_scan(folder, episode.scan)
        outcomes.append(classify_episode(scans[episode.scan], episode, line))
    scores: list[Mapping[str, Any]] = [line.get("metrics") or {} for line in run.episodes]
    return RunOutcomes(
        name=name,
        dataset=str(run.manifest.get("dataset")),
        split=str(run.manifest.get("split")),
        outcomes=tuple(outcomes),
        moves={str(line.get("instr_id")): moves(line) for line in run.episodes},
        rgs=tuple(int(m["rgs"]) for m in scores) if all("rgs" in m for m in scores) else None,
    )


def load_outcomes(path: Path, name: str, data_dir: Path | None = None) -> RunOutcomes:
    """Read a run directory and classify its episodes; a missing folder is one line naming it."""
    if not path.exists():
        raise DataError(f"run {path} does not exist; give a run directory that `mapgpt run` wrote")
    if not path.is_dir():
        raise DataError(f"{path} is not a run directory; `mapgpt analyze` reads folders that `mapgpt run` wrote")
    run, notes = load_run_quietly(path)
    return replace(classify_run(run, name, data_dir), notes=notes)


def summarize_run(run: RunOutcomes, bootstrap: Bootstrap = DEFAULT_BOOTSTRAP) -> RunSummary:
    """Counts, shares with 95 % percentile bootstrap intervals (resampling episodes), mean steps and cost per class."""
    n = len(run.outcomes)
    indicators = np.array([[o.outcome == c for c in OUTCOMES] for o in run.outcomes], dtype=float) * 100.0
    intervals = percentile_interval(bootstrap_means(indicators, bootstrap.resamples, bootstrap.seed))
    rows = []
    for k, outcome in enumerate(OUTCOMES):
        members = [o for o in run.outcomes if o.outcome == outcome]
        rows.append(
            ClassRow(
                outcome=outcome,
                count=len(members),
                share=100.0 * len(members) / n,
                ci=intervals[k],
                mean_steps=float(np.mean([o.steps for o in members])) if members else None,
                mean_cost_usd=float(np.mean([o.cost_usd for o in members])) if members else None,
                examples=tuple(o.instr_id for o in members[:EXAMPLES]),
            )
        )
    tags = {tag: sum(tag in o.tags for o in run.outcomes) for tag in TAGS}
    if run.rgs is not None:  # a grounding run: the episodes that named their target (the share is RGS)
        tags[RGS_TAG] = sum(run.rgs)
    return RunSummary(run.name, run.dataset, run.split, n, tuple(rows), tags)


def _check_same_episodes(baseline: RunOutcomes, run: RunOutcomes) -> None:
    if (run.dataset, run.split) != (baseline.dataset, baseline.split):
        raise ConfigError(
            f"run {run.name} is {run.dataset} {run.split} but the baseline {baseline.name} is "
            f"{baseline.dataset} {baseline.split}; analyse runs of the same dataset and split together"
        )
    ours, theirs = set(baseline.moves), set(run.moves)
    if ours != theirs:
        only_base, only_run = sorted(ours - theirs), sorted(theirs - ours)
        parts = []
        if only_base:
            parts.append(
                f"{len(only_base)} of the baseline {baseline.name}'s episodes are not in it (e.g. {only_base[0]})"
            )
        if only_run:
            parts.append(f"it has {len(only_run)} the baseline lacks (e.g. {only_run[0]})")
        raise ConfigError(
            f"run {run.name} is over other episodes than the baseline {baseline.name}: {'; '.join(parts)}; "
            "the transition matrix needs runs over the same episodes (the same --limit / --episodes)"
        )


def transition(baseline: RunOutcomes, run: RunOutcomes) -> Transition:
    """The class transitions from the baseline to a run over the same episodes, and what it fixed and broke."""
    _check_same_episodes(baseline, run)
    theirs = {o.instr_id: o for o in run.outcomes}
    matrix = {a: dict.fromkeys(OUTCOMES, 0) for a in OUTCOMES}
    fixed: list[Change] = []
    broke: list[Change] = []
    for before in baseline.outcomes:
        after = theirs[before.instr_id]
        matrix[before.outcome][after.outcome] += 1
        if (before.outcome == SUCCESS) != (after.outcome == SUCCESS):
            step = first_difference(baseline.moves[before.instr_id], run.moves[before.instr_id])
            change = Change(before.instr_id, before.outcome, after.outcome, step)
            (fixed if after.outcome == SUCCESS else broke).append(change)
    return Transition(baseline.name, run.name, matrix, tuple(fixed), tuple(broke))


def analyze_runs(runs: Sequence[RunOutcomes], bootstrap: Bootstrap = DEFAULT_BOOTSTRAP) -> Analysis:
    """Summaries of every run and, with two or more, the transitions from the first (the baseline)."""
    if not runs:
        raise ConfigError("give at least one run directory to analyse")
    transitions = tuple(transition(runs[0], run) for run in runs[1:])
    return Analysis(tuple(runs), tuple(summarize_run(r, bootstrap) for r in runs), transitions, bootstrap)


def analyze_paths(
    paths: Sequence[Path],
    names: Sequence[str],
    *,
    data_dir: Path | None = None,
    bootstrap: Bootstrap = DEFAULT_BOOTSTRAP,
) -> Analysis:
    """Read, classify and summarise run directories (the first is the baseline of the transitions)."""
    return analyze_runs([load_outcomes(Path(p), n, data_dir) for p, n in zip(paths, names, strict=True)], bootstrap)


def tags_of(summaries: Sequence[RunSummary]) -> tuple[str, ...]:
    """The tags the runs have: TAGS, and the RGS tag when any run grounded (--grounding)."""
    return TAGS + (RGS_TAG,) if any(RGS_TAG in s.tags for s in summaries) else TAGS
