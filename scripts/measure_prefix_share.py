"""How much of each MapGPT prompt a provider's prompt cache can reuse from the previous step.

Runs the heuristic agent (deterministic, no model) over the first N episodes of a split, once
with text observations and once with image observations (images counted by rule, 85 tokens
each, never read), and counts with the o200k tokenizer, per step after the first, the tokens
in the prefix shared with the previous step's request, and how many of those OpenAI would
serve from its cache (prompts of 1024 tokens or more, in 128-token blocks).

    python scripts/measure_prefix_share.py --data-dir ../shared/data --split val_unseen --episodes 50
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
from pathlib import Path
from typing import Any

from mapgpt_cli.agent.heuristic import HeuristicBackend
from mapgpt_cli.agent.loop import run_episode
from mapgpt_cli.agent.mapgpt import MapGPTAgent, MapGPTPolicy
from mapgpt_cli.agent.mapgpt_options import MapGPTOptions
from mapgpt_cli.agent.observations import ImageRef
from mapgpt_cli.data.episodes import Episode, load_episodes
from mapgpt_cli.llm.tokens import O200K, cached_tokens_for_prefix, request_token_ids, shared_prefix_tokens
from mapgpt_cli.llm.types import ChatRequest, ChatResponse
from mapgpt_cli.sim.scan import Scan, load_scan


def dry_image(place_id: int, path: Path) -> ImageRef:
    return ImageRef(place_id=place_id, path=Path(path), sha256="", data_uri=f"dry-run:{path}")


class Meter:
    """A chat backend in front of the heuristic one that measures each request against the previous."""

    def __init__(self) -> None:
        self.inner = HeuristicBackend()
        self.previous: list[int] = []
        self.first_step_tokens = 0
        self.later_tokens = 0
        self.later_shared = 0
        self.later_cached = 0
        self.steps = 0

    async def complete(self, request: ChatRequest) -> ChatResponse:
        ids = request_token_ids(request.messages, O200K)
        self.steps += 1
        if self.previous:
            shared = shared_prefix_tokens(ids, self.previous)
            self.later_tokens += len(ids)
            self.later_shared += shared
            self.later_cached += cached_tokens_for_prefix(min(shared, len(ids) - 1))
        else:
            self.first_step_tokens += len(ids)
        self.previous = ids
        return await self.inner.complete(request)


class MeteredAgent:
    name = "mapgpt"

    def __init__(self, agent: MapGPTAgent, meter: Meter) -> None:
        self.agent, self.meter = agent, meter

    def start_episode(self, episode: Episode, scan: Scan) -> MapGPTPolicy:
        self.meter.previous = []  # a new conversation
        return self.agent.start_episode(episode, scan)


def measure(data_dir: Path, episodes: list[Episode], observations: str, max_steps: int) -> dict[str, Any]:
    meter = Meter()
    options = MapGPTOptions(
        observations=observations,
        output="text",
        images_dir=data_dir if observations == "images" else None,  # stands in: no image is read
        image_limit=20 if observations == "images" else None,
    )
    agent = MeteredAgent(MapGPTAgent(options, meter, image_loader=dry_image, data_dir=data_dir, model="gpt-4o"), meter)
    for episode in episodes:
        asyncio.run(run_episode(agent, episode, load_scan(data_dir, episode.scan), max_steps=max_steps))
    total = meter.first_step_tokens + meter.later_tokens
    return {
        "observations": observations,
        "steps": meter.steps,
        "mean_prompt_tokens": total / max(1, meter.steps),
        "shared_share_of_later_steps": meter.later_shared / max(1, meter.later_tokens),
        "shared_share_of_all": meter.later_shared / max(1, total),
        "cacheable_share_of_all": meter.later_cached / max(1, total),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-dir", type=Path, default=Path(os.environ.get("MAPGPT_DATA", "../shared/data")))
    parser.add_argument("--split", default="val_unseen")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--max-steps", type=int, default=15)
    args = parser.parse_args(argv)
    episodes = load_episodes(args.data_dir, "r2r", args.split)[: args.episodes]
    print(f"{len(episodes)} {args.split} episodes, heuristic agent, o200k tokens")
    print(
        f"{'observations':<13}{'steps':>7}{'tokens/step':>13}{'shared (steps 2+)':>19}{'shared (all)':>14}{'cacheable':>11}"
    )
    for observations in ("text", "images"):
        row = measure(args.data_dir, episodes, observations, args.max_steps)
        print(
            f"{row['observations']:<13}{row['steps']:>7}{row['mean_prompt_tokens']:>13.0f}"
            f"{100 * row['shared_share_of_later_steps']:>18.1f}%{100 * row['shared_share_of_all']:>13.1f}%"
            f"{100 * row['cacheable_share_of_all']:>10.1f}%"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
