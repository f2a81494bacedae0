"""What every agent (calibration baselines, heuristic, MapGPT, plug-ins) hands to the episode loop.

An agent starts one policy per episode; the loop asks the policy for a decision at each step,
walks the simulator along the decision's path, and logs the step record.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.sim.scan import Scan
from mapgpt_cli.sim.simulator import Simulator

# parse_status values: "ok"; "fallback:<reason>" when the reply had no valid action and the
# paper's fallback was taken; "n/a" for agents that use no model; "image_limit" when
# --image-overflow stop ended the episode without asking the model.
PARSE_OK = "ok"
PARSE_NA = "n/a"
PARSE_IMAGE_LIMIT = "image_limit"


@dataclass(frozen=True)
class StepRecord:
    """One decision of one episode, as logged in episodes.jsonl."""

    step: int
    viewpoint: str
    action: str  # chosen option without its label, e.g. "turn left to Place 3" or "stop"
    action_label: str | None = None  # "A", "B", ... when the agent chose among lettered options
    moved_to: tuple[str, ...] = ()  # viewpoints walked this step (several when planning jumps)
    parse_status: str = PARSE_NA
    prompt: dict[str, Any] | None = None  # the prompt's sections by name (images referenced, not embedded)
    raw_reply: str | None = None
    thought: str | None = None
    plan: str | None = None
    prompt_tokens: int | None = None
    completion_tokens: int | None = None
    cached_prompt_tokens: int | None = None  # of prompt_tokens, served from the provider's prompt cache
    cost_usd: float = 0.0
    # Of completion_tokens, a reasoning model's hidden thinking (logged only when reported).
    reasoning_tokens: int | None = None
    latency_s: float = 0.0
    cache_hit: bool | None = None
    retries: int = 0
    error: str | None = None  # an API error that ended the episode
    # The agent's own fields of this step (JSON values): logged as the step's `extra` when not empty, shown by replay.
    extra: dict[str, Any] = field(default_factory=dict)
    # Every model call the step made ({request_sha256, reply[, temperature]}), filled in by the loop: what a fork replays.
    model_calls: tuple[dict[str, Any], ...] = ()
    replayed: bool = False  # a fork's step taken from its parent run's log (no request was sent)


@dataclass(frozen=True)
class Decision:
    """Where to go next: walk `path` (each viewpoint adjacent to the one before), or stop."""

    stop: bool
    path: tuple[str, ...] = ()
    record: StepRecord | None = None
    extra: dict[str, Any] = field(default_factory=dict)


class EpisodePolicy(Protocol):
    async def decide(self, sim: Simulator, step: int) -> Decision: ...


class Agent(Protocol):
    name: str

    def start_episode(self, episode: Episode, scan: Scan) -> EpisodePolicy: ...
