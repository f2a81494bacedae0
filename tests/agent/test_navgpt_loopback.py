"""NavGPT on the demo house through the real Chat Completions client and the loopback server."""

from __future__ import annotations

import asyncio

from mapgpt_cli.agent.loop import STATUS_OK, run_episode
from mapgpt_cli.agent.navgpt.options import NavGPTOptions
from mapgpt_cli.agent.navgpt.policy import build
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.data.paths import DEMO_DATA_DIR, DEMO_SPLIT
from mapgpt_cli.llm.client import ChatClient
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
    assert run.status == STATUS_OK and len(run.viewpoints) == MOVES + 1
    assert all(scan.is_edge(a, b) for a, b in zip(run.viewpoints, run.viewpoints[1:], strict=False))
    assert [s.parse_status for s in run.steps] == ["ok"] * (MOVES + 1) and run.steps[-1].action == "stop"
    assert all(len(b["messages"]) == 1 and is_navgpt_prompt(b["messages"][0]["content"]) for b in bodies)
    # The demo house's annotations give each direction its objects.
    assert "Objects in 3m: {'" in bodies[0]["messages"][0]["content"]
