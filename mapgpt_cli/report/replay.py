"""Replay one finished episode of a run: its logged steps joined with the scan, as rich renderables.

`load_replay` finds the episode in a run directory and loads what the log does not hold (the
episode's ground truth and goals, the scan); `build_replay` computes the shortest-path distance to
the goal after every step (R2R: to the goal viewpoint; REVERIE: to the nearest goal viewpoint);
`report/replay_render.py` lays it out for the terminal.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.data.objects import object_name
from mapgpt_cli.errors import DataError
from mapgpt_cli.records import EpisodeRecord, Manifest, MetricsLine, StepLine
from mapgpt_cli.runs.lookup import (
    DEFAULT_RUNS_ROOT,
    episode_line,
    find_run_with_episode,
    load_run_quietly,
    run_episodes,
)
from mapgpt_cli.sim.scan import Scan, load_scan

_NUMBER = re.compile(r"\d+")
_PLACE = re.compile(r"Place (\d+)")


# -- the replay record -------------------------------------------------------------------------


@dataclass(frozen=True)
class StepView:
    """One logged decision, with where it left the agent and how far that is from the goal."""

    step: int
    viewpoint: str
    place_id: int | None  # the current place's id in the prompt's map (None without a prompt)
    action: str
    action_label: str | None
    moved_to: tuple[str, ...]
    end_viewpoint: str  # where the agent stands after this step
    distance_before_m: float | None  # shortest-path distance to the goal before / after the step
    distance_after_m: float | None
    parse_status: str
    sections: dict[str, str] = field(default_factory=dict)  # the prompt's sections; empty for calibration agents
    thought: str | None = None
    plan: str | None = None
    raw_reply: str | None = None
    prompt_tokens: int | None = None
    completion_tokens: int | None = None
    latency_s: float = 0.0
    cache_hit: bool | None = None
    cost_usd: float = 0.0
    retries: int = 0
    error: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)  # the agent's own fields of the step (StepRecord.extra)

    @property
    def has_model_output(self) -> bool:
        """True when the step came from a model (prompt, reply), has the agent's own fields, or ended in an API error."""
        return (
            bool(self.sections)
            or self.raw_reply is not None
            or self.thought is not None
            or self.error is not None
            or bool(self.extra)
        )


@dataclass(frozen=True)
class EpisodeReplay:
    """Everything the terminal view of one episode shows."""

    instr_id: str
    scan: str
    dataset: str
    agent: str
    status: str
    error: str | None
    instruction: str
    start_viewpoint: str
    goal_viewpoints: tuple[str, ...]  # R2R: the last gt viewpoint; REVERIE: every viewpoint seeing the target
    start_distance_m: float | None
    steps: tuple[StepView, ...]
    trajectory: tuple[str, ...]
    metrics: MetricsLine | None
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float = 0.0
    retries: int = 0
    duration_s: float = 0.0
    target: str | None = None  # REVERIE: the target object's name and id, e.g. "dining table (object 215)"
    objects: str | None = None  # where the text's objects came from, e.g. "annotations (REVERIE ground truth)"

    @property
    def is_reverie(self) -> bool:
        return self.dataset.startswith("reverie")


@dataclass(frozen=True)
class ReplayInputs:
    """A run's episode line with the Episode record and the scan it ran on."""

    run_dir: Path
    manifest: Manifest
    line: EpisodeRecord
    episode: Episode
    scan: Scan
    data_dir: Path
    notes: tuple[str, ...] = ()  # warnings worth showing (a torn last line was dropped, ...)


def goal_viewpoints(episode: Episode) -> tuple[str, ...]:
    """The viewpoints the goal distance is measured to; empty when the split has no goal (test)."""
    if episode.goal_viewpoints:
        return tuple(episode.goal_viewpoints)
    if episode.has_goal:
        return (episode.goal_viewpoint,)
    return ()


def distance_to_goal_m(scan: Scan, goals: Sequence[str], viewpoint: str) -> float | None:
    """Shortest-path distance in metres from a viewpoint to the nearest goal viewpoint (None: no goal)."""
    known = [g for g in goals if g in scan]
    if not known:
        return None
    distances = scan.distances_from(viewpoint)
    return float(min(distances[scan.idx(g)] for g in known))


def _place_id(record: StepLine, previous: StepLine | None) -> int | None:
    """The current place id as the prompt knows it: the last entry of its trajectory.

    Without a trajectory section (map mode none) the start is Place 0 and every later place is
    the one the previous action went to ("turn left to Place 3").
    """
    prompt = record.get("prompt")
    if not prompt:
        return None
    trajectory = prompt.get("trajectory")
    if trajectory:
        ids = _NUMBER.findall(trajectory)
        return int(ids[-1]) if ids else None
    if previous is None:
        return 0
    match = _PLACE.search(str(previous.get("action", "")))
    return int(match.group(1)) if match else None


def _require(line: Mapping[str, Any], key: str) -> Any:
    try:
        return line[key]
    except (KeyError, TypeError):
        raise DataError(
            f"episode line {line.get('instr_id', '?') if isinstance(line, dict) else '?'} has no {key!r}; it was not written by mapgpt"
        ) from None


def target_label(data_dir: Path | None, episode: Episode) -> str | None:
    """REVERIE: the target's readable name and id from the annotations ("object 215" without them)."""
    if episode.target_obj_id is None:
        return None
    name = object_name(data_dir, episode.scan, episode.target_obj_id, episode.goal_viewpoints) if data_dir else None
    return f"{name} (object {episode.target_obj_id})" if name else f"object {episode.target_obj_id}"


def build_replay(
    scan: Scan,
    episode: Episode,
    line: EpisodeRecord,
    *,
    data_dir: Path | None = None,
    objects: str | None = None,
    agent: str | None = None,
) -> EpisodeReplay:
    """Join an episode line from episodes.jsonl with its episode and scan, step by step (data_dir: to name a REVERIE target)."""
    records = _require(line, "steps")
    trajectory = tuple(entry[0] for entry in line.get("trajectory") or ())
    start = trajectory[0] if trajectory else episode.start_viewpoint
    goals = goal_viewpoints(episode)
    for viewpoint in (start, *trajectory):
        scan.idx(viewpoint)  # an unknown viewpoint is a DataError naming it, not a KeyError later
    here = start
    steps: list[StepView] = []
    previous: StepLine | None = None
    for record in records:
        viewpoint = record.get("viewpoint") or here
        moved = tuple(record.get("moved_to") or ())
        end = moved[-1] if moved else viewpoint
        before = distance_to_goal_m(scan, goals, viewpoint)
        after = distance_to_goal_m(scan, goals, end) if end != viewpoint else before
        steps.append(
            StepView(
                step=int(record.get("step", len(steps))),
                viewpoint=viewpoint,
                place_id=_place_id(record, previous),
                action=str(record.get("action", "")),
                action_label=record.get("action_label"),
                moved_to=moved,
                end_viewpoint=end,
                distance_before_m=before,
                distance_after_m=after,
                parse_status=str(record.get("parse_status", "n/a")),
                sections={str(k): str(v) for k, v in (record.get("prompt") or {}).items()},
                thought=record.get("thought"),
                plan=record.get("plan"),
                raw_reply=record.get("raw_reply"),
                prompt_tokens=record.get("prompt_tokens"),
                completion_tokens=record.get("completion_tokens"),
                latency_s=float(record.get("latency_s") or 0.0),
                cache_hit=record.get("cache_hit"),
                cost_usd=float(record.get("cost_usd") or 0.0),
                retries=int(record.get("retries") or 0),
                error=record.get("error"),
                extra=dict(record.get("extra") or {}),
            )
        )
        previous, here = record, end
    tokens = line.get("tokens") or {}
    return EpisodeReplay(
        instr_id=str(_require(line, "instr_id")),
        scan=str(line.get("scan", episode.scan)),
        dataset=str(line.get("dataset", episode.dataset)),
        agent=agent or str(line.get("agent", "?")),  # agent: what ran (runs.manifest.agent_label)
        status=str(line.get("status", "?")),
        error=line.get("error"),
        instruction=str(line.get("instruction") or episode.instruction),
        start_viewpoint=start,
        goal_viewpoints=goals,
        start_distance_m=distance_to_goal_m(scan, goals, start),
        steps=tuple(steps),
        trajectory=trajectory,
        metrics=line.get("metrics"),
        prompt_tokens=int(tokens.get("prompt") or 0),
        completion_tokens=int(tokens.get("completion") or 0),
        cost_usd=float(line.get("cost_usd") or 0.0),
        retries=int(line.get("retries") or 0),
        duration_s=float(line.get("duration_s") or 0.0),
        target=target_label(data_dir, episode),
        objects=objects,
    )


# -- finding the episode -------------------------------------------------------------------------


def load_replay(
    instr_id: str,
    run_dir: Path | None = None,
    data_dir: Path | None = None,
    runs_root: Path = DEFAULT_RUNS_ROOT,
) -> ReplayInputs:
    """Find an episode in a run (default: the newest run under `runs_root` holding it) and load its data."""
    if run_dir is None:
        run_dir = find_run_with_episode(instr_id, runs_root)
    run, notes = load_run_quietly(Path(run_dir))
    line = episode_line(run, instr_id)
    manifest = run.manifest
    folder, episodes = run_episodes(run, data_dir)
    episode = next((ep for ep in episodes if ep.instr_id == instr_id), None)
    if episode is None:
        where = f"{manifest['dataset']} {manifest['split']} under {folder}"
        raise DataError(
            f"episode {instr_id} of run {run.path} is not in {where}; pass --data-dir with the data the run used"
        )
    scan = load_scan(folder, episode.scan)
    return ReplayInputs(
        run_dir=run.path, manifest=manifest, line=line, episode=episode, scan=scan, data_dir=folder, notes=notes
    )
