"""Killing `mapgpt run` at random moments loses nothing: the same command finishes the run exactly.

A subprocess run of the demo house against a loopback model server (small latency, so a run
lasts a few seconds) is interrupted three times, by SIGKILL in one test and by SIGINT (Ctrl-C)
in the other, then re-run to completion. Afterwards every episode is in episodes.jsonl exactly
once, equal to an uninterrupted run; each line present after an interruption is still there,
byte for byte; the response cache passes SQLite's integrity check after every interruption.
"""

from __future__ import annotations

import json
import random
import signal
import sqlite3
import time
from pathlib import Path
from typing import Any

import pytest

from mapgpt_cli.config import AgentConfig, ClientConfig, RunConfig
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.testing import ScriptedChatServer
from tests.reliability._support import (
    FAST_BACKOFF,
    HashedModel,
    behaviour,
    cli_env,
    lines_by_id,
    raw_lines,
    run_cli,
    start_cli,
    stderr_lines,
)

DEMO_EPISODES = 60
INTERRUPTIONS = 3


@pytest.fixture(scope="module")
def server():
    with ScriptedChatServer(HashedModel(no_action_every=13), latency_s=0.06) as srv:
        yield srv


@pytest.fixture(scope="module")
def reference(server: ScriptedChatServer, tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """The uninterrupted run, made in-process with the same options."""
    out = tmp_path_factory.mktemp("reference") / "run"
    client = ClientConfig(base_url=server.base_url, cache_mode="off")
    execute_run(RunConfig(agent=AgentConfig(llm="openai:any"), client=client, split="demo", out=out))
    lines = lines_by_id(out)
    assert len(lines) == DEMO_EPISODES
    return lines


def _command(server: ScriptedChatServer, work: Path) -> list[str]:
    return [
        "run",
        "--llm",
        "openai:any",
        "--base-url",
        server.base_url,
        "--cache-dir",
        str(work / "cache"),
        "--out",
        str(work / "run"),
    ]


def _cache_ok(work: Path) -> bool:
    path = work / "cache" / "responses.sqlite"
    if not path.exists():
        return True  # killed before the cache was created
    with sqlite3.connect(path) as conn:
        return conn.execute("PRAGMA integrity_check").fetchall() == [("ok",)]


def _resumes(manifest_path: Path) -> int:
    """How many times the run was resumed; -1 before it ever started."""
    try:
        return len(json.loads(manifest_path.read_text()).get("resumed_at", []))
    except FileNotFoundError:
        return -1


def _wait_until_started(proc, manifest_path: Path, resumes_before: int, deadline_s: float = 20) -> None:
    # A run has opened its directory once the manifest records one more start than before.
    started = time.monotonic()
    while _resumes(manifest_path) <= resumes_before:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - started < deadline_s
        time.sleep(0.01)


def _wait_for_lines(proc, run_dir: Path, count: int, deadline_s: float = 120) -> None:
    started = time.monotonic()
    while len(raw_lines(run_dir)) < count:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - started < deadline_s
        time.sleep(0.01)


def _wait_for_requests(proc, server: ScriptedChatServer, count: int, deadline_s: float = 120) -> None:
    started = time.monotonic()
    while server.request_count < count:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - started < deadline_s
        time.sleep(0.005)


def _interrupt_then_finish(signum: int, server, work: Path, rng: random.Random) -> list[dict[str, Any]]:
    env = cli_env(**FAST_BACKOFF)
    command = _command(server, work)
    manifest = work / "run" / "manifest.json"
    records = []
    for attempt in range(INTERRUPTIONS):
        resumes_before = _resumes(manifest)
        proc = start_cli(command, env, work)
        if signum == signal.SIGKILL and attempt == 0:
            time.sleep(rng.uniform(0.2, 1.2))  # anywhere from Python's start-up to the first episodes
        else:
            # Ctrl-C is caught from the moment the command runs; before that Python is still importing.
            _wait_until_started(proc, manifest, resumes_before)
            # A point inside the run counted in finished episodes and requests, not in seconds of a loaded machine.
            _wait_for_lines(proc, work / "run", (attempt + 1) * rng.randint(2, 6))
            _wait_for_requests(proc, server, server.request_count + rng.randint(0, 12))
        assert proc.poll() is None, "the run finished before it could be interrupted; raise the server latency"
        proc.send_signal(signum)
        stdout, stderr = proc.communicate(timeout=30)
        records.append(
            {
                "returncode": proc.returncode,
                "stdout": stdout,
                "stderr": stderr,
                "lines": raw_lines(work / "run"),
                "cache_ok": _cache_ok(work),
            }
        )
    final = run_cli(command, env, work)
    assert final.returncode == 0, final.stderr
    records.append({"returncode": 0, "stderr": final.stderr, "lines": raw_lines(work / "run")})
    return records


def _check_run(records: list[dict[str, Any]], work: Path, reference: dict[str, dict[str, Any]]) -> None:
    final_lines = records[-1]["lines"]
    ids = [json.loads(raw)["instr_id"] for raw in final_lines]
    assert len(ids) == len(set(ids)) == DEMO_EPISODES
    for record in records[:-1]:
        assert record["cache_ok"]
        kept = b"".join(record["lines"])
        assert b"".join(final_lines).startswith(kept)
    assert 0 < len(records[-2]["lines"]) < DEMO_EPISODES  # the interruptions fell inside the run
    finished = lines_by_id(work / "run")
    for instr_id, line in reference.items():
        assert behaviour(finished[instr_id]) == behaviour(line), instr_id
    summary = json.loads((work / "run" / "summary.json").read_text())
    assert summary["episodes"] == DEMO_EPISODES
    assert f"resumed: {len(records[-2]['lines'])} episodes were already finished" in records[-1]["stderr"]
    assert _cache_ok(work)


def test_sigkill_three_times_then_the_same_command_completes(server, reference, tmp_path):
    records = _interrupt_then_finish(signal.SIGKILL, server, tmp_path, random.Random(20240601))
    assert [r["returncode"] for r in records[:-1]] == [-signal.SIGKILL] * INTERRUPTIONS
    _check_run(records, tmp_path, reference)


def test_ctrl_c_three_times_then_the_same_command_completes(server, reference, tmp_path):
    records = _interrupt_then_finish(signal.SIGINT, server, tmp_path, random.Random(7))
    for record in records[:-1]:
        assert record["returncode"] == 130
        assert "Traceback" not in record["stdout"] + record["stderr"]
        lines = [line for line in record["stderr"].splitlines() if line.strip()]
        if record["lines"]:
            assert len(lines) == 1 and lines[0].startswith("interrupted: finished episodes are saved in ")
            assert lines[0].endswith("run the same command to resume")
        else:  # stopped before its first episode finished: no folder to point at
            assert lines == [
                "interrupted before any episode finished: nothing was saved; run the same command to start again"
            ], record["stderr"]
        # A graceful stop writes whole lines only.
        data = (tmp_path / "run" / "episodes.jsonl").read_bytes() if record["lines"] else b""
        assert not data or data.endswith(b"\n")
    _check_run(records, tmp_path, reference)


def test_a_torn_last_line_is_dropped_on_resume_with_one_warning(tmp_path):
    env = cli_env()
    command = ["run", "--llm", "random", "--limit", "6", "--out", str(tmp_path / "run")]
    first = run_cli(command, env, tmp_path)
    assert first.returncode == 0, first.stderr
    path = tmp_path / "run" / "episodes.jsonl"
    whole = raw_lines(tmp_path / "run")
    assert len(whole) == 6
    # A crash in the middle of the last append: half of its bytes, no newline.
    path.write_bytes(b"".join(whole[:-1]) + whole[-1][: len(whole[-1]) // 2])
    resumed = run_cli(command, env, tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    warnings = [line for line in stderr_lines(resumed) if line.startswith("warning:")]
    assert len(warnings) == 1 and "dropped a torn last line" in warnings[0] and str(path) in warnings[0]
    assert "Traceback" not in resumed.stderr
    assert "resumed: 5 episodes were already finished" in resumed.stderr
    assert raw_lines(tmp_path / "run")[:5] == whole[:5]
    assert behaviour(json.loads(raw_lines(tmp_path / "run")[5])) == behaviour(json.loads(whole[5]))
    # Repaired on disk: reading the run again warns no more.
    score = run_cli(["score", "--allow-partial", str(tmp_path / "run")], env, tmp_path)
    assert score.returncode == 0 and "torn" not in score.stderr, score.stderr


def test_a_crash_during_the_first_manifest_write_does_not_block_the_run(tmp_path):
    # The atomic write had created manifest.json.tmp but not yet renamed it when the process died.
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "manifest.json.tmp").write_text('{"toolkit": "mapg')
    result = run_cli(["run", "--llm", "stop", "--limit", "2", "--out", str(run_dir), "--quiet"], cli_env(), tmp_path)
    assert result.returncode == 0, result.stderr
    assert len(raw_lines(run_dir)) == 2 and json.loads((run_dir / "manifest.json").read_text())["toolkit"] == "mapgpt"
