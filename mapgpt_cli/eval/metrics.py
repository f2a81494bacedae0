"""Metrics of one trajectory: the official R2R / REVERIE scores, path fidelity and backtracking.

R2R follows the official `tasks/R2R/eval.py`: nav error is the shortest-path distance from the
final viewpoint to the goal, oracle error its minimum over the trajectory, success is
nav error < 3 m (strict), trajectory length sums the shortest-path distances between consecutive
entries (0 for staying put) and SPL = success * sp / max(length, sp).

REVERIE (DUET's `_eval_item`): success when the final viewpoint sees the target object (it is one
of `episode.goal_viewpoints`), oracle success when any visited viewpoint does; nav / oracle error
are distances to the nearest goal viewpoint; SPL uses the annotated path length
(`reverie_spl="annotated"`, as DUET) or the shortest distance from the start to the nearest goal
viewpoint (`reverie_spl="shortest"`, the official REVERIE script's variant).

`shortest_path_length` is the length SPL divides by: start -> goal for R2R, the annotated or
shortest length for REVERIE as `reverie_spl` says.

nDTW, sDTW and CLS follow the reference implementations (google-research `r4r/dtw.py`,
`r4r/cls.py`, reproduced by VLN-DUET/HAMT's `cal_dtw`, `cal_cls`), threshold d_th = 3 m:
  nDTW = exp(-DTW(Q, R) / (d_th * |R|)) with |R| the number of reference viewpoints (Ilharco et
  al. 2019); sDTW = success * nDTW with success as SR defines it (DUET's `cal_dtw`; r4r's own
  script tests d <= d_th instead); CLS = PC * LS with PC = mean_{r in R} exp(-min_{q in Q} d(r, q) / d_th)
  and LS = PC*PL(R) / (PC*PL(R) + |PC*PL(R) - PL(Q)|) (Jain et al. 2019). Q is the trajectory with
  consecutive repeats (turns in place) collapsed, so the scores do not depend on how many turn
  entries a submission logs; R is `episode.gt_path`, PL a path's length along shortest paths.

REVERIE remote grounding (REVERIE's `tasks/REVERIE/eval_release.py`, DUET's `reverie/env.py`
`_eval_item`): RGS is 1 when the submitted `predObjId` equals the episode's `objId` (compared as
strings; a missing one never matches), not gated on navigation success; RGSPL = RGS * sp / max(length,
sp), with sp the same reference length as SPL (both official scripts weight RGSPL exactly as their SPL).

Backtracking (the MapGPT paper's analysis): an episode backtracks when its trajectory returns to
a viewpoint it already visited (staying put does not count). It corrected (None when it did not
backtrack) when, after the first revisit, it reaches a viewpoint strictly closer (shortest-path
distance; REVERIE: to the nearest goal viewpoint) to the goal than every viewpoint it had reached
before that revisit.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from mapgpt_cli.config import ReverieSpl
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.errors import ConfigError, DataError, TrajectoryError
from mapgpt_cli.sim.scan import Scan

SUCCESS_DISTANCE_M = 3.0  # R2R success radius and the nDTW / CLS threshold d_th
REVERIE_SPL_MODES = ReverieSpl.values()
_MAX_NAMED = 5  # viewpoints quoted in one error message


@dataclass(frozen=True)
class EpisodeMetrics:
    """Scores of one episode. Distances in metres; success flags 0/1; ndtw, sdtw, cls, spl in [0, 1]."""

    instr_id: str
    scan: str
    dataset: str
    nav_error: float
    oracle_error: float
    success: int
    oracle_success: int
    spl: float
    trajectory_length: float
    shortest_path_length: float  # the reference length SPL divides by
    steps: int  # moves between distinct viewpoints
    ndtw: float
    sdtw: float
    cls: float
    backtracked: bool
    backtrack_corrected: bool | None
    final_viewpoint: str
    # REVERIE remote grounding (--grounding runs, or a submission with predObjId); None: not grounded.
    rgs: int | None = None
    rgspl: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def is_reverie(episode: Episode) -> bool:
    return episode.dataset.startswith("reverie")


def collapse_repeats(trajectory: list[str]) -> list[str]:
    """The walk without consecutive repeats: staying put (turning in place) is not a move."""
    walk: list[str] = []
    for viewpoint in trajectory:
        if not walk or walk[-1] != viewpoint:
            walk.append(viewpoint)
    return walk


def _named(items: list[str]) -> str:
    shown = ", ".join(items[:_MAX_NAMED])
    return shown + (f" and {len(items) - _MAX_NAMED} more" if len(items) > _MAX_NAMED else "")


def check_trajectory(scan: Scan, episode: Episode, trajectory: list[str]) -> None:
    """Raise TrajectoryError unless the trajectory starts at the episode start and only walks graph edges."""
    eid = episode.instr_id
    if not trajectory:
        raise TrajectoryError(f"episode {eid}: the trajectory is empty; it must start at {episode.start_viewpoint}")
    unknown = list(dict.fromkeys(vp for vp in trajectory if vp not in scan))
    if unknown:
        raise TrajectoryError(
            f"episode {eid}: viewpoint(s) {_named(unknown)} are not included viewpoints of scan {scan.scan_id}"
        )
    if trajectory[0] != episode.start_viewpoint:
        raise TrajectoryError(
            f"episode {eid}: the trajectory starts at {trajectory[0]}, not at the episode start {episode.start_viewpoint}"
        )
    index, neighbours = scan.index, scan.neighbour_ids
    for step, (a, b) in enumerate(zip(trajectory, trajectory[1:], strict=False), start=1):
        # Adjacency lists, not Scan.is_edge: a sparse-matrix lookup per entry dominated scoring time.
        # Either direction counts, as in the symmetric graph the official evaluation builds.
        if a != b and index[b] not in neighbours[index[a]] and index[a] not in neighbours[index[b]]:
            raise TrajectoryError(
                f"episode {eid}: entry {step} jumps from {a} to {b}, which are not joined by a navigation-graph edge in scan {scan.scan_id}"
            )


def dtw_distance(cost: np.ndarray) -> float:
    """Dynamic time warping cost of aligning two paths, cost[i, j] = d(pred_i, ref_j) in metres."""
    n_pred, n_ref = cost.shape
    rows = cost.tolist()
    previous = [0.0] + [math.inf] * n_ref
    for i in range(n_pred):
        current = [math.inf] * (n_ref + 1)
        row = rows[i]
        for j in range(1, n_ref + 1):
            current[j] = row[j - 1] + min(previous[j], current[j - 1], previous[j - 1])
        previous = current
    return previous[n_ref]


def normalized_dtw(cost: np.ndarray, threshold_m: float = SUCCESS_DISTANCE_M) -> float:
    """nDTW = exp(-DTW / (threshold * number of reference viewpoints)), Ilharco et al. 2019."""
    return float(math.exp(-dtw_distance(cost) / (threshold_m * cost.shape[1])))


def coverage_weighted_by_length(
    cost: np.ndarray, pred_length_m: float, ref_length_m: float, threshold_m: float = SUCCESS_DISTANCE_M
) -> float:
    """CLS (Jain et al. 2019) from cost[i, j] = d(pred_i, ref_j) and the two path lengths."""
    nearest = cost.min(axis=0).tolist()  # per reference viewpoint, the closest predicted one
    coverage = sum(math.exp(-d / threshold_m) for d in nearest) / len(nearest)
    expected = coverage * ref_length_m
    denominator = expected + abs(expected - pred_length_m)
    # Only a zero-length reference walked by a zero-length prediction gets here: lengths agree.
    length_score = expected / denominator if denominator > 0 else 1.0
    return coverage * length_score


def _first_revisit(walk: list[str]) -> int | None:
    seen: set[str] = set()
    for k, viewpoint in enumerate(walk):
        if viewpoint in seen:
            return k
        seen.add(viewpoint)
    return None


def backtracking(walk_goal_dist_m: np.ndarray, walk: list[str]) -> tuple[bool, bool | None]:
    """(backtracked, corrected) of a walk without consecutive repeats, given each entry's distance to the goal.

    Backtracked: the walk returns to a viewpoint it already visited. Corrected (None unless it
    backtracked): after the first revisit it reaches a viewpoint strictly closer to the goal than
    every viewpoint reached before that revisit.
    """
    k = _first_revisit(walk)
    if k is None:
        return False, None
    dist = list(map(float, walk_goal_dist_m))
    return True, min(dist[k + 1 :], default=math.inf) < min(dist[:k])


def goal_distances(scan: Scan, episode: Episode) -> np.ndarray:
    """Distance from every viewpoint to the goal (R2R) or to the nearest goal viewpoint (REVERIE)."""
    if is_reverie(episode):
        goals = [g for g in episode.goal_viewpoints if g in scan]
        if not goals:
            raise DataError(
                f"episode {episode.instr_id}: none of its goal viewpoints is an included viewpoint of scan {scan.scan_id}"
            )
        nearest: np.ndarray = np.min(np.stack([scan.distances_from(g) for g in goals]), axis=0)
        return nearest
    return scan.distances_from(episode.goal_viewpoint)


def _start_to_goal(scan: Scan, episode: Episode) -> float:
    """Shortest distance from the start to the goal (REVERIE: the nearest goal viewpoint).

    Solved from the start, as the official evaluation does: summed in walking order, it equals
    the length of a shortest walk to the last bit, so such a walk gets SPL exactly 1.
    """
    from_start = scan.distances_from(episode.start_viewpoint)
    goals = [g for g in episode.goal_viewpoints if g in scan] if is_reverie(episode) else [episode.goal_viewpoint]
    return float(min(from_start[scan.index[g]] for g in goals))


def grounding_scores(episode: Episode, pred_obj_id: int | str | None, spl_weight: float) -> tuple[int, float]:
    """(RGS, RGSPL) of one REVERIE episode: RGS 1 when the named id is the target's; RGSPL = RGS * the SPL weight.

    As REVERIE's `eval_release.py` and DUET's `_eval_item` compare `str(pred) == str(target)`, an
    episode that names none (None) scores 0, and RGS is not gated on navigation success.
    """
    if not is_reverie(episode) or episode.target_obj_id is None:
        raise DataError(f"episode {episode.instr_id} has no target object (REVERIE only); it cannot be scored for RGS")
    rgs = int(pred_obj_id is not None and str(pred_obj_id) == str(episode.target_obj_id))
    return rgs, rgs * spl_weight


def score_episode(
    scan: Scan,
    episode: Episode,
    trajectory: list[str],
    *,
    reverie_spl: str = "annotated",
    grounding: bool = False,
    pred_obj_id: int | str | None = None,
) -> EpisodeMetrics:
    """Score one trajectory (viewpoint ids, start first) against its episode; see the module docstring for the rules.

    `grounding`: also score the object named (`pred_obj_id`, None = none) as RGS / RGSPL (REVERIE).
    """
    if reverie_spl not in REVERIE_SPL_MODES:
        raise ConfigError(
            f"unknown REVERIE SPL reference {reverie_spl!r}; choose one of {', '.join(REVERIE_SPL_MODES)}"
        )
    if not episode.has_goal:
        raise DataError(f"episode {episode.instr_id} has no ground-truth goal (a test split); it cannot be scored")
    if scan.scan_id != episode.scan:
        raise DataError(f"episode {episode.instr_id} belongs to scan {episode.scan}, not {scan.scan_id}")
    check_trajectory(scan, episode, trajectory)

    walk = collapse_repeats(trajectory)
    walk_idx = np.fromiter((scan.index[vp] for vp in walk), dtype=np.int64, count=len(walk))
    goal_dist = goal_distances(scan, episode)
    walk_goal_dist = goal_dist[walk_idx]
    nav_error = float(walk_goal_dist[-1])
    oracle_error = float(min(walk_goal_dist.tolist()))
    # Summed edge weights (the walk is checked to follow edges): walking a shortest path gives
    # exactly the shortest-path distance, so SPL is exactly 1 there.
    trajectory_length = scan.path_length(walk)

    reference = list(episode.gt_path)
    ref_rows = [scan.distances_from(vp) for vp in reference]  # the graph is undirected: d(r, w) = d(w, r)
    cost = np.array([row[walk_idx] for row in ref_rows]).T  # cost[i, j] = d(walk_i, ref_j)
    ref_length = float(sum(float(ref_rows[j][scan.index[reference[j + 1]]]) for j in range(len(reference) - 1)))

    if is_reverie(episode):
        goals = set(episode.goal_viewpoints)
        success = int(walk[-1] in goals)
        oracle_success = int(any(vp in goals for vp in walk))
        sp_length = ref_length if reverie_spl == "annotated" else _start_to_goal(scan, episode)
    else:
        success = int(nav_error < SUCCESS_DISTANCE_M)
        oracle_success = int(oracle_error < SUCCESS_DISTANCE_M)
        sp_length = _start_to_goal(scan, episode)

    longest = max(trajectory_length, sp_length)
    # A start that already is the goal (sp 0) walked without moving: the best possible path.
    weight = sp_length / longest if longest > 0 else 1.0
    spl = success * weight
    rgs, rgspl = grounding_scores(episode, pred_obj_id, weight) if grounding else (None, None)
    ndtw = normalized_dtw(cost)
    backtracked, corrected = backtracking(walk_goal_dist, walk)
    return EpisodeMetrics(
        instr_id=episode.instr_id,
        scan=episode.scan,
        dataset=episode.dataset,
        nav_error=nav_error,
        oracle_error=oracle_error,
        success=success,
        oracle_success=oracle_success,
        spl=float(spl),
        trajectory_length=trajectory_length,
        shortest_path_length=sp_length,
        steps=len(walk) - 1,
        ndtw=ndtw,
        sdtw=success * ndtw,
        cls=coverage_weighted_by_length(cost, trajectory_length, ref_length),
        backtracked=backtracked,
        backtrack_corrected=corrected,
        final_viewpoint=walk[-1],
        rgs=rgs,
        rgspl=rgspl,
    )
