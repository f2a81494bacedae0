"""Panoramic candidates and the Simulator walk: hand-made graphs and all 90 real scans."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from mapgpt_cli.data.jsonio import read_json
from mapgpt_cli.data.paths import connectivity_file
from mapgpt_cli.errors import DataError, TrajectoryError
from mapgpt_cli.sim.geometry import VIEW_COUNT, view_elevation, view_heading
from mapgpt_cli.sim.scan import Scan, load_scan, parse_connectivity
from mapgpt_cli.sim.simulator import (
    Simulator,
    candidate_rows,
    candidate_sets_for_scan,
    clear_caches,
    navigable_locations,
    panorama_candidates,
)


def _record(image_id: str, xyz: tuple[float, float, float], unobstructed: list[bool]) -> dict:
    pose = [1, 0, 0, xyz[0], 0, 1, 0, xyz[1], 0, 0, 1, xyz[2], 0, 0, 0, 1]
    return {
        "image_id": image_id,
        "pose": pose,
        "included": True,
        "visible": unobstructed,
        "unobstructed": unobstructed,
        "height": 1.5,
    }


def _at(bearing_deg: float, distance_m: float, rise_m: float = 0.0) -> tuple[float, float, float]:
    b = math.radians(bearing_deg)
    return (distance_m * math.sin(b), distance_m * math.cos(b), 1.5 + rise_m)


def _star() -> Scan:
    """A hub with spokes at chosen bearings (heading 0 = +y, clockwise); json order is shuffled."""
    spokes = {
        "stairs_up": _at(180, 2.0, 2.0),  # 45 degrees up behind: closest to the upper view at 180
        "east": _at(90, 2.0),
        "east_by_south": _at(105, 1.0),  # exactly between views 15 and 16: MapGPT keeps the first
        "ahead_left": _at(-20, 3.0),
        "ahead_right": _at(10, 3.0),
    }
    names = ["hub", *spokes]
    records = [_record("hub", (0.0, 0.0, 1.5), [n != "hub" for n in names])]
    records += [_record(n, xyz, [m == "hub" for m in names]) for n, xyz in spokes.items()]
    return parse_connectivity("star", records)


def test_candidates_come_in_sweep_order_with_the_closest_view() -> None:
    scan = _star()
    cands = panorama_candidates(scan, "hub")
    # Sweep order: view 0 (heading 0, looking down) meets both spokes ahead, nearer one first;
    # then view 2 meets "east", view 3 "east_by_south", view 5 the stairs. Json order plays no part.
    assert [c.viewpoint for c in cands] == ["ahead_right", "ahead_left", "east", "east_by_south", "stairs_up"]
    views = {c.viewpoint: c.view_index for c in cands}
    assert views == {"ahead_right": 12, "ahead_left": 23, "east": 15, "east_by_south": 15, "stairs_up": 30}
    by_id = {c.viewpoint: c for c in cands}
    stairs = by_id["stairs_up"]
    assert stairs.heading_rad == view_heading(30) == math.pi and stairs.elevation_rad == math.pi / 6
    assert stairs.rel_elevation_rad == pytest.approx(math.pi / 4, abs=1e-6)
    assert stairs.angular_distance_rad == pytest.approx(math.pi / 12, abs=1e-6)
    assert stairs.distance_m == pytest.approx(math.sqrt(8.0), abs=1e-9)
    assert by_id["east_by_south"].rel_heading_rad == pytest.approx(math.radians(105), abs=1e-6)
    assert by_id["ahead_left"].rel_heading_rad == pytest.approx(math.radians(330 + 10), abs=1e-6)  # not wrapped


def test_lone_viewpoint_has_no_candidates() -> None:
    scan = parse_connectivity(
        "pair", [_record("a", (0, 0, 1.5), [False, False]), _record("b", (0, 2, 1.5), [False, False])]
    )
    assert panorama_candidates(scan, "a") == []
    assert candidate_sets_for_scan(scan) == {"a": [], "b": []}
    assert [n.viewpoint for n in navigable_locations(scan, "a", 0.0, 0.0)] == ["a"]


def test_navigable_locations_are_sorted_by_angular_distance() -> None:
    scan = _star()
    here = navigable_locations(scan, "hub", 0.0, 0.0)
    assert [n.viewpoint for n in here] == ["hub", "ahead_right", "ahead_left"]
    assert here[0].rel_heading_rad == here[0].rel_distance == 0.0
    assert here[1].rel_distance == pytest.approx(3.0, abs=1e-6)
    looking_down = navigable_locations(scan, "hub", math.pi, -math.pi / 6)
    assert [n.viewpoint for n in looking_down] == ["hub", "stairs_up"]
    assert looking_down[1].rel_elevation_rad == pytest.approx(math.pi / 4 + math.pi / 6, abs=1e-6)


@pytest.mark.slow
def test_every_neighbour_appears_exactly_once_on_all_90_scans(data_dir: Path) -> None:
    scans = (data_dir / "connectivity" / "scans.txt").read_text().split()
    assert len(scans) == 90
    viewpoints = 0
    for scan_id in scans:
        scan = load_scan(data_dir, scan_id)
        for viewpoint, cands in candidate_sets_for_scan(scan).items():
            ids = [c.viewpoint for c in cands]
            assert len(ids) == len(set(ids)), (scan_id, viewpoint)
            assert set(ids) == set(scan.neighbours(viewpoint)), (scan_id, viewpoint)
            viewpoints += 1
    assert viewpoints == 10567


def _fresh(data_dir: Path, scan_id: str) -> Scan:
    """A Scan object of its own, so no cache is shared with load_scan's."""
    path = connectivity_file(data_dir, scan_id)
    return parse_connectivity(scan_id, read_json(path), str(path))


@pytest.mark.parametrize("scan_id", ["zsNo4HB9uLZ", "2azQ1b91cZZ"])
def test_whole_scan_sweep_equals_per_viewpoint_sweep(data_dir: Path, scan_id: str) -> None:
    whole = candidate_sets_for_scan(_fresh(data_dir, scan_id))
    single = _fresh(data_dir, scan_id)
    assert whole == {vp: panorama_candidates(single, vp) for vp in single.viewpoints}


def test_chosen_view_is_the_closest_of_the_36(data_dir: Path) -> None:
    """Cross-check the vectorised sweep against 36 separate navigable_locations calls."""
    scan = load_scan(data_dir, "2azQ1b91cZZ")
    for viewpoint in scan.viewpoints:
        best: dict[str, tuple[float, int]] = {}
        first_seen: list[str] = []
        for view in range(VIEW_COUNT):
            for loc in navigable_locations(scan, viewpoint, view_heading(view), view_elevation(view))[1:]:
                dist = math.sqrt(loc.rel_heading_rad**2 + loc.rel_elevation_rad**2)
                if loc.viewpoint not in best:
                    first_seen.append(loc.viewpoint)
                if loc.viewpoint not in best or dist < best[loc.viewpoint][0]:
                    best[loc.viewpoint] = (dist, view)
        cands = panorama_candidates(scan, viewpoint)
        assert [c.viewpoint for c in cands] == first_seen
        assert {c.viewpoint: (c.angular_distance_rad, c.view_index) for c in cands} == best


def test_panorama_candidates_returns_a_copy_of_the_cache() -> None:
    scan = _star()
    first = panorama_candidates(scan, "hub")
    first.clear()
    assert len(panorama_candidates(scan, "hub")) == 5
    clear_caches()
    assert panorama_candidates(scan, "hub") == candidate_sets_for_scan(scan)["hub"]


def test_simulator_walks_candidates_and_records_the_trajectory(data_dir: Path) -> None:
    scan = load_scan(data_dir, "zsNo4HB9uLZ")
    start, goal = scan.viewpoints[0], scan.viewpoints[-1]
    route = scan.shortest_path(start, goal)
    sim = Simulator(scan, start, 1.0)
    assert sim.state.heading_rad == 2 * (math.pi * 2 / 12) and sim.state.view_index == 14
    for nxt in route[1:]:
        chosen = next(c for c in sim.candidates() if c.viewpoint == nxt)
        sim.move_to(nxt)
        assert sim.state.viewpoint == nxt
        assert (sim.state.heading_rad, sim.state.elevation_rad) == (chosen.heading_rad, 0.0)
        assert sim.state.view_index == 12 + chosen.view_index % 12
    assert [entry[0] for entry in sim.trajectory] == route
    assert sim.trajectory[0] == (start, 2 * (math.pi * 2 / 12), 0.0)
    assert scan.path_length([entry[0] for entry in sim.trajectory]) == pytest.approx(scan.distance(start, goal))


def test_simulator_rejects_non_candidates_and_bad_action_indices(data_dir: Path) -> None:
    scan = load_scan(data_dir, "zsNo4HB9uLZ")
    here = scan.viewpoints[0]
    far = next(vp for vp in scan.viewpoints if vp != here and not scan.is_edge(here, vp))
    sim = Simulator(scan, here, 0.0)
    with pytest.raises(TrajectoryError, match=f"{far} is not a navigable candidate of viewpoint {here}"):
        sim.move_to(far)
    with pytest.raises(TrajectoryError, match=f"{here} is not a navigable candidate"):
        sim.move_to(here)  # staying is not a move
    with pytest.raises(TrajectoryError, match="action index 99 is out of range"):
        sim.make_action(99, 0.0, 0.0)
    with pytest.raises(DataError, match="not an included viewpoint"):
        Simulator(scan, "nowhere", 0.0)
    assert len(sim.trajectory) == 1  # failed moves leave no trace


def test_make_action_turns_in_place_and_moves(data_dir: Path) -> None:
    scan = _star()
    sim = Simulator(scan, "hub", 0.0)
    state = sim.make_action(0, 1.0, 1.0)  # turn right and look up, staying put
    assert (state.viewpoint, state.view_index) == ("hub", 25)
    sim = Simulator(scan, "hub", 0.0)
    moved = sim.make_action(1, 0.0, 0.0)  # navigable[1] is the spoke nearest the view centre
    assert moved.viewpoint == "ahead_right" and moved.view_index == 12
    assert [entry[0] for entry in sim.trajectory] == ["hub", "ahead_right"]


def test_candidate_rows_name_directions_relative_to_the_agent() -> None:
    scan = _star()
    ahead = {r.candidate.viewpoint: r.direction for r in candidate_rows(scan, "hub", 0.0)}
    assert ahead == {
        "ahead_right": "go forward",
        "ahead_left": "turn left",
        "east": "turn right",
        "east_by_south": "turn right",
        "stairs_up": "go up",
    }
    behind = {r.candidate.viewpoint: r.direction for r in candidate_rows(scan, "hub", math.pi)}
    assert behind["ahead_right"] == "turn around" and behind["east"] == "turn left"
    assert all(r.objects == () for r in candidate_rows(scan, "hub", 0.0))  # no data folder, no objects
