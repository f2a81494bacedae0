"""The offline walks of the dry-run estimate: the run's agent (its spec's offline hook) answered by a local backend.

Each walk drives the real agent (for MapGPT: map, history, planning, prompt builder) through one episode;
the backend counts every request's tokens with the model's tokenizer and picks the option the
walk takes, so each step's prompt is the one a run would send at that point of that walk.
`route` follows the annotated path, then goes back and explores in turn; `explore` always takes
the unvisited place that opens up most; `backtrack` goes back and forth. An agent whose prompts
are not MapGPT's lettered options answers through its build's `dry_reply` with the same walks.
A step may make several requests (NavGPT's summaries, planner, history): its tokens are summed
and its requests counted.
"""

from __future__ import annotations

import asyncio
import json
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from mapgpt_cli.agent.agent_spec import DryReply, OfferedOption, OfflineAgent, OfflinePolicy
from mapgpt_cli.agent.base import Decision
from mapgpt_cli.agent.grounding import GroundingPolicy
from mapgpt_cli.agent.loop import run_episode
from mapgpt_cli.agent.observations import ImageRef
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.data.objects import visible_objects
from mapgpt_cli.llm.tokens import Tokenizer, cached_tokens_for_prefix, request_token_ids, shared_prefix_tokens
from mapgpt_cli.llm.types import ChatRequest, ChatResponse
from mapgpt_cli.sim.scan import Scan
from mapgpt_cli.sim.simulator import Simulator

WALKS = ("backtrack", "route", "explore")  # slow, expected and fast prompt growth
# A provider caches the prefixes of recent requests, not only the last one: a step's request
# shares its prefix with the same step's request before, with summaries sent in between.
RECENT_PREFIXES = 16


@dataclass(frozen=True)
class StepTokens:
    input_tokens: int
    cached_tokens: int  # the prefix shared with a recent request, as a provider would cache it
    calls: int = 1  # the requests of the step


def dry_image(place_id: int, path: Path) -> ImageRef:
    # Counted by rule (85 tokens at detail low): the file is never opened, and need not exist.
    return ImageRef(place_id=place_id, path=path, sha256="", data_uri=f"dry-run:{path}")


def _moves(prompt_options: Sequence[OfferedOption]) -> list[OfferedOption]:
    return [o for o in prompt_options if not o.is_stop]


def choose_viewpoint(walk: str, moves: Sequence[str], trajectory: list[str], episode: Episode, scan: Scan) -> str:
    """The viewpoint (of `moves`, not empty) the walk goes to next."""
    here = trajectory[-1]
    visited = set(trajectory)
    fresh = [vp for vp in moves if vp not in visited]
    back = [vp for vp in moves if len(trajectory) > 1 and vp == trajectory[-2]]
    if walk == "backtrack":
        return (back or list(moves))[0]
    if walk == "route":
        path = episode.gt_path
        if here in path[:-1]:
            target = path[path.index(here) + 1]
            if target in moves:
                return target
            return min(moves, key=lambda vp: scan.distance(vp, path[-1]))
        # Past the route nothing says where an agent goes: it alternates going back and taking
        # the first unvisited place offered (no preference for places that open up more).
        if back and len(trajectory) % 2 == 0:
            return back[0]
        return (fresh or list(moves))[0]
    # explore: the unvisited place that opens up most places.
    if fresh:
        return max(fresh, key=lambda vp: len(scan.neighbours(vp)))
    return moves[0]


def _choose(walk: str, options: Sequence[OfferedOption], trajectory: list[str], episode: Episode, scan: Scan) -> str:
    """The option label the walk takes; stop only when nothing else is offered."""
    moves = _moves(options)
    if not moves:
        return options[0].label
    target = choose_viewpoint(walk, [str(o.viewpoint) for o in moves], trajectory, episode, scan)
    return next(o for o in moves if o.viewpoint == target).label


class DryBackend:
    """Answers the agent at once with the walk's choice, counting each request's tokens."""

    def __init__(self, tokenizer: Tokenizer, plan: str, dry_reply: DryReply | None = None) -> None:
        self.encoding = tokenizer.encoding
        self.tokens_per_image = tokenizer.image_tokens
        self.plan = plan
        self.dry_reply = dry_reply
        self.walk = "route"
        self.policy: OfflinePolicy | None = None
        self.episode: Episode | None = None
        self.scan: Scan | None = None
        self.steps: list[StepTokens] = []
        self._recent: deque[list[int]] = deque(maxlen=RECENT_PREFIXES)
        self._step = StepTokens(0, 0, 0)

    def start(self, walk: str, scan: Scan) -> None:
        self.walk, self.scan, self.steps = walk, scan, []
        self._recent.clear()
        self._step = StepTokens(0, 0, 0)

    def end_step(self) -> None:
        """Close the step in hand: its requests become one StepTokens (a step that asked nothing adds none)."""
        if self._step.calls:
            self.steps.append(self._step)
        self._step = StepTokens(0, 0, 0)

    def _choose(self, moves: Sequence[str]) -> str:
        assert self.policy is not None and self.scan is not None and self.episode is not None
        return choose_viewpoint(self.walk, moves, self.policy.walked, self.episode, self.scan)

    async def complete(self, request: ChatRequest) -> ChatResponse:
        ids = request_token_ids(request.messages, self.encoding, self.tokens_per_image)
        shared = max((shared_prefix_tokens(ids, earlier) for earlier in self._recent), default=0)
        cached = cached_tokens_for_prefix(min(shared, len(ids) - 1))
        step = self._step
        self._step = StepTokens(step.input_tokens + len(ids), step.cached_tokens + cached, step.calls + 1)
        self._recent.append(ids)
        assert self.policy is not None and self.scan is not None and self.episode is not None
        if self.dry_reply is not None:
            return _response(self.dry_reply(self.policy, request, self._choose), len(ids), request)
        prompt = self.policy.last_prompt
        assert not isinstance(prompt, str) and prompt is not None, (
            "an agent whose prompt has no options answers through its dry_reply"
        )
        if all(o.viewpoint is None for o in prompt.options):  # a grounding prompt: its options are objects
            label = prompt.options[0].label
        else:
            label = _choose(self.walk, prompt.options, self.policy.walked, self.episode, self.scan)
        fields = {"thought": "Dry run.", "distance": "unknown", "new_planning": self.plan, "action": label}
        if request.response_format == "text":
            text = f"Thought: Dry run.\nDistance: unknown\nNew Planning: {self.plan}\nAction: {label}"
        else:
            text = json.dumps(fields)
        return _response(text, len(ids), request)


def _response(text: str, prompt_tokens: int, request: ChatRequest) -> ChatResponse:
    return ChatResponse(
        text=text,
        prompt_tokens=prompt_tokens,
        completion_tokens=None,
        cache_hit=False,
        latency_s=0.0,
        retries=0,
        response_format_used=request.response_format,
        raw={},
    )


class _StepEnds:
    """A policy whose every decide closes the dry backend's step."""

    def __init__(self, policy: OfflinePolicy, backend: DryBackend) -> None:
        self.policy, self.backend = policy, backend

    async def decide(self, sim: Simulator, step: int) -> Decision:
        try:
            return await self.policy.decide(sim, step)
        finally:
            self.backend.end_step()


class DryAgent:
    """The run's agent, with each new policy handed to the dry backend so it can read the options."""

    def __init__(self, agent: OfflineAgent, backend: DryBackend) -> None:
        self.agent = agent
        self.backend = backend
        self.name = agent.name

    def start_episode(self, episode: Episode, scan: Scan) -> _StepEnds:
        policy = self.agent.start_episode(episode, scan)
        self.backend.policy, self.backend.episode = policy, episode
        return _StepEnds(policy, self.backend)


def walk_tokens(
    agent: OfflineAgent, backend: DryBackend, episode: Episode, scan: Scan, walk: str, max_steps: int
) -> list[StepTokens]:
    """Each step's prompt tokens along one walk of one episode (shorter when the walk must stop)."""
    backend.start(walk, scan)
    asyncio.run(run_episode(DryAgent(agent, backend), episode, scan, max_steps=max_steps))
    backend.end_step()
    return list(backend.steps)


def ground_tokens(
    agent: OfflineAgent, backend: DryBackend, episode: Episode, scan: Scan, data_dir: Path
) -> StepTokens | None:
    """The grounding request (--grounding) an episode ends with, asked where its annotated path ends; None: none sent.

    The stop is the route's end, where a successful agent stands; its visible objects make the options.
    """
    policy = agent.start_episode(episode, scan)
    if not isinstance(policy, GroundingPolicy):
        return None
    backend.start("route", scan)
    backend.policy, backend.episode = policy, episode
    end = episode.gt_path[-1] if episode.gt_path else episode.start_viewpoint
    sim = Simulator(scan, end, episode.start_heading_rad)
    asyncio.run(policy.ground(sim, 1, visible_objects(data_dir, episode.scan, end)))
    backend.end_step()
    return backend.steps[-1] if backend.steps else None
