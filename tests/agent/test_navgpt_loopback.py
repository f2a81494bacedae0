"""NavGPT on the demo house through the real Chat Completions client and the loopback server."""

from __future__ import annotations

import asyncio

from mapgpt_cli.agent.loop import run_episode
from mapgpt_cli.agent.navgpt.options import NavGPTOptions
from mapgpt_cli.agent.navgpt.policy import build
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.data.paths import DEMO_DATA_DIR, DEMO_SPLIT
from mapgpt_cli.llm.client import ChatClient
from mapgpt_cli.records import EpisodeStatus
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.testing import ScriptedChatServer
from mapgpt_cli.testing.navgpt_responder import MOVES, is_navgpt_prompt


def test_the_default_responder_walks_navgpt_through_a_demo_episode() -> None:
    episode = load_episodes(DEMO_DATA_DIR, "r2r", DEMO_SPLIT)[0]
    scan = load_scan(DEMO_DATA_DIR, episode.scan)

    async def go():
        async with ChatClient(server.base_url, None) as client:
            agent = build(NavGPTOptions(), model="gpt-4", data_dir=DEMO_DATA_DIR, backend=client)
            return await run_episode(agent, episode, scan, max_steps=15)

    with ScriptedChatServer() as server:  # first_move_responder hands NavGPT prompts on
        run = asyncio.run(go())
        bodies = [r.body for r in server.requests if r.body is not None]
    assert run.status == EpisodeStatus.OK and len(run.viewpoints) == MOVES + 1
    assert all(scan.is_edge(a, b) for a, b in zip(run.viewpoints, run.viewpoints[1:], strict=False))
    assert [s.parse_status for s in run.steps] == ["ok"] * (MOVES + 1) and run.steps[-1].action == "stop"
    assert all(len(b["messages"]) == 1 and is_navgpt_prompt(b["messages"][0]["content"]) for b in bodies)
    # The demo house's annotations give each direction its objects.
    assert "Objects in 3m: {'" in bodies[0]["messages"][0]["content"]


def test_mapgpt_run_agent_navgpt_runs_end_to_end(tmp_path) -> None:
    import json

    from typer.testing import CliRunner

    from mapgpt_cli.cli.app import app

    out = tmp_path / "run"
    with ScriptedChatServer() as server:
        args = [
            "run",
            "--agent",
            "navgpt",
            "--split",
            DEMO_SPLIT,
            "--episodes",
            "9001_0,9003_1",
            "--llm",
            "openai:scripted",
        ]
        args += ["--base-url", server.base_url, "--observations", "text", "--out", str(out), "--cache", "off"]
        args += ["--agent-option", "template=gpt35", "--agent-option", "max_iterations=2"]
        result = CliRunner().invoke(app, args, catch_exceptions=False)
        first = server.requests[0].body
    assert result.exit_code == 0, result.output
    lines = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert len(lines) == 2
    for line in lines:
        # Two model calls (max_iterations=2), then the executor's limit stops the episode.
        assert [s["parse_status"] for s in line["steps"]] == ["ok", "ok", "max_iterations"]
        assert line["steps"][0]["action"].startswith("action_maker ")
    assert first is not None and "Never make up a viewpoint ID." in first["messages"][0]["content"]  # the gpt35 variant
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["config"]["agent"] == "navgpt"


def test_the_responder_answers_the_tool_chain_too() -> None:
    episode = load_episodes(DEMO_DATA_DIR, "r2r", DEMO_SPLIT)[1]
    scan = load_scan(DEMO_DATA_DIR, episode.scan)

    async def go():
        async with ChatClient(server.base_url, None) as client:
            options = NavGPTOptions(tool_chain=True, max_iterations=4)
            agent = build(options, model="gpt-4", data_dir=DEMO_DATA_DIR, backend=client)
            return await run_episode(agent, episode, scan, max_steps=15)

    with ScriptedChatServer() as server:
        run = asyncio.run(go())
    assert run.status == EpisodeStatus.OK and len(run.viewpoints) >= 2
    assert all(scan.is_edge(a, b) for a, b in zip(run.viewpoints, run.viewpoints[1:], strict=False))
