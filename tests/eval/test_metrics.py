"""Metrics of one trajectory: hand-made graphs for the definitions, the real data for the oracle."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from mapgpt_cli.data.episodes import Episode, load_episodes
from mapgpt_cli.data.paths import connectivity_file
from mapgpt_cli.errors import ConfigError, DataError, TrajectoryError
from mapgpt_cli.eval.metrics import (
    backtracking,
    collapse_repeats,
    coverage_weighted_by_length,
    dtw_distance,
    normalized_dtw,
    score_episode,
)
from mapgpt_cli.sim.scan import Scan, load_scan, parse_connectivity


# -- hand-made graphs ---------------------------------------------------------------------------
def make_scan(positions: dict[str, tuple[float, float]], edges: list[tuple[str, str]], scan_id: str = "toy") -> Scan:
    """A Scan over named viewpoints at (x, y, 0) joined by the given undirected edges."""
    names = list(positions)
    linked = {(a, b) for a, b in edges} | {(b, a) for a, b in edges}
    records = []
    for name in names:
        x, y = positions[name]
        pose = [1.0, 0.0, 0.0, x, 0.0, 1.0, 0.0, y, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
        records.append(
            {"image_id": name, "pose": pose, "included": True, "unobstructed": [(name, o) in linked for o in names]}
        )
    return parse_connectivity(scan_id, records)


def grid_scan(width: int = 4, height: int = 3) -> Scan:
    """Unit-spaced 4-connected grid; viewpoint "i,j" sits at (i, j), as networkx.grid_graph([height, width])."""
    positions = {f"{i},{j}": (float(i), float(j)) for i in range(width) for j in range(height)}
    edges = [(f"{i},{j}", f"{i + 1},{j}") for i in range(width - 1) for j in range(height)]
    edges += [(f"{i},{j}", f"{i},{j + 1}") for i in range(width) for j in range(height - 1)]
    return make_scan(positions, edges, "grid")


def vp(*cells: tuple[int, int]) -> list[str]:
    return [f"{i},{j}" for i, j in cells]


def r2r_episode(gt_path: list[str], instr_id: str = "1_0", scan: str = "grid") -> Episode:
    return Episode(
        instr_id=instr_id,
        dataset="r2r",
        scan=scan,
        path_id="1",
        instruction="go",
        start_viewpoint=gt_path[0],
        start_heading_rad=0.0,
        gt_path=tuple(gt_path),
    )


def cost_matrix(scan: Scan, prediction: list[str], reference: list[str]) -> np.ndarray:
    return np.array([[scan.distance(p, r) for r in reference] for p in prediction])


def line_scan(spacing_m: float, count: int) -> Scan:
    """Viewpoints v0..v{count-1} on the x axis, each joined to the next."""
    positions = {f"v{k}": (k * spacing_m, 0.0) for k in range(count)}
    return make_scan(positions, [(f"v{k}", f"v{k + 1}") for k in range(count - 1)], "line")


# -- nDTW / sDTW / CLS against the reference implementations' doctests ------------------------
def test_ndtw_and_sdtw_match_the_r4r_reference_values() -> None:
    scan = grid_scan()
    prediction = vp((0, 0), (1, 0), (2, 0), (3, 0))
    reference = vp((0, 0), (1, 0), (2, 1), (3, 2))
    cost = cost_matrix(scan, prediction, reference)
    assert dtw_distance(cost) == pytest.approx(3.0)
    assert normalized_dtw(cost) == pytest.approx(0.77880078307140488)
    m = score_episode(scan, r2r_episode(reference), prediction)
    assert m.ndtw == pytest.approx(0.77880078307140488)
    assert m.sdtw == pytest.approx(0.77880078307140488)  # final (3,0) is 2 m from the goal: a success
    short = score_episode(scan, r2r_episode(reference), prediction[:2])
    assert short.success == 0 and short.sdtw == 0.0 and short.ndtw > 0.0


def test_cls_matches_the_r4r_reference_values() -> None:
    scan = grid_scan()
    path_a = vp((0, 0), (1, 0), (1, 1), (2, 1), (2, 2), (3, 2))
    path_b = vp((0, 0), (0, 1), (1, 1), (2, 1), (3, 1), (3, 2))
    path_c = vp((0, 1), (1, 1), (2, 1), (3, 1))

    def cls(prediction: list[str], reference: list[str]) -> float:
        cost = cost_matrix(scan, prediction, reference)
        return coverage_weighted_by_length(cost, scan.path_length(prediction), scan.path_length(reference))

    assert cls(path_a, path_a) == pytest.approx(1.0)
    assert cls(path_a, path_b) == pytest.approx(0.81994915125863865)
    assert cls(path_a, path_c) == pytest.approx(0.44197196102702557)
    assert score_episode(scan, r2r_episode(path_b), path_a).cls == pytest.approx(0.81994915125863865)


def test_ndtw_normalises_by_the_number_of_reference_viewpoints() -> None:
    cost = np.array([[0.0, 1.0, 2.0], [1.0, 0.0, 1.0]])  # 2 predicted x 3 reference viewpoints
    assert dtw_distance(cost) == pytest.approx(1.0)  # (0,0) -> (1,1) -> (1,2): 0 + 0 + 1
    assert normalized_dtw(cost, threshold_m=3.0) == pytest.approx(math.exp(-1.0 / 9.0))
    # the same alignment with the roles swapped: 2 reference viewpoints, a larger penalty
    assert dtw_distance(cost.T) == pytest.approx(1.0)
    assert normalized_dtw(cost.T, threshold_m=3.0) == pytest.approx(math.exp(-1.0 / 6.0))


def test_following_the_reference_exactly_scores_one_everywhere() -> None:
    scan = grid_scan()
    reference = vp((0, 0), (1, 0), (1, 1), (2, 1), (2, 2))
    m = score_episode(scan, r2r_episode(reference), reference)
    assert (m.nav_error, m.success, m.spl, m.ndtw, m.sdtw, m.cls) == (0.0, 1, 1.0, 1.0, 1.0, 1.0)
    assert m.trajectory_length == pytest.approx(4.0) and m.shortest_path_length == pytest.approx(4.0)
    assert m.steps == 4


# -- R2R rules ----------------------------------------------------------------------------------
def test_success_needs_strictly_less_than_three_metres() -> None:
    scan = line_scan(1.5, 3)  # v0 at 0 m, v1 at 1.5 m, v2 at 3.0 m: every distance exact in binary
    episode = r2r_episode(["v0", "v1", "v2"], scan="line")
    at_three = score_episode(scan, episode, ["v0"])
    assert at_three.nav_error == 3.0 and at_three.oracle_error == 3.0
    assert at_three.success == 0 and at_three.oracle_success == 0 and at_three.spl == 0.0
    inside = score_episode(scan, episode, ["v0", "v1"])
    assert inside.nav_error == 1.5 and inside.success == 1 and inside.spl == 1.0


def test_spl_divides_shortest_by_the_longer_of_walked_and_shortest() -> None:
    # a square detour: s -> a -> b -> g is 3 m, the direct edge s -> g 1 m
    positions = {"s": (0.0, 0.0), "g": (1.0, 0.0), "a": (0.0, 1.0), "b": (1.0, 1.0)}
    scan = make_scan(positions, [("s", "g"), ("s", "a"), ("a", "b"), ("b", "g")], "square")
    episode = r2r_episode(["s", "g"], scan="square")
    detour = score_episode(scan, episode, ["s", "a", "b", "g"])
    assert detour.success == 1
    assert detour.trajectory_length == pytest.approx(3.0)
    assert detour.spl == pytest.approx(1.0 / 3.0)
    stay = score_episode(scan, episode, ["s", "s", "s"])
    assert stay.trajectory_length == 0.0 and stay.steps == 0 and stay.nav_error == pytest.approx(1.0)
    assert stay.success == 1 and stay.spl == pytest.approx(1.0)  # 1 m from the goal counts, as officially


def test_oracle_error_is_the_closest_approach() -> None:
    scan = line_scan(2.0, 5)  # v0..v4 at 0, 2, 4, 6, 8 m
    episode = r2r_episode(["v0", "v1", "v2", "v3", "v4"], scan="line")
    m = score_episode(scan, episode, ["v0", "v1", "v2", "v3", "v2", "v1"])
    assert m.nav_error == pytest.approx(6.0) and m.success == 0
    assert m.oracle_error == pytest.approx(2.0) and m.oracle_success == 1
    assert m.trajectory_length == pytest.approx(10.0) and m.steps == 5


def test_turning_in_place_changes_nothing_but_is_not_a_step() -> None:
    scan = grid_scan()
    reference = vp((0, 0), (1, 0), (2, 0), (2, 1))
    walk = vp((0, 0), (1, 0), (1, 1))
    with_turns = vp((0, 0), (0, 0), (0, 0), (1, 0), (1, 0), (1, 1), (1, 1))
    plain, turned = (
        score_episode(scan, r2r_episode(reference), walk),
        score_episode(scan, r2r_episode(reference), with_turns),
    )
    assert plain == turned
    assert turned.steps == 2


# -- backtracking -------------------------------------------------------------------------------
def test_backtracking_definition_on_a_line() -> None:
    scan = line_scan(1.0, 6)  # goal v5
    episode = r2r_episode(["v0", "v1", "v2", "v3", "v4", "v5"], scan="line")
    straight = score_episode(scan, episode, ["v0", "v1", "v2"])
    assert straight.backtracked is False and straight.backtrack_corrected is None
    turned_in_place = score_episode(scan, episode, ["v0", "v1", "v1", "v1", "v2"])
    assert turned_in_place.backtracked is False  # staying put is not a return
    back_and_beyond = score_episode(scan, episode, ["v0", "v1", "v2", "v1", "v2", "v3"])
    assert back_and_beyond.backtracked is True and back_and_beyond.backtrack_corrected is True
    back_only = score_episode(scan, episode, ["v0", "v1", "v2", "v1", "v2"])
    assert back_only.backtracked is True and back_only.backtrack_corrected is False  # v2 is not strictly closer


def test_backtracking_uses_the_best_distance_before_the_first_revisit() -> None:
    walk = ["a", "b", "c", "b", "d", "e"]
    goal_dist = np.array([5.0, 4.0, 2.0, 4.0, 3.0, 1.0])  # c (2 m) was reached before returning to b
    assert backtracking(goal_dist, walk) == (True, True)  # e at 1 m beats 2 m
    goal_dist_no_fix = np.array([5.0, 4.0, 2.0, 4.0, 3.0, 2.0])
    assert backtracking(goal_dist_no_fix, walk) == (True, False)  # 2 m only equals the best
    assert backtracking(np.array([1.0, 0.5]), ["a", "b"]) == (False, None)
    assert collapse_repeats(["a", "a", "b", "b", "a"]) == ["a", "b", "a"]


# -- REVERIE --------------------------------------------------------------------------------------
def reverie_episode(gt_path: list[str], goals: list[str], scan: str = "line") -> Episode:
    return Episode(
        instr_id="7_12_0",
        dataset="reverie",
        scan=scan,
        path_id="7",
        instruction="find it",
        start_viewpoint=gt_path[0],
        start_heading_rad=0.0,
        gt_path=tuple(gt_path),
        target_obj_id="12",
        goal_viewpoints=tuple(goals),
    )


def test_reverie_success_is_ending_where_the_object_is_visible() -> None:
    scan = line_scan(1.0, 8)  # v0..v7, 1 m apart
    # annotated path v0..v4 (4 m); the object is visible from v2 and v4
    episode = reverie_episode(["v0", "v1", "v2", "v3", "v4"], ["v2", "v4"])
    near = score_episode(scan, episode, ["v0", "v1", "v2"])
    assert near.success == 1 and near.nav_error == 0.0
    assert near.spl == pytest.approx(1.0)  # 2 m walked against the 4 m annotated path: max(2, 4) = 4
    assert near.shortest_path_length == pytest.approx(4.0)
    shortest = score_episode(scan, episode, ["v0", "v1", "v2"], reverie_spl="shortest")
    assert shortest.shortest_path_length == pytest.approx(2.0) and shortest.spl == pytest.approx(1.0)
    # one metre past a goal viewpoint is a failure, although R2R's 3 m rule would accept it
    past = score_episode(scan, episode, ["v0", "v1", "v2", "v3"])
    assert past.success == 0 and past.nav_error == pytest.approx(1.0) and past.oracle_success == 1
    overshoot = score_episode(scan, episode, ["v0", "v1", "v2", "v3", "v4", "v5", "v4"])
    assert overshoot.success == 1 and overshoot.trajectory_length == pytest.approx(6.0)
    assert overshoot.spl == pytest.approx(4.0 / 6.0)
    assert score_episode(
        scan, episode, ["v0", "v1", "v2", "v3", "v4", "v5", "v4"], reverie_spl="shortest"
    ).spl == pytest.approx(2.0 / 6.0)


def test_reverie_oracle_error_is_distance_to_the_nearest_goal() -> None:
    scan = line_scan(1.0, 8)
    episode = reverie_episode(["v3", "v4", "v5"], ["v0", "v5"])
    m = score_episode(scan, episode, ["v3", "v2", "v1"])
    assert m.nav_error == pytest.approx(1.0) and m.oracle_error == pytest.approx(1.0)
    assert m.success == 0 and m.oracle_success == 0


def test_unknown_reverie_spl_mode_is_a_config_error() -> None:
    scan = line_scan(1.0, 3)
    with pytest.raises(ConfigError, match="annotated, shortest"):
        score_episode(scan, reverie_episode(["v0", "v1"], ["v1"]), ["v0"], reverie_spl="oracle")


# -- invalid trajectories ----------------------------------------------------------------------
@pytest.mark.parametrize(
    ("trajectory", "named"),
    [
        ([], "empty"),
        (["1,0", "2,0"], "1,0"),  # does not start at the episode start
        (["0,0", "1,0", "3,0"], "3,0"),  # jumps over 2,0
        (["0,0", "1,1"], "1,1"),  # the grid has no diagonal edges
        (["0,0", "nowhere"], "nowhere"),
    ],
)
def test_invalid_trajectories_raise_naming_episode_and_viewpoint(trajectory: list[str], named: str) -> None:
    scan = grid_scan()
    episode = r2r_episode(vp((0, 0), (1, 0), (2, 0)), instr_id="42_1")
    with pytest.raises(TrajectoryError) as info:
        score_episode(scan, episode, trajectory)
    message = str(info.value)
    assert "42_1" in message and named in message and "\n" not in message


def test_a_walk_along_edges_with_turns_is_valid() -> None:
    scan = grid_scan()
    episode = r2r_episode(vp((0, 0), (1, 0), (2, 0)))
    assert score_episode(scan, episode, vp((0, 0), (0, 1), (0, 1), (1, 1), (1, 0))).steps == 3


def test_episode_without_goal_cannot_be_scored() -> None:
    scan = grid_scan()
    test_split_episode = r2r_episode(vp((0, 0)))
    with pytest.raises(DataError, match="no ground-truth goal"):
        score_episode(scan, test_split_episode, vp((0, 0)))


# -- the real data --------------------------------------------------------------------------------
def fresh_scan(data_dir: Path, scan_id: str) -> Scan:
    """A Scan with empty shortest-path caches (load_scan shares one per process)."""
    path = connectivity_file(data_dir, scan_id)
    return parse_connectivity(scan_id, json.loads(path.read_text()), str(path))


def test_scoring_solves_few_shortest_path_sources(data_dir: Path) -> None:
    episode = load_episodes(data_dir, "r2r", "val_unseen")[0]
    scan = fresh_scan(data_dir, episode.scan)
    walk = scan.shortest_path(episode.start_viewpoint, episode.goal_viewpoint)
    solved_for_walk = len(scan._dist_rows)
    score_episode(scan, episode, walk)
    # goal + reference viewpoints (+ the start, already solved): never one source per viewpoint
    assert len(scan._dist_rows) - solved_for_walk <= len(set(episode.gt_path)) + 1
    assert len(scan._dist_rows) < len(scan.viewpoints) / 4


def test_real_jump_names_both_viewpoints(data_dir: Path) -> None:
    episode = load_episodes(data_dir, "r2r", "val_unseen")[0]
    scan = load_scan(data_dir, episode.scan)
    far = max(scan.viewpoints, key=lambda v: scan.distance(episode.start_viewpoint, v))
    with pytest.raises(TrajectoryError) as info:
        score_episode(scan, episode, [episode.start_viewpoint, far])
    assert episode.instr_id in str(info.value) and far in str(info.value) and episode.start_viewpoint in str(info.value)


def test_r2r_val_unseen_shortest_path_oracle_scores_100(data_dir: Path) -> None:
    episodes = load_episodes(data_dir, "r2r", "val_unseen")
    results = []
    for ep in episodes:
        scan = load_scan(data_dir, ep.scan)
        results.append(score_episode(scan, ep, scan.shortest_path(ep.start_viewpoint, ep.goal_viewpoint)))
    assert len(results) == 2349
    assert all(m.success == 1 and m.nav_error == 0.0 for m in results)
    # exactly 1: the walked length and the shortest distance are summed in the same order
    assert all(m.spl == 1.0 for m in results)
    assert all(m.backtracked is False for m in results)


@pytest.mark.parametrize("reverie_spl", ["annotated", "shortest"])
def test_reverie_val_unseen_nearest_goal_oracle_scores_100(data_dir: Path, reverie_spl: str) -> None:
    episodes = load_episodes(data_dir, "reverie", "val_unseen")
    spls, successes = [], []
    for ep in episodes:
        scan = load_scan(data_dir, ep.scan)
        dist = scan.distances_from(ep.start_viewpoint)
        goal = min(ep.goal_viewpoints, key=lambda g: dist[scan.idx(g)])
        m = score_episode(scan, ep, scan.shortest_path(ep.start_viewpoint, goal), reverie_spl=reverie_spl)
        spls.append(m.spl)
        successes.append(m.success)
    assert len(episodes) == 3521
    assert all(successes)
    # The original release's val paths all end at a goal viewpoint, so the nearest goal is never
    # farther than the annotated path: SPL is 1 against either reference length.
    assert min(spls) == 1.0


def test_reverie_viewpoint_with_an_empty_visible_pos_entry_is_no_success(data_dir: Path) -> None:
    # The official eval_release.py counts a viewpoint only when the target's entry there lists
    # views; walking to one whose entry is empty fails (SR, OSR 0) and is still metres away.
    checked = 0
    bboxes: dict[str, dict] = {}  # a scan's file is read once, not once per episode
    for ep in load_episodes(data_dir, "reverie", "val_unseen"):
        if ep.scan not in bboxes:
            bboxes[ep.scan] = json.loads((data_dir / "REVERIE" / "bbox" / f"{ep.scan}.json").read_text())
        bbox = bboxes[ep.scan]
        empty = sorted(
            vp
            for vp, objects in bbox.items()
            if objects.get(ep.target_obj_id, {"visible_pos": [1]})["visible_pos"] == []
        )
        scan = load_scan(data_dir, ep.scan)
        reachable = [vp for vp in empty if vp in scan and vp != ep.start_viewpoint]
        route = [scan.shortest_path(ep.start_viewpoint, vp) for vp in reachable]
        clean = [r for r in route if not set(r) & set(ep.goal_viewpoints)]
        if not clean:
            continue
        m = score_episode(scan, ep, clean[0])
        assert (m.success, m.oracle_success, m.spl) == (0, 0, 0.0)
        assert m.nav_error > 0.0 and clean[0][-1] not in ep.goal_viewpoints
        checked += 1
        if checked == 20:
            break
    assert checked == 20
