"""Which views an agent is shown: per viewpoint, the views of its panoramic candidates."""

from __future__ import annotations

import numpy as np

from mapgpt_cli.data.paths import DEMO_DATA_DIR
from mapgpt_cli.sim.scan import Scan, load_scan
from mapgpt_cli.sim.simulator import panorama_candidates
from mapgpt_cli.views.select import needed_views, scans_of_split


def test_needed_views_are_the_candidate_views_of_every_viewpoint(data_dir):
    scan = load_scan(data_dir, "zsNo4HB9uLZ")
    views = needed_views(scan)
    assert list(views) == scan.viewpoints
    for vp, indices in views.items():
        assert indices == sorted({c.view_index for c in panorama_candidates(scan, vp)})
        assert len(set(indices)) == len(indices) and all(0 <= ix < 36 for ix in indices)
    # Several neighbours can share one view: fewer views than candidates overall.
    assert sum(map(len, views.values())) <= sum(len(panorama_candidates(scan, vp)) for vp in scan.viewpoints)


def test_a_viewpoint_without_neighbours_needs_no_view():
    positions = np.array([[0.0, 0.0, 1.5], [0.0, 2.0, 1.5], [9.0, 9.0, 1.5]])
    scan = Scan("tiny", ["a", "b", "c"], positions, positions.astype(np.float32), [[1], [0], []])
    views = needed_views(scan)
    assert views["c"] == []
    # b lies straight ahead of a (heading 0, the horizon row): view 12; a lies behind b: view 18.
    assert views["a"] == [12] and views["b"] == [18]


def test_scans_of_split(data_dir):
    assert scans_of_split(DEMO_DATA_DIR, "r2r", "demo") == ["demo_house"]
    scans = scans_of_split(data_dir, "r2r", "val_unseen")
    assert len(scans) == 11 and scans == sorted(scans)
