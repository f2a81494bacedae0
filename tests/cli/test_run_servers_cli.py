"""`mapgpt run` against servers that refuse what real ones refuse: reasoning models, text-only servers."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.runs.store import load_run
from mapgpt_cli.testing import ScriptedChatServer, ServerProfile
from tests.cli.test_run_llm_cli import hashed_choice_responder
from tests.reliability._support import stderr_lines

REPO = Path(__file__).resolve().parents[2]
DEMO_IMAGES = REPO / "examples" / "scripted-gpt" / "images"
runner = CliRunner()


def _env(data_dir: Path) -> dict[str, str]:
    return {"MAPGPT_DATA": str(data_dir), "OPENAI_BASE_URL": "", "OPENAI_API_KEY": "", "MAPGPT_BACKOFF_BASE_S": "0"}


def _run(*args: str, env: dict[str, str]) -> Any:
    return runner.invoke(app, ["run", *args, "--quiet"], env=env, catch_exceptions=False)


def _run_process(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """The command as a user runs it: its exit code and what it prints to stderr."""
    command = [sys.executable, "-m", "mapgpt_cli", "run", *args, "--quiet"]
    return subprocess.run(command, capture_output=True, text=True, env={**os.environ, **env}, timeout=300)


def test_a_reasoning_model_run_adapts_once_per_parameter_and_bills_reasoning(data_dir: Path, tmp_path: Path) -> None:
    with ScriptedChatServer(hashed_choice_responder, profile=ServerProfile(reasoning_model=True)) as srv:
        result = _run(
            "--split", "val_unseen", "--limit", "20", "--objects", "annotations", "--output", "json",
            "--llm", "openai:gpt-5.1-2025-11-13", "--base-url", srv.base_url, "--reasoning-effort", "low",
            "--max-connections", "8", "--cache", "off", "--out", str(tmp_path / "run"),
            env=_env(data_dir),
        )  # fmt: skip
        statuses = [r.status for r in srv.requests]
        answered = [r for r in srv.requests if r.status == 200]
    assert result.exit_code == 0, result.output
    assert statuses.count(400) == 2  # max_tokens once, temperature 0 once
    assert all(r.body is not None and r.body["reasoning_effort"] == "low" for r in answered)
    run = load_run(tmp_path / "run")
    assert len(run.episodes) == 20 and {line["status"] for line in run.episodes} <= {"ok", "parse_fallback"}
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())["run"]
    reasoning = sum(line["tokens"].get("reasoning", 0) for line in run.episodes)
    assert reasoning > 0 and summary["reasoning_tokens"] == reasoning
    # gpt-5.1's list price: $1.25 / $10 per 1M; reasoning tokens are inside completion_tokens.
    expected = (summary["prompt_tokens"] * 1.25 + summary["completion_tokens"] * 10.0) / 1e6
    assert abs(summary["cost_usd"] - expected) < 1e-9
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["request"]["token_limit_field"] == "max_completion_tokens"
    assert manifest["request"]["temperature"] == "omitted"
    assert manifest["config"]["reasoning_effort"] == "low"
    assert "not greedy" in result.output and "reasoning, billed as output" in result.output
    # A dry run says it cannot guess reasoning tokens, unless --like a run that reported them.
    dry = ["--split", "val_unseen", "--limit", "20", "--objects", "annotations", "--llm", "gpt-5.1", "--dry-run"]
    guessed = _run(*dry, "--format", "json", env=_env(data_dir))
    assert guessed.exit_code == 0, guessed.output
    assert any("reasoning tokens are not estimated" in n for n in json.loads(guessed.output)["notes"])
    liked = _run(*dry, "--format", "json", "--like", str(tmp_path / "run"), env=_env(data_dir))
    assert liked.exit_code == 0, liked.output
    assert any("output tokens include reasoning tokens" in n for n in json.loads(liked.output)["notes"])


def test_a_refusal_with_no_rung_left_stops_the_run_after_one_request(data_dir: Path, tmp_path: Path) -> None:
    profile = ServerProfile(refused_parameters=("reasoning_effort",))
    with ScriptedChatServer(hashed_choice_responder, profile=profile) as srv:
        result = _run_process(
            "--split", "val_unseen", "--limit", "6", "--objects", "annotations", "--llm", "openai:gpt-4.1-mini",
            "--base-url", srv.base_url, "--reasoning-effort", "minimal", "--cache", "off",
            "--out", str(tmp_path / "run"),
            env=_env(data_dir),
        )  # fmt: skip
        assert srv.request_count == 1
    assert result.returncode == 1 and "Traceback" not in result.stderr
    lines = stderr_lines(result)
    assert len(lines) == 1 and "drop --reasoning-effort" in lines[0], result.stderr


def test_images_sent_to_a_text_only_server_stop_the_run_after_one_request(data_dir: Path, tmp_path: Path) -> None:
    with ScriptedChatServer(hashed_choice_responder, profile=ServerProfile(images_500=True)) as srv:
        result = _run_process(
            "--split", "demo", "--llm", "openai:gemma3-270m", "--base-url", srv.base_url,
            "--observations", "images", "--images", str(DEMO_IMAGES), "--episodes", "9001_0,9004_2,9010_1",
            "--cache", "off", "--out", str(tmp_path / "run"),
            env=_env(data_dir),
        )  # fmt: skip
        assert srv.request_count == 1
    assert result.returncode == 1 and "Traceback" not in result.stderr
    lines = stderr_lines(result)
    assert len(lines) == 1 and "--observations text" in lines[0], result.stderr
