"""The API key is sent to the server and nowhere else: not in any file a run writes, not on screen.

The key is set in the environment of a subprocess run against a loopback server that receives it
(checked). Every byte the run wrote, the run directory and the cache folder with SQLite's -wal and
-shm files (left behind by a SIGKILL), and everything printed, is searched for it; so are the
errors of servers that echo the key back (a 401, and 500s that end an episode).
"""

from __future__ import annotations

import base64
import json
import signal
import time
from pathlib import Path
from typing import Any

from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.data.paths import DEMO_DATA_DIR
from mapgpt_cli.testing import ScriptedChatServer, ScriptedHTTPError
from tests.reliability._support import (
    FAST_BACKOFF,
    HashedModel,
    cli_env,
    raw_lines,
    run_cli,
    start_cli,
    stderr_lines,
    user_text,
)

KEY = "sk-test-SECRET-9wQ2rT7yU4iO1pA6sD3fG8hJ"
# A fragment in case something keeps part of the key (a truncated message, a prefix).
FRAGMENT = KEY[8:24]
NEEDLES = (KEY.encode(), FRAGMENT.encode(), base64.b64encode(KEY.encode()))


def _files_under(*folders: Path) -> dict[str, bytes]:
    """Every file below the folders, read now (a later run removes the -wal and -shm files)."""
    paths = sorted(p for folder in folders if folder.exists() for p in folder.rglob("*") if p.is_file())
    return {str(p): p.read_bytes() for p in paths}


def _leaks(texts: list[str], files: dict[str, bytes]) -> list[str]:
    found = [f"output {k}" for k, text in enumerate(texts) if any(n.decode() in text for n in NEEDLES)]
    found += [path for path, data in files.items() if any(n in data for n in NEEDLES)]
    return found


def _command(base_url: str, work: Path, *extra: str) -> list[str]:
    return [
        "run",
        "--llm",
        "openai:any",
        "--base-url",
        base_url,
        "--cache-dir",
        str(work / "cache"),
        "--out",
        str(work / "run"),
        *extra,
    ]


def test_the_key_reaches_the_server_and_no_file_or_output(tmp_path):
    env = cli_env(OPENAI_API_KEY=KEY, **FAST_BACKOFF)
    with ScriptedChatServer(HashedModel(no_action_every=11), latency_s=0.03) as srv:
        proc = start_cli(_command(srv.base_url, tmp_path), env, tmp_path)
        deadline = time.monotonic() + 30
        while len(raw_lines(tmp_path / "run")) < 5:
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        killed_out, killed_err = proc.communicate()
        after_kill = _files_under(tmp_path / "run", tmp_path / "cache")
        finished = run_cli(_command(srv.base_url, tmp_path), env, tmp_path)
        headers = [r.headers.get("authorization") for r in srv.requests]
    assert finished.returncode == 0, finished.stderr
    assert headers and set(headers) == {f"Bearer {KEY}"}
    # The SIGKILL left the cache's write-ahead log behind: it is searched too.
    assert {Path(p).name for p in after_kill} >= {
        "responses.sqlite-wal",
        "responses.sqlite-shm",
        "episodes.jsonl",
        "manifest.json",
    }
    after_run = _files_under(tmp_path / "run", tmp_path / "cache")
    assert {"summary.json", "responses.sqlite"} <= {Path(p).name for p in after_run}
    assert _leaks([killed_out, killed_err], after_kill) == []
    assert _leaks([finished.stdout, finished.stderr], after_run) == []


def _echo_key(request: dict[str, Any]) -> str:
    raise ScriptedHTTPError(401, f"Incorrect API key provided: {KEY}. You can find your API key at the dashboard.")


def test_a_401_echoing_the_key_is_reported_redacted(tmp_path):
    env = cli_env(OPENAI_API_KEY=KEY)
    with ScriptedChatServer(_echo_key) as srv:
        result = run_cli(_command(srv.base_url, tmp_path, "--limit", "4"), env, tmp_path)
    assert result.returncode == 1
    (line,) = stderr_lines(result)
    assert line.startswith("error: model server refused the request (HTTP 401): Incorrect API key provided: ***.")
    assert _leaks([result.stdout, result.stderr], _files_under(tmp_path)) == []


def test_episode_errors_echoing_the_key_are_stored_redacted(tmp_path):
    model = HashedModel()
    victim = load_episodes(DEMO_DATA_DIR, "r2r", "demo")[2]

    def responder(request: dict[str, Any]) -> str:
        # One episode's requests always fail with a server error that quotes the key.
        if victim.instruction in user_text(request):
            raise ScriptedHTTPError(500, f"upstream rejected bearer token {KEY} (scripted)")
        return model(request)

    env = cli_env(OPENAI_API_KEY=KEY, **FAST_BACKOFF)
    with ScriptedChatServer(responder) as srv:
        result = run_cli(_command(srv.base_url, tmp_path, "--limit", "6"), env, tmp_path)
    assert result.returncode == 0, result.stderr
    lines = {line["instr_id"]: line for line in (json.loads(raw) for raw in raw_lines(tmp_path / "run"))}
    assert len(lines) == 6
    assert [i for i, line in lines.items() if line["status"] == "api_error"] == [victim.instr_id]
    assert "upstream rejected bearer token ***" in lines[victim.instr_id]["error"]
    assert "--retry-failed" in result.stderr
    assert _leaks([result.stdout, result.stderr], _files_under(tmp_path)) == []
