"""The example plug-in agent (`direction`) forks like a built-in: replayed at the model handle, no code of its own.

Skips unless examples/plugin-agent is installed (fails instead with MAPGPT_REQUIRE_PLUGIN=1, as in CI).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

from mapgpt_cli.config import AgentConfig, ClientConfig, RunConfig
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.runs.fork import ForkChoice, execute_fork, fork_config, load_parent, plan_fork
from mapgpt_cli.runs.store import load_run
from mapgpt_cli.testing import ScriptedChatServer
from tests.examples.test_plugin_agent import OPTION, _installed, hashed_letter
from tests.reliability._support import user_text

AT = 2
EPISODES = 20


def first_move(request: dict[str, Any]) -> str:
    """Server B: the first offered move that is not stop."""
    options = OPTION.findall(user_text(request))
    letter = next(label for label, what in options if not what.startswith("stop"))
    return f"Thought: {letter} first.\nAction: {letter}"


def _step(request: dict[str, Any]) -> int:
    found = re.search(r"^Step (\d+)\.", user_text(request), re.MULTILINE)
    assert found
    return int(found.group(1))


@pytest.fixture(scope="module")
def parent(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    _installed()
    out = tmp_path_factory.mktemp("plugin-parent") / "run"
    with ScriptedChatServer(hashed_letter) as server_a:
        execute_run(
            RunConfig(
                agent=AgentConfig(agent="direction", llm="openai:scripted"),
                client=ClientConfig(base_url=server_a.base_url, cache_mode="off"),
                split="val_unseen",
                limit=EPISODES,
                data_dir=data_dir,
                out=out,
            )
        )
    return out


def test_the_plugin_agent_forks_at_k(parent: Path, tmp_path: Path) -> None:
    loaded = load_parent(parent)
    with ScriptedChatServer(first_move) as server_b:
        given = RunConfig(
            agent=AgentConfig(llm="openai:other"),
            client=ClientConfig(base_url=server_b.base_url, cache_mode="off"),
            out=tmp_path / "fork",
        )
        config = fork_config(given, loaded, ["llm", "base_url", "cache_mode", "out"])
        assert config.agent.agent_name == "direction"  # the parent's agent, kept
        result = execute_fork(plan_fork(config, loaded, ForkChoice(all=True), AT))
        requests = [r.body for r in server_b.requests if r.body is not None]
    parents = {line["instr_id"]: line for line in loaded.episodes}
    forks = {line["instr_id"]: line for line in load_run(result.run_dir).episodes}
    assert set(forks) == set(parents) and len(forks) == EPISODES
    for instr_id, line in forks.items():
        theirs = parents[instr_id]["steps"][:AT]
        assert [(s["action"], s["moved_to"]) for s in line["steps"][: len(theirs)]] == [
            (s["action"], s["moved_to"]) for s in theirs
        ]
    assert requests and min(_step(r) for r in requests) == AT
    # The first request of each episode that went on past K says what the parent did in its K steps.
    lasted = {i for i, line in parents.items() if all(s["action"] != "stop" for s in line["steps"][:AT])}
    seen: set[str] = set()
    for request in requests:
        text = user_text(request)
        instr_id = next(i for i in lasted if parents[i]["instruction"] in text)
        if instr_id in seen:
            continue
        seen.add(instr_id)
        assert _step(request) == AT
        assert f"Done so far: {parents[instr_id]['steps'][AT]['prompt']['history']}." in text
    assert seen == lasted
