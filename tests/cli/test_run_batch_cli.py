"""`mapgpt run --batch` end to end: 10 real R2R val_unseen episodes with `openai:scripted-gpt`.

The batched run (loopback Batch API server) must equal the direct run (loopback Chat Completions
server, same deterministic responder) apart from timing, cache and cost fields, at half the
cost; a rerun sends nothing; a run killed with SIGKILL mid-round and started again creates no
batch twice and ends with the same episodes.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import pytest

from mapgpt_cli.cli.run import _round_text
from mapgpt_cli.llm.batching import RoundStatus
from mapgpt_cli.runs.batch_journal import BatchJournal
from mapgpt_cli.testing import ScriptedChatServer
from mapgpt_cli.testing.batch_server import BatchAPIServer, LineFaultPlan
from tests.reliability._support import HashedModel, behaviour, cli_env, lines_by_id, run_cli, start_cli

LIMIT = 10
PRICES = {"scripted-gpt": {"input_per_1m": 2.0, "output_per_1m": 8.0}}


def _command(data_dir: Path, work: Path, base_url: str, *extra: str, out: str = "run") -> list[str]:
    prices = work / "prices.json"
    prices.write_text(json.dumps(PRICES))
    return [
        "run",
        "--split",
        "val_unseen",
        "--limit",
        str(LIMIT),
        "--llm",
        "openai:scripted-gpt",
        "--objects",
        "annotations",
        "--base-url",
        base_url,
        "--data-dir",
        str(data_dir),
        "--prices",
        str(prices),
        "--cache-dir",
        str(work / "cache"),
        "--out",
        str(work / out),
        *extra,
    ]


def _batch_command(data_dir: Path, work: Path, base_url: str, out: str = "run") -> list[str]:
    return _command(data_dir, work, base_url, "--batch", "--batch-poll", "0.02", out=out)


def _without_cost(line: dict[str, Any]) -> dict[str, Any]:
    kept = behaviour(line)
    kept.pop("cost_usd")
    kept["steps"] = [{k: v for k, v in step.items() if k != "cost_usd"} for step in kept["steps"]]
    return kept


@pytest.fixture(scope="module")
def direct(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    work = tmp_path_factory.mktemp("direct")
    with ScriptedChatServer(HashedModel()) as server:
        result = run_cli(_command(data_dir, work, server.base_url, "--cache", "off"), cli_env(), work)
    assert result.returncode == 0, result.stderr
    lines = lines_by_id(work / "run")
    assert len(lines) == LIMIT
    return lines


def _rounds(lines: dict[str, dict[str, Any]]) -> int:
    return max(len(line["steps"]) for line in lines.values())


def test_a_batched_run_equals_the_direct_run_at_half_the_cost(data_dir, direct, tmp_path):
    with BatchAPIServer(HashedModel(), complete_after_s=0.02) as server:
        result = run_cli(_batch_command(data_dir, tmp_path, server.base_url), cli_env(), tmp_path)
        assert result.returncode == 0, result.stderr
        assert server.creates == _rounds(direct)
        summary = json.loads((tmp_path / "run" / "summary.json").read_text())
        # The same command again: every episode is finished, nothing is sent.
        again = run_cli(_batch_command(data_dir, tmp_path, server.base_url), cli_env(), tmp_path)
        assert again.returncode == 0, again.stderr
        assert f"resumed: {LIMIT} episodes were already finished" in again.stderr
        # A new run directory on the same cache: every reply is a cache hit.
        fresh = run_cli(_batch_command(data_dir, tmp_path, server.base_url, out="fresh"), cli_env(), tmp_path)
        assert fresh.returncode == 0, fresh.stderr
        assert server.creates == _rounds(direct)
    batched = lines_by_id(tmp_path / "run")
    assert set(batched) == set(direct)
    for instr_id, line in direct.items():
        assert _without_cost(batched[instr_id]) == _without_cost(line), instr_id
        assert line["cost_usd"] > 0 and batched[instr_id]["cost_usd"] == pytest.approx(line["cost_usd"] / 2)
    assert summary["run"]["batch"]["rounds"] == _rounds(direct)
    assert summary["run"]["batch"]["batches_created"] == _rounds(direct)
    journal = [json.loads(x) for x in (tmp_path / "run" / "batches.jsonl").read_text().splitlines()]
    assert [e["event"] for e in journal] == ["creating", "created", "finished"] * _rounds(direct)
    fresh_lines = lines_by_id(tmp_path / "fresh")
    assert all(_without_cost(fresh_lines[i]) == _without_cost(direct[i]) for i in direct)


def _kill_when(proc: Any, server: BatchAPIServer, creates: int, timeout_s: float = 60) -> None:
    deadline = time.monotonic() + timeout_s
    while server.creates < creates:
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline, "the run made no progress"
        time.sleep(0.01)
    proc.kill()  # SIGKILL: no cleanup, no journal line, no cache close
    proc.wait(timeout=30)


def test_kill_9_mid_round_then_the_same_command_creates_no_batch_twice(data_dir, direct, tmp_path):
    command = _batch_command(data_dir, tmp_path, "")
    with BatchAPIServer(HashedModel(), complete_after_s=0.5) as server:
        command[command.index("--base-url") + 1] = server.base_url
        for creates in (2, 5):
            _kill_when(start_cli(command, cli_env(), tmp_path), server, creates)
            journal = BatchJournal(tmp_path / "run")
            # Killed mid-round: its batch is created (perhaps not yet recorded) and not finished.
            assert journal.open_batches() or journal.unconfirmed_creates()
        result = run_cli(command, cli_env(), tmp_path, timeout_s=120)
        assert result.returncode == 0, result.stderr
        assert server.creates == _rounds(direct)
        digests = [b["metadata"]["mapgpt_requests"] for b in server.batches()]
        assert len(set(digests)) == len(digests)
    batched = lines_by_id(tmp_path / "run")
    assert set(batched) == set(direct)
    assert all(_without_cost(batched[i]) == _without_cost(direct[i]) for i in direct)
    raw = (tmp_path / "run" / "episodes.jsonl").read_text().splitlines()
    assert len(raw) == LIMIT  # every episode once
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["run"]["batch"]["batches_resumed"] == 1


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--llm", "heuristic"], "--batch needs a model agent"),
        (["--cost-limit", "1"], "--cost-limit does not combine with --batch"),
        (["--batch-poll", "0"], "--batch-poll must be a positive number of seconds"),
        (["--cache", "off"], "--batch needs the response cache"),
    ],
)
def test_flags_that_do_not_fit_a_batch_run_fail_in_one_line(data_dir, tmp_path, flags, message):
    command = [*_batch_command(data_dir, tmp_path, "http://127.0.0.1:9/v1"), *flags]
    result = run_cli(command, cli_env(), tmp_path)
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [result.stderr.strip()]
    assert result.stderr.startswith("error: ") and message in result.stderr
    assert not (tmp_path / "run").exists()


def test_episodes_whose_lines_kept_failing_are_re_run_with_retry_failed(data_dir, direct, tmp_path):
    faults = LineFaultPlan(rate=0.05, seed=11, fail_attempts=99, status=500)
    with BatchAPIServer(HashedModel(), line_faults=faults) as server:
        result = run_cli(_batch_command(data_dir, tmp_path, server.base_url), cli_env(), tmp_path)
        assert result.returncode == 0, result.stderr
        failed = {i for i, line in lines_by_id(tmp_path / "run").items() if line["status"] == "api_error"}
        assert failed and len(failed) < LIMIT
        assert "--retry-failed" in result.stderr
        server.line_faults = LineFaultPlan()  # the outage is over
        retry = [*_batch_command(data_dir, tmp_path, server.base_url), "--retry-failed", str(tmp_path / "run")]
        again = run_cli(retry, cli_env(), tmp_path)
        assert again.returncode == 0, again.stderr
        assert f"re-ran {len(failed)} failed episode" in again.stderr
    batched = lines_by_id(tmp_path / "run")
    assert all(_without_cost(batched[i]) == _without_cost(direct[i]) for i in direct)


def test_the_progress_text_names_the_round_its_status_and_counts():
    status = RoundStatus(round=3, status="in_progress", batches=1, total=200, completed=120, failed=0)
    assert _round_text(status) == "round 3 in_progress 120/200"
    status = RoundStatus(round=4, status="done", batches=2, total=60_000, completed=59_990, failed=10)
    assert _round_text(status) == "round 4 done 59990/60000 (10 failed) in 2 batches"


def test_the_key_goes_in_the_authorization_header_only(data_dir, tmp_path):
    key = "sk-batch-Zq8vW3rT6yU1iO4pA7sD9fG2hJ5k"
    with BatchAPIServer(HashedModel(), api_key=key) as server:
        command = [*_batch_command(data_dir, tmp_path, server.base_url), "--limit", "2"]
        result = run_cli(command, cli_env(OPENAI_API_KEY=key), tmp_path)
        assert result.returncode == 0, result.stderr
        assert server.authorizations and set(server.authorizations) == {f"Bearer {key}"}
        refused = run_cli(
            [*command[:-2], "--limit", "3", "--out", str(tmp_path / "other")],
            cli_env(OPENAI_API_KEY=key + "-wrong"),
            tmp_path,
        )
    assert refused.returncode == 1 and "refused the key (HTTP 401)" in refused.stderr
    assert key not in refused.stderr and key not in result.stderr + result.stdout
    for path in [*(tmp_path / "run").rglob("*"), *(tmp_path / "cache").rglob("*")]:
        if path.is_file():
            assert key.encode() not in path.read_bytes(), path
