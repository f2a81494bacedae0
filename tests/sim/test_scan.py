"""Connectivity graphs: included viewpoints, edges, and shortest paths against networkx."""

from __future__ import annotations

import json
import math
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

from mapgpt_cli.errors import DataError
from mapgpt_cli.sim.scan import load_scan, parse_connectivity


def _record(image_id: str, xyz: tuple[float, float, float], unobstructed: list[bool], included: bool = True) -> dict:
    pose = [1, 0, 0, xyz[0], 0, 1, 0, xyz[1], 0, 0, 1, xyz[2], 0, 0, 0, 1]
    return {
        "image_id": image_id,
        "pose": pose,
        "included": included,
        "visible": unobstructed,
        "unobstructed": unobstructed,
        "height": 1.5,
    }


def _line_graph() -> list[dict]:
    # a - b - c in a row 2 m apart; d is excluded although c says it is unobstructed.
    return [
        _record("a", (0, 0, 1.5), [False, True, False, False]),
        _record("b", (0, 2, 1.5), [True, False, True, False]),
        _record("c", (0, 4, 1.5), [False, True, False, True]),
        _record("d", (0, 6, 1.5), [False, False, True, False], included=False),
    ]


def test_excluded_viewpoints_are_not_navigable() -> None:
    scan = parse_connectivity("toy", _line_graph())
    assert scan.viewpoints == ["a", "b", "c"]
    assert scan.neighbours("c") == ["b"]
    assert "d" not in scan
    with pytest.raises(DataError, match="viewpoint d is not an included viewpoint of scan toy"):
        scan.idx("d")


def test_shortest_paths_on_a_hand_made_graph() -> None:
    scan = parse_connectivity("toy", _line_graph())
    assert scan.distance("a", "c") == pytest.approx(4.0)
    assert scan.shortest_path("a", "c") == ["a", "b", "c"]
    assert scan.shortest_path("b", "b") == ["b"]
    assert scan.is_edge("a", "b") and not scan.is_edge("a", "c")


def test_dangling_reference_is_reported() -> None:
    records = _line_graph()
    records[0]["unobstructed"] = [False, True]  # fewer flags than viewpoints
    with pytest.raises(DataError, match="dangling"):
        parse_connectivity("toy", records)


def test_unknown_scan(data_dir: Path) -> None:
    with pytest.raises(DataError, match="scan nope is unknown"):
        load_scan(data_dir, "nope")


@pytest.mark.parametrize("scan_id", ["8194nk5LbLH", "zsNo4HB9uLZ", "17DRP5sb8fy"])
def test_distances_match_networkx_as_the_official_eval_builds_it(data_dir: Path, scan_id: str) -> None:
    records = json.loads((data_dir / "connectivity" / f"{scan_id}_connectivity.json").read_text())
    graph = nx.Graph()
    for _i, item in enumerate(records):
        if not item["included"]:
            continue
        for j, ok in enumerate(item["unobstructed"]):
            if ok and records[j]["included"]:
                a = np.array([item["pose"][3], item["pose"][7], item["pose"][11]])
                b = np.array([records[j]["pose"][3], records[j]["pose"][7], records[j]["pose"][11]])
                graph.add_edge(item["image_id"], records[j]["image_id"], weight=float(np.linalg.norm(a - b)))
    scan = load_scan(data_dir, scan_id)
    lengths = dict(nx.all_pairs_dijkstra_path_length(graph))
    for source in list(lengths)[:10]:
        row = scan.distances_from(source)
        for target, expected in lengths[source].items():
            assert math.isclose(row[scan.idx(target)], expected, rel_tol=0, abs_tol=1e-9)
        target = list(lengths[source])[-1]
        path = scan.shortest_path(source, target)
        assert path[0] == source and path[-1] == target
        assert scan.path_length(path) == pytest.approx(lengths[source][target], abs=1e-9)
