"""Run directories for the replay tests, written by the real runner with real or scripted agents."""

from __future__ import annotations

import asyncio
import re
from pathlib import Path
from typing import Any

from mapgpt_cli.agent.baselines import OracleAgent, RandomAgent
from mapgpt_cli.agent.mapgpt import MapGPTAgent
from mapgpt_cli.agent.mapgpt_options import MapGPTOptions
from mapgpt_cli.data.episodes import Episode, load_episodes
from mapgpt_cli.llm import ChatRequest, ChatResponse
from mapgpt_cli.runs.manifest import build_manifest
from mapgpt_cli.runs.runner import run_episodes
from mapgpt_cli.runs.store import RunStore
from mapgpt_cli.sim.scan import load_scan

_OPTION = re.compile(r"^([A-Z]+)\. (.*)$", re.M)
_PLACE = re.compile(r"to Place (\d+)")


class GreedyBackend:
    """A stand-in model: picks the option whose place is nearest the goal, stops on it.

    It peeks at the policy's map to turn place ids into viewpoints (a test may, a model may
    not). At `garbled_step` it answers without an action, so the parser's fallback is taken.
    """

    def __init__(self, data_dir: Path, garbled_step: int | None = None) -> None:
        self.data_dir = data_dir
        self.garbled_step = garbled_step
        self.policy: Any = None
        self.calls = 0

    async def complete(self, request: ChatRequest) -> ChatResponse:
        policy = self.policy
        content = request.messages[-1]["content"]
        text = content if isinstance(content, str) else content[-1]["text"]
        options = _OPTION.findall(text[text.index("Action options") :])
        step = int(re.search(r"Action options \(step (\d+)\)", text).group(1))
        scan = load_scan(self.data_dir, policy.episode.scan)
        goal = policy.episode.goal_viewpoints or (policy.episode.goal_viewpoint,)

        def to_goal(viewpoint: str) -> float:
            return min(scan.distance(viewpoint, g) for g in goal)

        here = policy.topo_map.current_viewpoint
        best_label, best = None, to_goal(here)
        for label, option in options:
            match = _PLACE.search(option)
            if match:
                d = to_goal(policy.topo_map.viewpoint_of(int(match.group(1))))
                if d < best:
                    best_label, best = label, d
        stop = next((label for label, option in options if option == "stop"), None)
        label = best_label or stop or options[-1][0]
        self.calls += 1
        if step == self.garbled_step:
            reply = "Thought: I am not sure where to go.\nI will think about it."
        else:
            reply = (
                f"Thought: option {label} gets closer.\nNew Planning: head for the goal, step {step}.\nAction: {label}"
            )
        return ChatResponse(
            text=reply,
            prompt_tokens=len(text) // 4,
            completion_tokens=20 + step,
            cache_hit=step % 2 == 1,
            latency_s=0.25 + step / 100,
            retries=0,
            response_format_used="text",
            raw={},
        )


class RecordingMapGPT(MapGPTAgent):
    """MapGPTAgent that hands each new policy to its backend (one episode at a time)."""

    def start_episode(self, episode: Episode, scan):
        policy = super().start_episode(episode, scan)
        self.backend.policy = policy
        return policy


def write_run(
    out: Path,
    data_dir: Path,
    *,
    dataset: str,
    split: str,
    ids: list[str],
    agent: str,
    garbled_step: int | None = None,
    map_mode: str = "topological",
) -> Path:
    """Run `agent` (oracle, random or mapgpt with the greedy backend) on some episodes into `out`."""
    by_id = {ep.instr_id: ep for ep in load_episodes(data_dir, dataset, split)}
    episodes = [by_id[i] for i in ids]
    if agent == "oracle":
        runner_agent: Any = OracleAgent()
    elif agent == "random":
        runner_agent = RandomAgent(seed=0)
    else:
        options = MapGPTOptions(dataset=dataset, observations="text", map_mode=map_mode)
        runner_agent = RecordingMapGPT(options, GreedyBackend(data_dir, garbled_step), data_dir=data_dir, model="gpt-4")
    config = {"dataset": dataset, "split": split, "subset_seed": 0, "max_steps": 15, "llm": agent}
    manifest = build_manifest(config, {"limit": None, "episodes": ids, "count": len(ids)}, data_dir, {})
    store = RunStore.open(out, manifest)
    try:
        asyncio.run(run_episodes(runner_agent, episodes, store, data_dir=data_dir, max_concurrency=1))
    finally:
        store.close()
    return out
