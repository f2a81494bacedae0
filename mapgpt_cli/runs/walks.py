"""The offline walks of the dry-run estimate: the run's agent (its spec's offline hook) answered by a local backend.

Each walk drives the real agent (for MapGPT: map, history, planning, prompt builder) through one episode;
the backend counts every request's tokens with the model's tokenizer and picks the option the
walk takes, so each step's prompt is the one a run would send at that point of that walk.
`route` follows the annotated path, then goes back and explores in turn; `explore` always takes
the unvisited place that opens up most; `backtrack` goes back and forth.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from mapgpt_cli.agent.agent_spec import OfflineAgent, OfflinePolicy
from mapgpt_cli.agent.loop import run_episode
from mapgpt_cli.agent.observations import ImageRef
from mapgpt_cli.agent.prompts import ActionOption
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.llm.tokens import Tokenizer, cached_tokens_for_prefix, request_token_ids, shared_prefix_tokens
from mapgpt_cli.llm.types import ChatRequest, ChatResponse
from mapgpt_cli.sim.scan import Scan

WALKS = ("backtrack", "route", "explore")  # slow, expected and fast prompt growth


@dataclass(frozen=True)
class StepTokens:
    input_tokens: int
    cached_tokens: int  # the prefix shared with the previous step, as a provider would cache it


def dry_image(place_id: int, path: Path) -> ImageRef:
    # Counted by rule (85 tokens at detail low): the file is never opened, and need not exist.
    return ImageRef(place_id=place_id, path=path, sha256="", data_uri=f"dry-run:{path}")


def _moves(prompt_options: Sequence[ActionOption]) -> list[ActionOption]:
    return [o for o in prompt_options if not o.is_stop]


def _choose(walk: str, options: Sequence[ActionOption], trajectory: list[str], episode: Episode, scan: Scan) -> str:
    """The option label the walk takes; stop only when nothing else is offered."""
    moves = _moves(options)
    if not moves:
        return options[0].label
    here = trajectory[-1]
    visited = set(trajectory)
    fresh = [o for o in moves if o.viewpoint not in visited]
    back = [o for o in moves if len(trajectory) > 1 and o.viewpoint == trajectory[-2]]
    if walk == "backtrack":
        return (back or moves)[0].label
    if walk == "route":
        path = episode.gt_path
        if here in path[:-1]:
            target = path[path.index(here) + 1]
            on_route = [o for o in moves if o.viewpoint == target]
            if on_route:
                return on_route[0].label
            return min(moves, key=lambda o: scan.distance(str(o.viewpoint), path[-1])).label
        # Past the route nothing says where an agent goes: it alternates going back and taking
        # the first unvisited place offered (no preference for places that open up more).
        if back and len(trajectory) % 2 == 0:
            return back[0].label
        return (fresh or moves)[0].label
    # explore: the unvisited place that opens up most places.
    if fresh:
        return max(fresh, key=lambda o: len(scan.neighbours(str(o.viewpoint)))).label
    return moves[0].label


class DryBackend:
    """Answers the agent at once with the walk's choice, counting each request's tokens."""

    def __init__(self, tokenizer: Tokenizer, plan: str) -> None:
        self.encoding = tokenizer.encoding
        self.tokens_per_image = tokenizer.image_tokens
        self.plan = plan
        self.walk = "route"
        self.policy: OfflinePolicy | None = None
        self.episode: Episode | None = None
        self.scan: Scan | None = None
        self.steps: list[StepTokens] = []
        self._previous: list[int] = []

    def start(self, walk: str, scan: Scan) -> None:
        self.walk, self.scan, self.steps, self._previous = walk, scan, [], []

    async def complete(self, request: ChatRequest) -> ChatResponse:
        ids = request_token_ids(request.messages, self.encoding, self.tokens_per_image)
        shared = shared_prefix_tokens(ids, self._previous) if self._previous else 0
        self.steps.append(StepTokens(len(ids), cached_tokens_for_prefix(min(shared, len(ids) - 1))))
        self._previous = ids
        assert self.policy is not None and self.policy.last_prompt is not None
        assert self.scan is not None and self.episode is not None
        prompt = self.policy.last_prompt
        label = _choose(self.walk, prompt.options, self.policy.walked, self.episode, self.scan)
        fields = {"thought": "Dry run.", "distance": "unknown", "new_planning": self.plan, "action": label}
        if request.response_format == "text":
            text = f"Thought: Dry run.\nDistance: unknown\nNew Planning: {self.plan}\nAction: {label}"
        else:
            text = json.dumps(fields)
        return ChatResponse(
            text=text,
            prompt_tokens=len(ids),
            completion_tokens=None,
            cache_hit=False,
            latency_s=0.0,
            retries=0,
            response_format_used=request.response_format,
            raw={},
        )


class DryAgent:
    """The run's agent, with each new policy handed to the dry backend so it can read the options."""

    def __init__(self, agent: OfflineAgent, backend: DryBackend) -> None:
        self.agent = agent
        self.backend = backend
        self.name = agent.name

    def start_episode(self, episode: Episode, scan: Scan) -> OfflinePolicy:
        policy = self.agent.start_episode(episode, scan)
        self.backend.policy, self.backend.episode = policy, episode
        return policy


def walk_tokens(
    agent: OfflineAgent, backend: DryBackend, episode: Episode, scan: Scan, walk: str, max_steps: int
) -> list[StepTokens]:
    """Each step's prompt tokens along one walk of one episode (shorter when the walk must stop)."""
    backend.start(walk, scan)
    asyncio.run(run_episode(DryAgent(agent, backend), episode, scan, max_steps=max_steps))
    return list(backend.steps)
