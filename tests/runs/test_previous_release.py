"""Run directories written before `--agent` existed (tests/fixtures/previous_release) keep working.

Their manifests record `llm: heuristic`, `llm: stop`, `llm: random` + `seed`: they keep their
identity hash and default folder name, and still score, replay, report, export, compare, resume
and take --retry-failed, with the old spelling (`--llm random`) and the new one (`--agent random`).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.config import AgentConfig, RunConfig
from mapgpt_cli.runs.execute import default_run_dir
from mapgpt_cli.runs.manifest import agent_label, config_digest

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "previous_release"
runner = CliRunner()


@pytest.fixture
def runs(tmp_path: Path) -> Path:
    copy = tmp_path / "runs"
    shutil.copytree(FIXTURES, copy)
    return copy


def _manifest(run: Path) -> dict:
    return json.loads((run / "manifest.json").read_text(encoding="utf-8"))


def _ok(*args: str) -> str:
    result = runner.invoke(app, list(args), catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result.output


@pytest.mark.parametrize("name", ["heuristic", "stop", "random"])
def test_the_recorded_configuration_reads_back_with_the_same_identity(name: str) -> None:
    manifest = _manifest(FIXTURES / name)
    config = RunConfig.from_json(manifest, base=RunConfig())
    assert config.identity() == manifest["config"]
    assert config_digest(config.identity()) == manifest["config_digest"]


def test_default_folder_names_are_those_the_previous_release_gave() -> None:
    # Computed with the release before --agent (the hash is of the manifest's `config`).
    names = {
        "r2r-demo-heuristic-d6a71dcb": AgentConfig(),
        "r2r-demo-stop-8d195c93": AgentConfig(llm="stop"),
        "r2r-demo-oracle-84cad8b9": AgentConfig(llm="oracle"),
        "r2r-demo-random-seed3-d42fc2d6": AgentConfig(llm="random", seed=3),
        "r2r-demo-gpt-4o-0b820155": AgentConfig(llm="gpt-4o"),
        "r2r-demo-openai-qwen-79c30c66": AgentConfig(llm="openai:qwen", observations="text", map_mode="none"),
    }
    for name, agent in names.items():
        assert default_run_dir(RunConfig(agent=agent)).name == name
    # The new spelling names the same runs.
    assert default_run_dir(RunConfig(agent=AgentConfig(agent="stop"))).name == "r2r-demo-stop-8d195c93"
    spelled = AgentConfig(agent="random", seed=3, llm="gpt-4o")  # a model given to an agent without one is unused
    assert default_run_dir(RunConfig(agent=spelled)).name == "r2r-demo-random-seed3-d42fc2d6"
    assert (
        default_run_dir(RunConfig(agent=AgentConfig(agent="mapgpt", llm="gpt-4o"))).name == "r2r-demo-gpt-4o-0b820155"
    )


def test_labels_of_the_recorded_runs() -> None:
    assert agent_label(_manifest(FIXTURES / "heuristic")) == "heuristic (no model)"
    assert agent_label(_manifest(FIXTURES / "random")) == "random (seed 3)"
    assert agent_label(_manifest(FIXTURES / "stop")) == "stop"


def test_they_score_replay_report_export_and_compare(runs: Path, tmp_path: Path) -> None:
    scored = _ok("score", str(runs / "stop"), str(runs / "random"))
    assert "stop" in scored and "random" in scored
    assert "heuristic" in _ok("score", str(runs / "heuristic"), "--allow-partial")  # 2 of its 3 episodes
    assert "9001_0" in _ok("replay", "9001_0", "--run", str(runs / "random"))
    _ok("report", str(runs / "heuristic"), str(runs / "stop"), "--out", str(tmp_path / "page.html"))
    assert (tmp_path / "page.html").stat().st_size > 0
    _ok("export", str(runs / "stop"), "--out", str(tmp_path / "sub.json"))
    assert len(json.loads((tmp_path / "sub.json").read_text())) == 3
    assert "McNemar" in _ok("compare", str(runs / "stop"), str(runs / "random"))


def test_an_interrupted_heuristic_run_resumes_with_the_old_command(runs: Path, tmp_path: Path) -> None:
    out = _ok("run", "--llm", "heuristic", "--limit", "3", "--out", str(runs / "heuristic"), "--quiet")
    assert "resumed: 2 episodes were already finished" in out
    assert "note: --llm heuristic is an agent; use --agent heuristic (it needs no model)" in out
    lines = (runs / "heuristic" / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 3
    # The episode the resume ran is the one the previous release would have run.
    _ok("run", "--agent", "heuristic", "--limit", "3", "--out", str(tmp_path / "fresh"), "--quiet")
    fresh = (tmp_path / "fresh" / "episodes.jsonl").read_text().splitlines()
    assert _without_timing(json.loads(lines[2])) == _without_timing(json.loads(fresh[2]))


def _without_timing(line: dict) -> dict:
    line.pop("duration_s")
    for step in line["steps"]:
        step.pop("latency_s")
    return line


def test_the_new_spelling_resumes_them_and_other_options_are_refused(runs: Path) -> None:
    out = _ok("run", "--agent", "random", "--seed", "3", "--limit", "3", "--out", str(runs / "random"), "--quiet")
    assert "resumed: 3 episodes were already finished" in out
    refused = runner.invoke(
        app,
        [
            "run",
            "--agent",
            "random",
            "--seed",
            "3",
            "--agent-option",
            "moves=2",
            "--limit",
            "3",
            "--out",
            str(runs / "random"),
        ],
    )
    message = str(refused.exception)  # the launcher prints it as one line (tests/reliability checks that path)
    assert "different configuration" in message and 'agent_options (default) -> {"moves": 2}' in message


def test_retry_failed_reads_the_old_manifest(runs: Path) -> None:
    out = _ok("run", "--retry-failed", str(runs / "stop"), "--quiet")
    assert "nothing to re-run" in out
