"""The online topological map over a real R2R episode and small hand-made graphs."""

from __future__ import annotations

import math

import pytest

from mapgpt_cli.agent.topo_map import Sighting, TopologicalMap
from mapgpt_cli.sim.simulator import panorama_candidates


def _sightings(scan, viewpoint):
    return [Sighting(c.viewpoint, c.position, f"view {c.view_index}") for c in panorama_candidates(scan, viewpoint)]


def _start(scan, viewpoint, heading=0.0):
    return TopologicalMap(viewpoint, tuple(scan.positions_f32[scan.idx(viewpoint)]), heading)


def _walk(scan, route):
    topo = _start(scan, route[0])
    for vp in route:
        topo.observe_step(vp, _sightings(scan, vp))
    return topo


def test_numbering_follows_first_observation_in_candidate_order(scan, episode):
    route = list(episode.gt_path)
    topo = _walk(scan, route)
    expected: list[str] = [route[0]]
    for vp in route:
        for cand in panorama_candidates(scan, vp):
            if cand.viewpoint not in expected:
                expected.append(cand.viewpoint)
    assert topo.viewpoints == expected
    assert topo.place_id(route[0]) == 0
    first = [c.viewpoint for c in panorama_candidates(scan, route[0])]
    assert [topo.place_id(vp) for vp in first] == list(range(1, len(first) + 1))
    assert topo.trajectory_text() == "Place " + " ".join(str(expected.index(vp)) for vp in route)


def test_connectivity_lines_match_the_graph(scan, episode):
    route = list(episode.gt_path)
    topo = _walk(scan, route)
    lines = topo.connectivity_lines()
    assert len(lines) == len(set(route))
    for line, vp in zip(lines, route, strict=False):
        head, _, tail = line.partition(" is connected with Places ")
        assert head == f"Place {topo.place_id(vp)}"
        listed = [topo.viewpoint_of(int(i)) for i in tail.split(", ")]
        assert sorted(listed) == sorted(scan.neighbours(vp))
        assert listed == [c.viewpoint for c in panorama_candidates(scan, vp)]
    for edge in topo.edges:
        a, b = tuple(edge)
        assert scan.is_edge(a, b)


def test_supplementary_places_are_seen_but_neither_visited_nor_reachable(scan, episode):
    route = list(episode.gt_path)
    topo = _walk(scan, route)
    seen = {route[0]} | {n for vp in route for n in scan.neighbours(vp)}
    expected = seen - set(route) - set(scan.neighbours(route[-1]))
    supplementary = topo.supplementary_ids()
    assert {topo.viewpoint_of(i) for i in supplementary} == expected
    assert supplementary == sorted(supplementary)
    assert expected, "this episode should leave some places unexplored"
    for place_id in supplementary:
        assert topo.observation(place_id).startswith("view ")


def test_revisit_keeps_first_adjacency_and_dedups_map_lines(scan, episode):
    start, nxt = episode.gt_path[0], episode.gt_path[1]
    topo = _walk(scan, [start, nxt, start])
    assert topo.trajectory_text() == f"Place 0 {topo.place_id(nxt)} 0"
    assert len(topo.connectivity_lines()) == 2
    assert topo.explored_ids() == [0, topo.place_id(nxt)]
    assert topo.visited == {start, nxt}


def test_shortest_known_path_walks_observed_edges(scan, episode):
    route = list(episode.gt_path)
    topo = _walk(scan, route)
    here = route[-1]
    for place_id in topo.supplementary_ids():
        path = topo.shortest_known_path(here, topo.viewpoint_of(place_id))
        assert path is not None and path[0] == here and path[-1] == topo.viewpoint_of(place_id)
        assert all(frozenset(pair) in topo.edges for pair in zip(path, path[1:], strict=False))
        assert scan.path_length(path) >= scan.distance(here, path[-1]) - 1e-6


def test_unknown_viewpoint_cannot_be_stood_on(scan, episode):
    topo = _start(scan, episode.gt_path[0])
    with pytest.raises(ValueError, match="never observed"):
        topo.observe_step(episode.gt_path[2], [])
    assert topo.shortest_known_path(episode.gt_path[0], "nowhere") is None


# -- hand-made graphs -----------------------------------------------------------------


def _square():
    """a(0,0) - b(1,0) - c(1,1) and a - d(0,1) - c: two routes from a to c, via b is shorter."""
    pos = {"a": (0.0, 0.0, 0.0), "b": (1.0, 0.0, 0.0), "c": (1.0, 1.2, 0.0), "d": (0.0, 1.5, 0.0)}
    topo = TopologicalMap("a", pos["a"])
    topo.observe_step("a", [Sighting("b", pos["b"], "b0"), Sighting("d", pos["d"], "d0")])
    topo.observe_step("b", [Sighting("a", pos["a"], "a1"), Sighting("c", pos["c"], "c1")])
    return topo, pos


def test_observation_is_replaced_by_the_latest_sighting():
    topo, pos = _square()
    assert topo.observation(topo.place_id("a")) == "a1"
    assert topo.last_seen_step(topo.place_id("a")) == 1
    assert topo.last_seen_step(topo.place_id("d")) == 0
    topo.observe_step("c", [Sighting("b", pos["b"], "b2"), Sighting("d", pos["d"], "d2")])
    assert topo.observation(topo.place_id("d")) == "d2"
    assert topo.viewpoints == ["a", "b", "d", "c"]
    assert topo.supplementary_ids() == []  # a, b, c visited; d is a current candidate


def test_supplementary_excludes_current_candidates_and_visited():
    topo, pos = _square()
    # At b: a visited, c is a current candidate, d seen from a only.
    assert topo.supplementary_ids() == [topo.place_id("d")]
    assert topo.current_candidates == ["a", "c"]


def test_shortest_known_path_prefers_fewer_metres():
    topo, pos = _square()
    topo.observe_step("c", [Sighting("b", pos["b"]), Sighting("d", pos["d"])])
    # From c to a: c-b-a is 1.2 + 1.0, c-d-a is 1.04 + 1.5.
    assert topo.shortest_known_path("c", "a") == ["c", "b", "a"]
    assert topo.shortest_known_path("a", "d") == ["a", "d"]
    assert topo.shortest_known_path("c", "c") == ["c"]


def test_coordinates_are_in_the_start_frame():
    # Facing +x (heading pi/2): a place 2 m along +x is 2 m ahead, one 1 m along -y is 1 m to the right.
    topo = TopologicalMap("s", (5.0, 5.0, 1.0), math.pi / 2)
    topo.observe_step("s", [Sighting("ahead", (7.0, 5.0, 1.0)), Sighting("right", (5.0, 4.0, 1.5))])
    coords = {c.place_id: c for c in topo.coordinates()}
    assert coords[1].x_m == pytest.approx(0.0, abs=1e-9) and coords[1].y_m == pytest.approx(2.0)
    assert coords[2].x_m == pytest.approx(1.0) and coords[2].y_m == pytest.approx(0.0, abs=1e-9)
    assert coords[2].z_m == pytest.approx(0.5)
    assert topo.coordinate_lines() == [
        "Place 0 is at x=0.0, y=0.0, z=0.0",
        "Place 1 is at x=0.0, y=2.0, z=0.0",
        "Place 2 is at x=1.0, y=0.0, z=0.5",
    ]
