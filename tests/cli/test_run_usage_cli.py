"""A model run's closing lines say what it cost and took; `mapgpt score RUN` repeats them (and `--format json`)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from mapgpt_cli.report.usage_lines import duration_text
from mapgpt_cli.testing import ScriptedChatServer
from tests.reliability._support import FAST_BACKOFF, HashedModel, cli_env, run_cli

MODEL_ARGS = ["--llm", "gpt-4o", "--observations", "text", "--objects", "annotations", "--limit", "3"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    work = tmp_path_factory.mktemp("usage")
    env = cli_env(**FAST_BACKOFF)
    with ScriptedChatServer(HashedModel()) as server:
        base = ["run", *MODEL_ARGS, "--base-url", server.base_url, "--cache-dir", str(work / "cache"), "--quiet"]
        first = run_cli([*base, "--out", str(work / "first")], env, work)
        calls = server.request_count
        # The same episodes into another folder: every reply comes from the response cache.
        replayed = run_cli([*base, "--out", str(work / "replayed")], env, work)
        assert server.request_count == calls
    heuristic = run_cli(["run", "--llm", "heuristic", "--limit", "3", "--out", str(work / "h"), "--quiet"], env, work)
    return {"work": work, "first": first, "replayed": replayed, "heuristic": heuristic, "calls": calls, "env": env}


def _summary_run(run_dir: Path) -> dict[str, Any]:
    return json.loads((run_dir / "summary.json").read_text())["run"]


def _usage_lines(stdout: str) -> list[str]:
    return [line for line in stdout.splitlines() if line.startswith("cost $") or " requests, " in line]


def test_the_closing_lines_show_cost_tokens_requests_and_wall_time(runs: dict[str, Any]) -> None:
    first = runs["first"]
    assert first.returncode == 0, first.stderr
    run = _summary_run(runs["work"] / "first")
    assert run["llm"]["http_calls"] == runs["calls"] > 0 and run["cost_usd"] > 0
    cost, effort = _usage_lines(first.stdout)
    assert cost == (
        f"cost ${run['cost_usd']:.2f}  tokens {run['prompt_tokens']:,} prompt (0 cached) / "
        f"{run['completion_tokens']:,} completion"
    )
    assert effort == (
        f"{runs['calls']} requests, 0 cache hits, 0 retries, 0 parse fallbacks, "
        f"wall time {duration_text(run['wall_time_s'])}"
    )


def test_a_run_served_from_the_cache_says_so(runs: dict[str, Any]) -> None:
    replayed = runs["replayed"]
    assert replayed.returncode == 0, replayed.stderr
    steps = _summary_run(runs["work"] / "replayed")["llm"]["cache_hits"]
    assert steps == runs["calls"]
    (_, effort) = _usage_lines(replayed.stdout)
    assert effort.startswith(f"0 requests, {steps} cache hits, 0 retries, 0 parse fallbacks, wall time ")


def test_score_shows_the_same_lines_and_json_carries_them(runs: dict[str, Any]) -> None:
    work = runs["work"]
    score = run_cli(["score", str(work / "first")], runs["env"], work)
    assert score.returncode == 0, score.stderr
    assert _usage_lines(score.stdout) == _usage_lines(runs["first"].stdout)
    as_json = run_cli(["score", str(work / "first"), "--format", "json"], runs["env"], work)
    usage = json.loads(as_json.stdout)["usage"]
    run = _summary_run(work / "first")
    assert usage == {
        "cost_usd": run["cost_usd"],
        "prompt_tokens": run["prompt_tokens"],
        "cached_prompt_tokens": run["cached_prompt_tokens"],
        "completion_tokens": run["completion_tokens"],
        "requests": run["llm"]["http_calls"],
        "cache_hits": 0,
        "retries": 0,
        "parse_fallbacks": 0,
        "wall_time_s": run["wall_time_s"],
    }
    # Side by side, each run's lines are named.
    both = run_cli(["score", str(work / "first"), str(work / "replayed")], runs["env"], work)
    named = [line.split(": ", 1)[0] for line in both.stdout.splitlines() if ": cost $" in line or " requests, " in line]
    assert named == ["first", "first", "replayed", "replayed"]


def test_reasoning_tokens_are_shown_where_the_summary_has_them(runs: dict[str, Any], tmp_path: Path) -> None:
    copy = tmp_path / "run"
    copy.mkdir()
    for name in ("manifest.json", "episodes.jsonl"):
        (copy / name).write_bytes((runs["work"] / "first" / name).read_bytes())
    summary = json.loads((runs["work"] / "first" / "summary.json").read_text())
    summary["run"]["llm"]["reasoning_tokens"] = 1234
    (copy / "summary.json").write_text(json.dumps(summary))
    score = run_cli(["score", str(copy)], runs["env"], tmp_path)
    assert (
        f"{summary['run']['completion_tokens']:,} completion (of which 1,234 reasoning, billed as output)"
        in score.stdout
    )
    as_json = run_cli(["score", str(copy), "--format", "json"], runs["env"], tmp_path)
    assert json.loads(as_json.stdout)["usage"]["reasoning_tokens"] == 1234


def test_a_run_without_a_model_has_no_cost_lines(runs: dict[str, Any]) -> None:
    heuristic = runs["heuristic"]
    assert heuristic.returncode == 0, heuristic.stderr
    assert _usage_lines(heuristic.stdout) == []
    score = run_cli(["score", str(runs["work"] / "h"), "--format", "json"], runs["env"], runs["work"])
    assert "usage" not in json.loads(score.stdout)


def test_durations_read_as_seconds_minutes_or_hours() -> None:
    assert [duration_text(s) for s in (0.44, 59.94, 61, 3599, 3600, 7620.4)] == [
        "0.4 s",
        "59.9 s",
        "1 min 01 s",
        "59 min 59 s",
        "1 h 00 min",
        "2 h 07 min",
    ]
