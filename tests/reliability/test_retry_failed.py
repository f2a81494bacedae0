"""`mapgpt run --retry-failed RUN` re-runs only the episodes that failed and keeps every other line as it was.

A first run meets a server that rejects (HTTP 400) every request of two episodes and answers two
others without an action: the run goes on (an API error is not a crash), exits 0 and points at
--retry-failed. The server is then healthy; the retry runs only those four episodes, asking the
model again even where a failed reply is cached, and leaves the other lines byte-identical.
"""

from __future__ import annotations

import json
from typing import Any

import pytest

from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.data.paths import DEMO_DATA_DIR
from mapgpt_cli.testing import ScriptedChatServer
from tests.reliability._support import FAST_BACKOFF, HashedModel, cli_env, raw_lines, run_cli, user_text

LIMIT = 12


@pytest.fixture(scope="module")
def story(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    work = tmp_path_factory.mktemp("retry_failed")
    episodes = load_episodes(DEMO_DATA_DIR, "r2r", "demo")[:LIMIT]
    rejected, mumbled = [episodes[1], episodes[7]], [episodes[4], episodes[10]]
    model = HashedModel(
        fail_instructions={
            **{ep.instruction: "400" for ep in rejected},
            **{ep.instruction: "no-action" for ep in mumbled},
        }
    )
    env = cli_env(**FAST_BACKOFF)
    run_dir = work / "run"
    with ScriptedChatServer(model) as srv:
        first = run_cli(
            [
                "run",
                "--llm",
                "openai:any",
                "--base-url",
                srv.base_url,
                "--cache-dir",
                str(work / "cache"),
                "--limit",
                str(LIMIT),
                "--out",
                str(run_dir),
            ],
            env,
            work,
        )
        before = raw_lines(run_dir)
        first_summary = json.loads((run_dir / "summary.json").read_text())
        model.broken = False
        calls_before = srv.request_count
        retry = run_cli(
            ["run", "--retry-failed", str(run_dir), "--base-url", srv.base_url, "--cache-dir", str(work / "cache")],
            env,
            work,
        )
        retry_requests = srv.requests[calls_before:]
    return {
        "first": first,
        "retry": retry,
        "before": before,
        "after": raw_lines(run_dir),
        "run_dir": run_dir,
        "first_summary": first_summary,
        "rejected": rejected,
        "mumbled": mumbled,
        "retry_requests": retry_requests,
    }


def _by_id(lines: list[bytes]) -> dict[str, bytes]:
    return {json.loads(raw)["instr_id"]: raw for raw in lines}


def test_the_first_run_records_failures_and_goes_on(story):
    first = story["first"]
    assert first.returncode == 0 and "Traceback" not in first.stderr, first.stderr
    lines = {i: json.loads(raw) for i, raw in _by_id(story["before"]).items()}
    assert len(lines) == LIMIT
    status = {i: line["status"] for i, line in lines.items()}
    for ep in story["rejected"]:
        assert status[ep.instr_id] == "api_error" and "HTTP 400" in lines[ep.instr_id]["error"]
    for ep in story["mumbled"]:
        assert status[ep.instr_id] == "parse_fallback"
    assert sum(s == "ok" for s in status.values()) == LIMIT - 4
    run = story["first_summary"]["run"]
    assert run["api_errors"] == 2 and run["parse_fallback_episodes"] == 2
    assert f"--retry-failed {story['run_dir']}" in first.stderr
    assert "episodes ended: 2 with an API error and 2 with an unparseable reply" in first.stderr


def test_retry_reruns_only_the_failed_episodes_and_all_end_ok(story):
    retry = story["retry"]
    assert retry.returncode == 0, retry.stderr
    assert "re-ran 4 failed episodes" in retry.stderr
    after = {i: json.loads(raw) for i, raw in _by_id(story["after"]).items()}
    assert len(story["after"]) == len(after) == LIMIT  # each episode once, none added beyond the run's selection
    assert {line["status"] for line in after.values()} == {"ok"}
    summary = json.loads((story["run_dir"] / "summary.json").read_text())["run"]
    assert summary["api_errors"] == 0 and summary["parse_fallbacks"] == 0 and summary["episodes_finished"] == LIMIT
    # Only the failed episodes reached the server, the mumbled ones again although their replies were cached.
    failed_texts = [ep.instruction for ep in story["rejected"] + story["mumbled"]]
    asked = {text for r in story["retry_requests"] for text in failed_texts if text in user_text(r.body)}
    assert asked == set(failed_texts)
    assert all(any(text in user_text(r.body) for text in failed_texts) for r in story["retry_requests"])


def test_untouched_lines_are_byte_identical(story):
    before, after = _by_id(story["before"]), _by_id(story["after"])
    failed = {ep.instr_id for ep in story["rejected"] + story["mumbled"]}
    for instr_id, raw in before.items():
        if instr_id not in failed:
            assert after[instr_id] == raw, instr_id
    # Kept lines stay in their order, the re-run ones follow.
    kept = [raw for raw in story["before"] if json.loads(raw)["instr_id"] not in failed]
    assert story["after"][: len(kept)] == kept


def test_a_second_retry_has_nothing_to_do(story, tmp_path):
    again = run_cli(
        ["run", "--retry-failed", str(story["run_dir"]), "--base-url", "http://127.0.0.1:9/v1"], cli_env(), tmp_path
    )
    assert again.returncode == 0, again.stderr
    assert "nothing to re-run" in again.stderr
    assert raw_lines(story["run_dir"]) == story["after"]


def test_an_interrupted_retry_is_finished_by_the_same_retry(story, tmp_path):
    # The state a Ctrl-C leaves right after the retry dropped the failed lines, before re-running them.
    failed = {ep.instr_id for ep in story["rejected"] + story["mumbled"]}
    kept = [raw for raw in story["before"] if json.loads(raw)["instr_id"] not in failed]
    copy = tmp_path / "run"
    copy.mkdir()
    (copy / "manifest.json").write_bytes((story["run_dir"] / "manifest.json").read_bytes())
    (copy / "episodes.jsonl").write_bytes(b"".join(kept))
    with ScriptedChatServer(HashedModel()) as srv:
        again = run_cli(
            ["run", "--retry-failed", str(copy), "--base-url", srv.base_url, "--cache", "off"],
            cli_env(**FAST_BACKOFF),
            tmp_path,
        )
    assert again.returncode == 0, again.stderr
    after = raw_lines(copy)
    assert after[: len(kept)] == kept and len(after) == LIMIT
    assert {json.loads(raw)["status"] for raw in after} == {"ok"}
