"""The output names what ran (a heuristic run is not 'agent mapgpt'), counts in whole numbers and singulars,
and a bare command group shows its help and exits 0."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mapgpt_cli.report.plot import build_episode_figure
from mapgpt_cli.report.replay import load_replay
from mapgpt_cli.runs.manifest import agent_label
from tests.reliability._support import cli_env, run_cli


@pytest.fixture(scope="module")
def heuristic_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    work = tmp_path_factory.mktemp("what_ran")
    made = run_cli(["run", "--llm", "heuristic", "--limit", "1", "--name", "h", "--quiet"], cli_env(), work)
    assert made.returncode == 0, made.stderr
    return work / "runs" / "h"


def test_a_heuristic_run_is_labelled_heuristic_in_replay_png_and_report(heuristic_run: Path, tmp_path: Path) -> None:
    line = json.loads((heuristic_run / "episodes.jsonl").read_text().splitlines()[0])
    assert line["agent"] == "mapgpt"  # the line keeps what it always said; the label comes from the manifest
    replay = run_cli(["replay", line["instr_id"], "--run", str(heuristic_run)], cli_env(), tmp_path)
    assert replay.returncode == 0, replay.stderr
    header = next(text for text in replay.stdout.splitlines() if "status" in text)
    assert "heuristic (no model)" in header and "mapgpt" not in header
    inputs = load_replay(line["instr_id"], run_dir=heuristic_run)
    figure = build_episode_figure(inputs.scan, inputs.episode, inputs.line, agent=agent_label(inputs.manifest))
    assert f"({inputs.episode.scan}, heuristic (no model))" in figure.axes[0].get_title()
    report = run_cli(["report", str(heuristic_run), "--out", "one.html"], cli_env(), tmp_path)
    assert report.returncode == 0, report.stderr
    assert report.stdout.endswith(" MB, 1 episode, 1 run)\n"), report.stdout
    assert "agents: heuristic (no model)" in (tmp_path / "one.html").read_text()


def test_model_runs_and_baselines_are_named_by_what_they_ran() -> None:
    assert agent_label({"config": {"llm": "gpt-4o"}, "model": "gpt-4o-2024-08-06"}) == "mapgpt on gpt-4o-2024-08-06"
    assert agent_label({"config": {"llm": "random", "seed": 3}}) == "random (seed 3)"
    assert agent_label({"config": {"llm": "oracle"}}) == "oracle"


def test_the_dry_run_json_counts_calls_and_tokens_in_whole_numbers(data_dir: Path, tmp_path: Path) -> None:
    args = ["run", "--split", "val_unseen", "--llm", "gpt-4o", "--limit", "3", "--dry-run", "--format", "json"]
    result = run_cli([*args, "--data-dir", str(data_dir)], cli_env(), tmp_path, timeout_s=300)
    assert result.returncode == 0, result.stderr
    estimate = json.loads(result.stdout)
    for key in ("calls", "input_tokens", "cached_input_tokens", "output_tokens"):
        assert all(type(v) is int for v in estimate[key].values()), (key, estimate[key])


@pytest.mark.parametrize("group", [[], ["views"], ["data"], ["graph"], ["cache"]])
def test_a_bare_command_group_shows_its_help_and_exits_0(group: list[str], tmp_path: Path) -> None:
    result = run_cli(group, cli_env(), tmp_path)
    assert result.returncode == 0, result.stderr
    assert "Usage: " in result.stdout and "Commands" in result.stdout and result.stderr == ""
