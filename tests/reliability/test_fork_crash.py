"""Killing `mapgpt fork` with SIGKILL loses nothing: the same command finishes the fork exactly.

The parent is a demo-house run on server A; the fork (K=2, its 24 episodes) asks server B, which
answers slowly enough that the fork can be killed twice inside it. Afterwards every episode is in
the fork's episodes.jsonl once, equal to an uninterrupted fork; every line written before a kill is
still there, byte for byte. Built-in MapGPT and the example plug-in agent alike.
"""

from __future__ import annotations

import json
import random
import signal
import time
from pathlib import Path
from typing import Any

import pytest

from mapgpt_cli.config import AgentConfig, ClientConfig, RunConfig
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.runs.fork import ForkChoice, execute_fork, fork_config, load_parent, plan_fork
from mapgpt_cli.testing import ScriptedChatServer, parse_action_options
from tests.reliability._support import (
    HashedModel,
    behaviour,
    cli_env,
    lines_by_id,
    raw_lines,
    run_cli,
    start_cli,
    user_text,
)

EPISODES = 24
KILLS = 2
AT = 2
MAX_STEPS = 6  # the fork's: its identity changes, its replayed requests do not
CONNECTIONS = 2  # so the fork lasts a few seconds and can be killed inside it


def first_move(request: dict[str, Any]) -> str:
    """Server B's policy: the first option that is not stop (MapGPT's and the plug-in's options alike)."""
    options = parse_action_options(user_text(request))
    label = next((label for label, text in options if not text.startswith("stop")), options[0][0])
    return f"Thought: {label} first.\nNew Planning: Keep going.\nAction: {label}"


def _agent(name: str) -> AgentConfig:
    if name == "direction":
        from tests.examples.test_plugin_agent import _installed

        _installed()
        return AgentConfig(agent="direction", llm="openai:model-a")
    return AgentConfig(llm="openai:model-a")


@pytest.fixture(scope="module")
def server_b():
    with ScriptedChatServer(first_move, latency_s=0.05) as srv:
        yield srv


def _parent(agent: str, out: Path) -> Path:
    with ScriptedChatServer(HashedModel()) as server_a:
        client = ClientConfig(base_url=server_a.base_url, cache_mode="off")
        execute_run(RunConfig(agent=_agent(agent), client=client, split="demo", limit=EPISODES, out=out))
    return out


def _command(parent: Path, server: ScriptedChatServer, out: Path) -> list[str]:
    return ["fork", str(parent), "--at", str(AT), "--all", "--llm", "openai:model-b", "--max-steps", str(MAX_STEPS)] + [
        "--max-connections",
        str(CONNECTIONS),
        "--base-url",
        server.base_url,
        "--cache",
        "off",
        "--out",
        str(out),
    ]


def _wait_for_lines(proc: Any, run_dir: Path, count: int, deadline_s: float = 120) -> None:
    started = time.monotonic()
    while len(raw_lines(run_dir)) < count:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - started < deadline_s
        time.sleep(0.01)


@pytest.mark.parametrize("agent", ["mapgpt", "direction"])
def test_sigkill_during_a_fork_then_the_same_command_completes(agent: str, server_b, tmp_path: Path) -> None:
    parent = _parent(agent, tmp_path / "parent")
    loaded = load_parent(parent)
    given = RunConfig(
        agent=AgentConfig(llm="openai:model-b"),
        client=ClientConfig(base_url=server_b.base_url, cache_mode="off"),
        out=tmp_path / "reference",
        max_steps=MAX_STEPS,
        max_concurrency=CONNECTIONS,
    )
    config = fork_config(given, loaded, ["llm", "base_url", "cache_mode", "out", "max_steps", "max_concurrency"])
    execute_fork(plan_fork(config, loaded, ForkChoice(all=True), AT))
    reference = lines_by_id(tmp_path / "reference")
    assert len(reference) == EPISODES

    env, out, rng = cli_env(), tmp_path / "fork", random.Random(20261223)
    command = _command(parent, server_b, out)
    kept: list[bytes] = []
    for kill in range(KILLS):
        proc = start_cli(command, env, tmp_path)
        _wait_for_lines(proc, out, len(kept) + rng.randint(2, 8) * (kill + 1))
        assert proc.poll() is None, "the fork finished before it could be killed; raise server B's latency"
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
        assert proc.returncode == -signal.SIGKILL
        now = raw_lines(out)
        assert b"".join(now).startswith(b"".join(kept))  # nothing written before a kill is lost or changed
        kept = now
    assert 0 < len(kept) < EPISODES
    final = run_cli(command, env, tmp_path)
    assert final.returncode == 0, final.stderr
    assert f"resumed: {len(kept)} episodes were already finished" in final.stderr
    lines = raw_lines(out)
    assert b"".join(lines).startswith(b"".join(kept))
    ids = [json.loads(raw)["instr_id"] for raw in lines]
    assert len(ids) == len(set(ids)) == EPISODES
    finished = lines_by_id(out)
    for instr_id, line in reference.items():
        assert behaviour(finished[instr_id]) == behaviour(line), instr_id
        assert line["fork"]["at_step"] == AT
