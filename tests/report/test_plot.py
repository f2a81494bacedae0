"""The top-down episode PNG: what is drawn, which floors, and a valid file."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from PIL import Image

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.report.plot import (
    FLOOR_MARGIN_M,
    build_episode_figure,
    draw_episode_png,
    explored_graph,
    require_matplotlib,
    step_labels,
)
from mapgpt_cli.report.replay import load_replay
from mapgpt_cli.sim.scan import Scan
from mapgpt_cli.sim.simulator import panorama_candidates
from tests.report._support import write_run

STAIRS_EPISODE = "2390_0"  # goes up a staircase: two floors
FLAT_EPISODE = "4332_1"  # one floor
REVERIE_EPISODE = "4634_215_0"  # three goal viewpoints


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, data_dir):
    root = tmp_path_factory.mktemp("plot_runs")
    r2r = write_run(
        root / "r2r", data_dir, dataset="r2r", split="val_unseen", ids=[STAIRS_EPISODE], agent="mapgpt", garbled_step=1
    )
    flat = write_run(root / "flat", data_dir, dataset="r2r", split="val_unseen", ids=[FLAT_EPISODE], agent="random")
    reverie = write_run(
        root / "reverie", data_dir, dataset="reverie", split="val_unseen", ids=[REVERIE_EPISODE], agent="mapgpt"
    )
    return {
        "stairs": load_replay(STAIRS_EPISODE, r2r),
        "flat": load_replay(FLAT_EPISODE, flat),
        "reverie": load_replay(REVERIE_EPISODE, reverie),
    }


def _walk(inp) -> list[str]:
    return [vp for vp, _, _ in inp.line["trajectory"]]


def _labels(fig) -> list[str]:
    return [t.get_text() for t in fig.axes[0].get_legend().get_texts()]


def _points(fig, label: str) -> np.ndarray:
    for coll in fig.axes[0].collections:
        if coll.get_label() == label:
            return np.asarray(coll.get_offsets())
    raise AssertionError(f"nothing labelled {label!r}")


def _xy(scan: Scan, viewpoints) -> set[tuple[float, float]]:
    return {tuple(np.round(scan.position(vp)[:2], 6)) for vp in viewpoints}


def _as_set(points: np.ndarray) -> set[tuple[float, float]]:
    return {tuple(np.round(p, 6)) for p in points}


def test_explored_graph_is_the_walk_and_its_candidates(inputs):
    inp = inputs["stairs"]
    walk = _walk(inp)
    graph = explored_graph(inp.scan, walk)
    assert graph.stood == tuple(dict.fromkeys(walk))
    seen = {c.viewpoint for vp in graph.stood for c in panorama_candidates(inp.scan, vp)}
    assert set(graph.candidates) == seen - set(walk)
    assert graph.edges and all(inp.scan.is_edge(a, b) and a in graph.stood for a, b in graph.edges)
    assert len({frozenset(e) for e in graph.edges}) == len(graph.edges)


@pytest.mark.slow
def test_step_numbers_sit_where_each_step_was_decided(inputs):
    inp = inputs["stairs"]
    labels = step_labels(inp.line)
    assert sorted(n for numbers in labels.values() for n in numbers) == list(range(len(inp.line["steps"])))
    fig = build_episode_figure(inp.scan, inp.episode, inp.line)
    texts = {t.get_text() for t in fig.axes[0].texts}
    assert {",".join(map(str, numbers)) for numbers in labels.values()} <= texts
    assert any("," in t for t in texts)  # this walk backtracks: one place carries two step numbers


def test_figure_shows_path_ground_truth_start_goal_and_title(inputs):
    inp = inputs["stairs"]
    fig = build_episode_figure(inp.scan, inp.episode, inp.line)
    labels = _labels(fig)
    for expected in (
        "agent path (numbers: steps)",
        "ground-truth path",
        "start",
        "goal",
        "final position",
        "stood on",
        "seen as candidate",
    ):
        assert expected in labels
    title = fig.axes[0].get_title()
    metrics = inp.line["metrics"]
    assert (
        STAIRS_EPISODE in title and f"SR {metrics['success']}" in title and f"NE {metrics['nav_error']:.2f} m" in title
    )
    assert _as_set(_points(fig, "start")) == _xy(inp.scan, [_walk(inp)[0]])
    assert _as_set(_points(fig, "goal")) == _xy(inp.scan, [inp.episode.goal_viewpoint])
    assert _as_set(_points(fig, "stood on")) == _xy(inp.scan, set(_walk(inp)))
    gt_line = next(line for line in fig.axes[0].lines if line.get_label() == "ground-truth path")
    assert len(gt_line.get_xdata()) == len(inp.episode.gt_path)
    xlim, ylim = fig.axes[0].get_xlim(), fig.axes[0].get_ylim()
    for x, y in _xy(inp.scan, [*_walk(inp), *inp.episode.gt_path]):
        assert xlim[0] < x < xlim[1] and ylim[0] < y < ylim[1]


def test_reverie_marks_every_goal_viewpoint(inputs):
    inp = inputs["reverie"]
    fig = build_episode_figure(inp.scan, inp.episode, inp.line)
    goals = _points(fig, "goal viewpoints (target visible)")
    assert len(inp.episode.goal_viewpoints) == 3
    assert _as_set(goals) == _xy(inp.scan, inp.episode.goal_viewpoints)


def test_only_the_floors_involved_are_drawn_and_heights_get_a_colour_bar(inputs):
    stairs, flat = inputs["stairs"], inputs["flat"]
    z = [stairs.scan.position(vp)[2] for vp in _walk(stairs)]
    assert max(z) - min(z) > 2.5
    assert len(build_episode_figure(stairs.scan, stairs.episode, stairs.line).axes) == 2  # plot + colour bar
    fig = build_episode_figure(flat.scan, flat.episode, flat.line)
    assert len(fig.axes) == 1
    walk_z = [flat.scan.position(vp)[2] for vp in (*_walk(flat), *flat.episode.gt_path)]
    drawn = _as_set(_points(fig, "other viewpoints"))
    allowed = {
        tuple(np.round(p[:2], 6))
        for p in flat.scan.positions
        if min(walk_z) - FLOOR_MARGIN_M - 0.5 <= p[2] <= max(walk_z) + FLOOR_MARGIN_M + 0.5
    }
    assert drawn <= allowed
    assert len(drawn) < len(flat.scan.viewpoints)  # this scan has a second floor, left out


def test_png_is_written_and_valid(inputs, tmp_path):
    inp = inputs["reverie"]
    out = tmp_path / "episode.png"
    draw_episode_png(inp.scan, inp.episode, inp.line, out)
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 20_000
    with Image.open(out) as image:
        image.verify()
    with Image.open(out) as image:
        assert image.width > 500 and image.height > 400
        # Far from blank: many distinct colours (paths, markers, colour map).
        assert len(image.convert("RGB").getcolors(maxcolors=1 << 20)) > 100


def test_png_into_a_missing_folder_is_a_config_error(inputs, tmp_path):
    inp = inputs["flat"]
    with pytest.raises(ConfigError, match="does not exist"):
        draw_episode_png(inp.scan, inp.episode, inp.line, tmp_path / "missing" / "x.png")


# A heuristic walk of 4634_215_0 that comes back three times to one place, next to another.
REVISITING_WALK = [
    "11bdfcf0a0984901a1d6f60fdd8ee4a6", "0cf178fb23754cc0ac3b93398b112ddc", "e1f88263b98d46909c3e00e9250b6a4b",
    "b8c7c025564d4c8391833236f4f782c0", "ead481533f834704bd489d3d44b6a03a", "997b813443c64de5b38312642e937223",
    "c74a7da1a0e04e7b8b14e1cdab613653", "997b813443c64de5b38312642e937223", "b8c7c025564d4c8391833236f4f782c0",
    "e6ba61dd42c64410877149cc11766a8b", "4c78adff490c4973aa3e09bfe14217aa", "b8c7c025564d4c8391833236f4f782c0",
    "e1f88263b98d46909c3e00e9250b6a4b",
]  # fmt: skip


def _step_texts(fig) -> list:
    return [t for t in fig.axes[0].texts if t.get_text()[:1].isdigit()]


def test_step_labels_of_revisited_places_overlap_no_other_label(inputs):
    inp = inputs["reverie"]
    line = {
        "instr_id": inp.episode.instr_id,
        "agent": "heuristic",
        "trajectory": [[vp, 0.0, 0.0] for vp in REVISITING_WALK],
        "steps": [{"step": k, "viewpoint": vp} for k, vp in enumerate(REVISITING_WALK)],
    }
    fig = build_episode_figure(inp.scan, inp.episode, line)
    texts = _step_texts(fig)
    # One label per place, listing every step decided there.
    assert sorted(t.get_text() for t in texts) == sorted(",".join(map(str, n)) for n in step_labels(line).values())
    assert "3,8,11" in {t.get_text() for t in texts}
    renderer = fig.canvas.get_renderer()
    boxes = [t.get_window_extent(renderer) for t in texts]
    for i, a in enumerate(boxes):
        for b in boxes[i + 1 :]:
            assert not a.overlaps(b), f"labels overlap: {a} / {b}"


def test_reverie_png_names_the_target_object(inputs):
    inp = inputs["reverie"]
    fig = build_episode_figure(inp.scan, inp.episode, inp.line, target="objects (object 215)")
    assert "target: objects (object 215)" in fig.axes[0].get_title()
    assert "goal viewpoints (objects visible)" in _labels(fig)


def test_without_matplotlib_the_error_names_the_plot_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    # matplotlib is optional (`pip install 'mapgpt-cli[plot]'`); a None entry makes its import fail.
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(ConfigError) as refused:
        require_matplotlib()
    message = str(refused.value)
    assert message.endswith("pip install 'mapgpt-cli[plot]'")
    assert len(message.splitlines()) == 1
