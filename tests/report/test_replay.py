"""The replay record and its terminal view, on run directories written by the real runner."""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import pytest
from rich.console import Console

from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.data.paths import DEMO_DATA_DIR
from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.report.replay import build_replay, distance_to_goal_m, goal_viewpoints, load_replay
from mapgpt_cli.report.replay_render import render_replay
from mapgpt_cli.runs.lookup import episode_line, find_run_with_episode, run_data_dir
from mapgpt_cli.runs.store import load_run
from mapgpt_cli.sim.scan import load_scan
from tests.report._support import write_run

STAIRS_EPISODE = "2390_0"  # R2R val_unseen: up a staircase, 8 decisions for the greedy backend
ORACLE_IDS = ["4332_0", "4332_1", "4332_2"]
REVERIE_EPISODE = "3503_240_0"  # three goal viewpoints; the first listed is not the nearest at the start


@pytest.fixture(scope="module")
def runs(tmp_path_factory, data_dir):
    root = tmp_path_factory.mktemp("runs")

    def run(name: str, dataset: str, ids: list[str], agent: str, **extra) -> Path:
        return write_run(root / name, data_dir, dataset=dataset, split="val_unseen", ids=ids, agent=agent, **extra)

    return {
        "mapgpt": run("mapgpt", "r2r", [STAIRS_EPISODE], "mapgpt", garbled_step=1),
        "clean": run("clean", "r2r", [STAIRS_EPISODE], "mapgpt"),
        "nomap": run("nomap", "r2r", [STAIRS_EPISODE], "mapgpt", map_mode="none"),
        "oracle": run("oracle", "r2r", ORACLE_IDS, "oracle"),
        "reverie": run("reverie", "reverie", [REVERIE_EPISODE], "random"),
        "reverie_mapgpt": run("reverie_mapgpt", "reverie", [REVERIE_EPISODE], "mapgpt"),
    }


def _replay(run_dir: Path, instr_id: str):
    inputs = load_replay(instr_id, run_dir)
    return inputs, build_replay(inputs.scan, inputs.episode, inputs.line)


def _text(renderable, width: int = 220) -> str:
    console = Console(file=io.StringIO(), width=width, record=True, color_system=None)
    console.print(renderable)
    return console.export_text()


def _flat(text: str) -> str:
    return " ".join(text.replace("│", " ").split())


def test_distances_after_each_step_are_scan_shortest_paths(runs):
    inputs, replay = _replay(runs["mapgpt"], STAIRS_EPISODE)
    scan, goal = inputs.scan, inputs.episode.goal_viewpoint
    walked = [vp for vp, _, _ in inputs.line["trajectory"]]
    assert len(replay.steps) == len(inputs.line["steps"]) >= 4
    assert replay.start_distance_m == pytest.approx(scan.distance(walked[0], goal))
    for k, step in enumerate(replay.steps):
        assert step.step == k
        assert step.distance_before_m == pytest.approx(scan.distance(step.viewpoint, goal))
        assert step.distance_after_m == pytest.approx(scan.distance(step.end_viewpoint, goal))
        if k + 1 < len(replay.steps):
            assert replay.steps[k + 1].viewpoint == step.end_viewpoint  # steps chain up
    assert replay.steps[-1].end_viewpoint == walked[-1]
    assert replay.steps[-1].distance_after_m == pytest.approx(inputs.line["metrics"]["nav_error"])


def test_reverie_distance_is_to_the_nearest_goal_viewpoint(runs):
    inputs, replay = _replay(runs["reverie"], REVERIE_EPISODE)
    scan, goals = inputs.scan, inputs.episode.goal_viewpoints
    assert len(goals) > 1 and replay.goal_viewpoints == goals
    for step in replay.steps:
        assert step.distance_after_m == pytest.approx(min(scan.distance(step.end_viewpoint, g) for g in goals))
    assert replay.start_distance_m < scan.distance(replay.start_viewpoint, goals[0])
    assert replay.steps[-1].distance_after_m == pytest.approx(inputs.line["metrics"]["nav_error"])


def test_goal_of_an_r2r_episode_is_its_last_viewpoint_and_test_splits_have_none(data_dir):
    val = load_episodes(data_dir, "r2r", "val_unseen")[0]
    assert goal_viewpoints(val) == (val.gt_path[-1],)
    test = load_episodes(data_dir, "r2r", "test")[0]
    assert goal_viewpoints(test) == ()
    assert distance_to_goal_m(load_scan(data_dir, test.scan), (), test.start_viewpoint) is None


def test_place_ids_come_from_the_prompt_with_or_without_a_trajectory_section(runs):
    _, with_map = _replay(runs["mapgpt"], STAIRS_EPISODE)
    for step in with_map.steps:
        assert step.place_id == int(step.sections["trajectory"].split()[-1])
    assert with_map.steps[0].place_id == 0
    # Without a trajectory section the id is read off the previous action; the same walk with a
    # map must give the same ids.
    _, clean = _replay(runs["clean"], STAIRS_EPISODE)
    _, no_map = _replay(runs["nomap"], STAIRS_EPISODE)
    assert "trajectory" not in no_map.steps[1].sections
    assert [s.viewpoint for s in no_map.steps] == [s.viewpoint for s in clean.steps]
    assert [s.place_id for s in no_map.steps] == [s.place_id for s in clean.steps]
    assert len(set(s.place_id for s in clean.steps)) > 3


def test_terminal_view_shows_instruction_every_step_and_model_fields(runs):
    inputs, replay = _replay(runs["mapgpt"], STAIRS_EPISODE)
    flat = _flat(_text(render_replay(replay)))
    assert _flat(inputs.episode.instruction) in flat
    for step, record in zip(replay.steps, inputs.line["steps"], strict=False):
        assert f"step {step.step} {step.distance_after_m:.2f} m to goal" in flat
        assert f"{step.viewpoint} (Place {step.place_id})" in flat
        assert f"> {record['action_label']}. " in flat  # the chosen option is marked
        assert f"tokens {record['prompt_tokens']} + {record['completion_tokens']}" in flat
        assert f"latency {record['latency_s']:.2f} s" in flat
        if record["thought"]:
            assert _flat(record["thought"]) in flat
    assert "parse fallback:no-action" in flat  # the garbled reply at step 1
    assert "cache hit" in flat and "cache miss" in flat
    assert "Place 0 is connected with Places" in flat  # the map section
    assert "head for the goal, step 0." in flat  # the plan
    assert "History" not in flat  # only with full
    assert f"navigation error {inputs.line['metrics']['nav_error']:.2f} m" in flat
    assert "Previous Planning" in _flat(_text(render_replay(replay, full=True)))


def test_reverie_view_names_the_goals_and_surroundings(runs):
    _, replay = _replay(runs["reverie_mapgpt"], REVERIE_EPISODE)
    flat = _flat(_text(render_replay(replay)))
    assert f"{len(replay.goal_viewpoints)} viewpoints see the target" in flat
    assert "Surroundings" in flat and "to nearest goal" in flat
    assert replay.target == f"object {replay.instr_id.split('_')[1]}"  # without the data folder: the id only


def test_reverie_view_names_the_target_object(runs):
    inputs = load_replay(REVERIE_EPISODE, runs["reverie_mapgpt"])
    replay = build_replay(inputs.scan, inputs.episode, inputs.line, data_dir=inputs.data_dir)
    episode = inputs.episode
    bbox = json.loads((inputs.data_dir / "REVERIE" / "bbox" / f"{episode.scan}.json").read_text())
    raw = bbox[episode.goal_viewpoints[0]][episode.target_obj_id]["name"]
    expected = f"{raw.replace('#', ' ')} (object {episode.target_obj_id})"
    assert replay.target == expected
    assert f"target {expected}" in _flat(_text(render_replay(replay)))


def test_step_panel_distance_is_labelled_as_after_the_move(runs):
    _, replay = _replay(runs["reverie_mapgpt"], REVERIE_EPISODE)
    text = _text(render_replay(replay))
    first = replay.steps[0]
    assert f"step 0  {first.distance_after_m:.2f} m to nearest goal after the move" in text
    assert f"to nearest goal after {first.distance_after_m:.2f} m" in _flat(text)


def test_calibration_agents_get_a_step_table(runs):
    inputs, replay = _replay(runs["oracle"], "4332_1")
    assert not any(step.has_model_output for step in replay.steps)
    assert all(step.place_id is None for step in replay.steps)
    flat = _flat(_text(render_replay(replay)))
    assert "Steps" in flat and "Thought" not in flat
    for step in replay.steps:
        assert f"{step.step} {step.viewpoint} {step.action}" in flat
        assert f"{step.distance_after_m:.2f} m" in flat
    assert replay.steps[-1].distance_after_m == 0.0
    assert "SPL 1.000" in flat


def test_an_episode_without_ground_truth_renders_without_distances(tmp_path, data_dir):
    test_id = load_episodes(data_dir, "r2r", "test")[0].instr_id
    run = write_run(tmp_path / "test", data_dir, dataset="r2r", split="test", ids=[test_id], agent="random")
    _, replay = _replay(run, test_id)
    assert replay.metrics is None and replay.start_distance_m is None
    assert all(step.distance_after_m is None for step in replay.steps)
    flat = _flat(_text(render_replay(replay)))
    assert "not scored" in flat and "to goal" not in flat


def test_unknown_episode_says_how_many_the_run_has(runs):
    with pytest.raises(DataError, match=r"episode 1_0 is not in run .*oracle, which has 3 episodes"):
        episode_line(load_run(runs["oracle"]), "1_0")


def test_default_run_is_the_newest_one_holding_the_episode(runs, tmp_path):
    root = tmp_path / "runs"
    root.mkdir()
    for name, source in (("old", "oracle"), ("new", "oracle"), ("other", "reverie")):
        (root / name).mkdir()
        for file in ("manifest.json", "episodes.jsonl"):
            (root / name / file).write_bytes((runs[source] / file).read_bytes())
    (root / "not-a-run").mkdir()
    for age, name in ((300, "old"), (200, "new"), (100, "other")):
        stamp = 1_700_000_000 - age
        for p in (root / name / "manifest.json", root / name / "episodes.jsonl", root / name):
            os.utime(p, (stamp, stamp))
    assert find_run_with_episode("4332_1", root) == root / "new"
    assert find_run_with_episode(REVERIE_EPISODE, root) == root / "other"
    with pytest.raises(ConfigError, match="none of the 3 run directories"):
        find_run_with_episode("1_0", root)
    with pytest.raises(ConfigError, match="pass --run"):
        find_run_with_episode("1_0", tmp_path / "missing")


def test_data_folder_comes_from_the_flag_the_demo_or_the_manifest(runs, tmp_path, data_dir):
    manifest = json.loads((runs["oracle"] / "manifest.json").read_text())
    assert run_data_dir(manifest, runs["oracle"], None) == Path(manifest["data_dir"])
    moved = dict(manifest, data_dir=str(tmp_path / "gone"))
    with pytest.raises(DataError, match=r"does not exist here; pass --data-dir"):
        run_data_dir(moved, runs["oracle"], None)
    assert run_data_dir(moved, runs["oracle"], data_dir) == data_dir
    demo = dict(manifest, split="demo", data_dir=str(tmp_path / "gone"))
    assert run_data_dir(demo, runs["oracle"], None) == DEMO_DATA_DIR


def test_demo_run_replays_with_the_packaged_house(tmp_path):
    run = write_run(tmp_path / "demo", DEMO_DATA_DIR, dataset="r2r", split="demo", ids=["9003_0"], agent="oracle")
    inputs, replay = _replay(run, "9003_0")
    assert inputs.data_dir == DEMO_DATA_DIR and replay.scan == "demo_house"
    assert replay.steps[-1].distance_after_m == 0.0


def test_a_viewpoint_unknown_to_the_scan_is_a_data_error(runs):
    inputs = load_replay("4332_1", runs["oracle"])
    line = json.loads(json.dumps(inputs.line))
    line["trajectory"][1][0] = "0" * 32
    with pytest.raises(DataError, match="is not an included viewpoint"):
        build_replay(inputs.scan, inputs.episode, line)


def test_an_api_error_step_is_shown_in_red_with_its_message(runs):
    inputs = load_replay(STAIRS_EPISODE, runs["mapgpt"])
    line = json.loads(json.dumps(inputs.line))
    here = line["steps"][2]["viewpoint"]
    line["steps"] = line["steps"][:2] + [
        {"step": 2, "viewpoint": here, "action": "error", "error": "HTTP 500 after 5 retries"}
    ]
    line["trajectory"] = line["trajectory"][:3]
    line["status"], line["error"] = "api_error", "HTTP 500 after 5 retries"
    replay = build_replay(inputs.scan, inputs.episode, line)
    assert replay.steps[-1].end_viewpoint == here and replay.steps[-1].has_model_output
    flat = _flat(_text(render_replay(replay)))
    assert "status api_error" in flat and "Error HTTP 500 after 5 retries" in flat
