"""A server that drops the system message unseen stops the run at once; `--system-message as-user` runs on it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mapgpt_cli.llm import message_text
from mapgpt_cli.runs.store import load_run
from mapgpt_cli.testing import PROFILES, ScriptedChatServer
from tests.cli.test_run_llm_cli import hashed_choice_responder
from tests.cli.test_run_servers_cli import _env, _run, _run_process
from tests.reliability._support import stderr_lines

GEMMA_FORMAT = PROFILES["llama-cpp-python-gemma"]
EPISODES = "9001_0,9004_2,9010_1"


def test_a_dropped_system_message_stops_the_run_after_its_first_answer(data_dir: Path, tmp_path: Path) -> None:
    with ScriptedChatServer(hashed_choice_responder, profile=GEMMA_FORMAT) as srv:
        result = _run_process(
            "--split", "demo", "--llm", "openai:gemma3-270m", "--base-url", srv.base_url, "--observations", "text",
            "--episodes", EPISODES, "--cache", "off", "--out", str(tmp_path / "run"),
            env=_env(data_dir),
        )  # fmt: skip
        answered = [r for r in srv.requests if r.status == 200]
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert len(answered) == 1, [r.status for r in srv.requests]
    lines = stderr_lines(result)
    assert len(lines) == 1, result.stderr
    assert "dropped the system message" in lines[0] and "--system-message as-user" in lines[0]


def _bodies(srv: ScriptedChatServer) -> list[dict[str, Any]]:
    return [r.body for r in srv.requests if r.status == 200 and r.body is not None]


def test_system_message_as_user_folds_it_into_the_first_user_message(data_dir: Path, tmp_path: Path) -> None:
    runs = {}
    for mode, profile in (("system", PROFILES["openai"]), ("as-user", GEMMA_FORMAT)):
        # The first-move responder answers both alike (the hashed one would read the moved text).
        with ScriptedChatServer(profile=profile) as srv:
            result = _run(
                "--split", "demo", "--llm", "openai:gemma3-270m", "--base-url", srv.base_url, "--observations",
                "text", "--episodes", EPISODES, "--cache", "off", "--system-message", mode,
                "--out", str(tmp_path / mode),
                env=_env(data_dir),
            )  # fmt: skip
            assert result.exit_code == 0, result.output
            runs[mode] = _bodies(srv)
    assert {line["status"] for line in load_run(tmp_path / "as-user").episodes} <= {"ok", "parse_fallback"}
    plain, folded = runs["system"], runs["as-user"]
    # The same episodes take the same steps (in another order: episodes run side by side), each request
    # the plain one with its system text moved to the head of the user message.
    assert len(plain) == len(folded) > 3
    expected = []
    for sent in plain:
        system = [m for m in sent["messages"] if m["role"] == "system"]
        user = next(m for m in sent["messages"] if m["role"] == "user")
        assert len(system) == 1
        expected.append(system[0]["content"] + "\n\n" + message_text(user["content"]))
    assert all(m["role"] != "system" for body in folded for m in body["messages"])
    seen = [message_text(next(m for m in body["messages"] if m["role"] == "user")["content"]) for body in folded]
    assert sorted(seen) == sorted(expected)
    manifest = json.loads((tmp_path / "as-user" / "manifest.json").read_text())
    assert manifest["config"]["system_message"] == "as-user"
    assert "system_message" not in json.loads((tmp_path / "system" / "manifest.json").read_text())["config"]
