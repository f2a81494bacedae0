"""Why an episode failed: one outcome class per finished episode, overlapping tags, and two step numbers.

d(v) is the shortest-path distance from viewpoint v to the goal as the navigation error measures
it (REVERIE: to the nearest viewpoint that sees the target, `metrics.goal_distances`); p(v) the
shortest-path distance from v to the nearest viewpoint of the reference path. The threshold is the
metrics' 3 m. Classes, the first that applies:

  error          the episode ended on an API error (any status but "ok" and "parse_fallback")
  success        final d <= 3 m (REVERIE: d = 0, a viewpoint that sees the target, as its SR)
  passed_goal    some visited viewpoint had d within that radius, the final one not (OSR, not SR)
  no_stop        the agent never chose to stop (step limit, or the image limit stopped it)
  stopped_early  it stopped at a viewpoint with p <= 3 m: on the route, short of the goal
  lost           it stopped away from the route

Tags: `revisit` (entered a viewpoint again after leaving it), `fallback` (a reply did not parse and
the fallback action was taken), `backtrack` (a step walked more than one edge: a planned jump).
Step numbers are the logged decisions' (0 first, as `mapgpt replay` shows them); None is the start.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.errors import DataError
from mapgpt_cli.eval.metrics import (
    SUCCESS_DISTANCE_M,
    check_trajectory,
    collapse_repeats,
    goal_distances,
    is_reverie,
)
from mapgpt_cli.records import GROUND_ACTION, STOP_ACTION
from mapgpt_cli.sim.scan import Scan

# The episode statuses agent/loop.py writes; every other one ended the episode on an error.
_FINISHED_STATUSES = frozenset({"ok", "parse_fallback"})
_IMAGE_LIMIT = "image_limit"  # a stop the agent did not choose (--image-overflow stop)

OUTCOMES = ("error", "success", "passed_goal", "no_stop", "stopped_early", "lost")
TAGS = ("revisit", "fallback", "backtrack")

# One decision as two runs are compared: where it was taken, what it walked, whether it stopped.
Move = tuple[str, tuple[str, ...], bool]


@dataclass(frozen=True)
class EpisodeOutcome:
    """The class, tags and step numbers of one finished episode (distances in metres)."""

    instr_id: str
    outcome: str  # one of OUTCOMES
    tags: tuple[str, ...]  # a subset of TAGS, in TAGS order
    left_route_step: int | None  # after this step every viewpoint visited is > 3 m off the route; None: never left
    closest_step: int | None  # the step that reached the smallest d (first time); None: the start
    closest_m: float
    final_m: float
    steps: int  # decisions logged
    cost_usd: float


def _is_stop(record: Mapping[str, Any]) -> bool:
    return str(record.get("action")) == STOP_ACTION and record.get("parse_status") != _IMAGE_LIMIT


def moves(line: Mapping[str, Any]) -> tuple[Move, ...]:
    """Every logged decision of an episode line as (viewpoint, viewpoints walked, stopped)."""
    return tuple(
        (str(r.get("viewpoint")), tuple(str(v) for v in r.get("moved_to") or ()), _is_stop(r)) for r in _records(line)
    )


def first_difference(a: Sequence[Move], b: Sequence[Move]) -> int | None:
    """The first step at which two episodes' decisions differ (one run having no such step counts); None: same."""
    for k in range(max(len(a), len(b))):
        if k >= len(a) or k >= len(b) or a[k] != b[k]:
            return k
    return None


def _records(line: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """The episode's navigation decisions: its steps without the --grounding step after the stop."""
    steps = line.get("steps")
    if not isinstance(steps, list) or not all(isinstance(s, Mapping) for s in steps):
        raise DataError(f"episode {line.get('instr_id', '?')} has no list of steps; it was not written by mapgpt")
    return [s for s in steps if s.get("action") != GROUND_ACTION]


def _visits(line: Mapping[str, Any], start: str) -> list[tuple[str, int | None]]:
    """(viewpoint, the step that walked there) in walking order, the start first with step None."""
    visits: list[tuple[str, int | None]] = [(start, None)]
    for k, record in enumerate(_records(line)):
        step = int(record.get("step", k))
        visits.extend((str(vp), step) for vp in record.get("moved_to") or ())
    return visits


def route_distances(scan: Scan, episode: Episode) -> np.ndarray:
    """Distance from every viewpoint to the nearest viewpoint of the reference path."""
    route = [vp for vp in episode.gt_path if vp in scan]
    if not route:
        raise DataError(f"episode {episode.instr_id}: no viewpoint of its reference path is in scan {scan.scan_id}")
    nearest: np.ndarray = np.min(np.stack([scan.distances_from(vp) for vp in route]), axis=0)
    return nearest


def classify_episode(scan: Scan, episode: Episode, line: Mapping[str, Any]) -> EpisodeOutcome:
    """The outcome of one episode line of episodes.jsonl, from its trajectory, steps and status."""
    instr_id = episode.instr_id
    if not episode.has_goal:
        raise DataError(f"episode {instr_id} has no ground-truth goal (a test split); its outcome cannot be told")
    trajectory = [str(entry[0]) for entry in line.get("trajectory") or ()]
    check_trajectory(scan, episode, trajectory)
    visits = _visits(line, trajectory[0])
    if collapse_repeats([vp for vp, _ in visits]) != collapse_repeats(trajectory):
        raise DataError(f"episode {instr_id}: the viewpoints its steps walked are not its trajectory")

    d_all, p_all = goal_distances(scan, episode), route_distances(scan, episode)
    d = [float(d_all[scan.index[vp]]) for vp, _ in visits]
    p = [float(p_all[scan.index[vp]]) for vp, _ in visits]
    records = _records(line)
    status = str(line.get("status", "ok"))
    stopped = bool(records) and _is_stop(records[-1]) and line.get("ended_by") != _IMAGE_LIMIT

    # REVERIE's success (SR) is standing at a viewpoint that sees the target, one of the goal set
    # (d = 0); R2R's is ending within 3 m of the goal. So `success` and `passed_goal` count SR and OSR.
    goal_radius_m = 0.0 if is_reverie(episode) else SUCCESS_DISTANCE_M
    if status not in _FINISHED_STATUSES:
        outcome = "error"
    elif d[-1] <= goal_radius_m:
        outcome = "success"
    elif min(d) <= goal_radius_m:
        outcome = "passed_goal"
    elif not stopped:
        outcome = "no_stop"
    elif p[-1] <= SUCCESS_DISTANCE_M:
        outcome = "stopped_early"
    else:
        outcome = "lost"

    walk = collapse_repeats([vp for vp, _ in visits])
    tags = {
        "revisit": len(set(walk)) < len(walk),
        "fallback": status == "parse_fallback"
        or any(str(r.get("parse_status", "")).startswith("fallback") for r in records),
        "backtrack": any(
            len(collapse_repeats([str(r.get("viewpoint")), *map(str, r.get("moved_to") or ())])) > 2 for r in records
        ),
    }
    on_route = [k for k, metres in enumerate(p) if metres <= SUCCESS_DISTANCE_M]
    # Left for good: the visit after the last one on the route, unless that last one is the end.
    left = visits[on_route[-1] + 1][1] if on_route and on_route[-1] < len(visits) - 1 else None
    closest = int(np.argmin(d))
    return EpisodeOutcome(
        instr_id=instr_id,
        outcome=outcome,
        tags=tuple(tag for tag in TAGS if tags[tag]),
        left_route_step=left,
        closest_step=visits[closest][1],
        closest_m=d[closest],
        final_m=d[-1],
        steps=len(records),
        cost_usd=float(line.get("cost_usd") or 0.0),
    )
