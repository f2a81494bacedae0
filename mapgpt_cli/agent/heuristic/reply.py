"""The heuristic's reply in the prompt's output format, and the chat backend and agent built on it."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from mapgpt_cli.agent.heuristic.heuristic_policy import HeuristicPolicy, PickedOption
from mapgpt_cli.agent.heuristic.prompt_reader import PromptView, read_prompt, view_of
from mapgpt_cli.agent.heuristic.tuning import MODEL_NAME
from mapgpt_cli.agent.mapgpt import MapGPTAgent, MapGPTPolicy
from mapgpt_cli.agent.mapgpt_options import MapGPTOptions
from mapgpt_cli.agent.prompts import Prompt
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.llm.types import ChatRequest, ChatResponse
from mapgpt_cli.sim.scan import Scan

# -- the reply ------------------------------------------------------------------------


def _thought(view: PromptView, policy: HeuristicPolicy, choice: PickedOption) -> str:
    plan = policy.plan
    parts = [f"I am at Place {view.here} after {view.moves} move{'s' if view.moves != 1 else ''}."]
    if policy.reverie:
        target = ", ".join(sorted(plan.target)) or "unknown"
        parts.append(f"The target object is: {target}.")
    else:
        clause = policy.current_clause()
        if clause is not None:
            parts.append(f'The part of the instruction I am on: "{clause.text}".')
    option = choice.option
    chosen = "stop" if option.is_stop else f"{option.direction} to Place {option.place_id}"
    parts.append(f"I choose {option.label} ({chosen}) because {choice.reason}.")
    return " ".join(parts)


def _planning(policy: HeuristicPolicy, choice: PickedOption) -> str:
    plan, state = policy.plan, choice.state
    if choice.option.is_stop:
        text = "Navigation finished."
    elif policy.reverie:
        text = "Explore unvisited places until the target is among the surroundings, then stop."
    else:
        rest = [c.text for c in plan.clauses[state.clause :]]
        text = "Next: " + " -> ".join(rest) + "." if rest else "Reach the end of the route and stop."
    if state.goal is not None:
        text += f" Walking back to Place {state.goal}."
    return f"{text} {state.tag()}"


def reply_for(
    messages: Sequence[Mapping[str, Any]],
    *,
    response_format: str = "text",
    json_schema: Mapping[str, Any] | None = None,
) -> str:
    """The heuristic's reply to one prompt read back from its messages, in the prompt's output format."""
    return reply_to(read_prompt(messages), response_format=response_format, json_schema=json_schema)


def reply_to(view: PromptView, *, response_format: str = "text", json_schema: Mapping[str, Any] | None = None) -> str:
    """The heuristic's reply to what a prompt shows, in the prompt's output format."""
    if not view.options:
        return "Thought: The prompt offers no options.\nAction: A"
    policy = HeuristicPolicy(view)
    choice = policy.decide()
    thought = _thought(view, policy, choice)
    planning = _planning(policy, choice)
    distance = "unknown" if choice.distance_m is None else f"{choice.distance_m:.1f} m"
    if response_format in ("json_schema", "json_object"):
        schema = (json_schema or {}).get("schema", json_schema or {})
        keys = list((schema or {}).get("properties", {})) or ["thought", "new_planning", "action"]
        values = {"thought": thought, "distance": distance, "new_planning": planning, "action": choice.option.label}
        return json.dumps({k: values.get(k, "") for k in keys})
    lines = [f"Thought: {thought}"]
    if view.dataset == "r2r":
        lines.append(f"Distance: {distance}")
    if view.has_planning:
        lines.append(f"New Planning: {planning}")
    lines.append(f"Action: {choice.option.label}")
    return "\n".join(lines)


class HeuristicBackend:
    """A chat backend that answers MapGPT prompts with the heuristic; no network, no tokens.

    With `prompt_of` (the policy's last prompt) it reads that prompt's parts, so any template's
    wording works; without it, or for a prompt without parts, it reads the messages' text back.
    """

    def __init__(self, prompt_of: Callable[[], Prompt | None] | None = None) -> None:
        self.prompt_of = prompt_of

    def _view(self, request: ChatRequest) -> PromptView:
        prompt = self.prompt_of() if self.prompt_of is not None else None
        view = view_of(prompt) if prompt is not None and prompt.messages == request.messages else None
        return view if view is not None else read_prompt(request.messages)

    async def complete(self, request: ChatRequest) -> ChatResponse:
        started = time.perf_counter()
        text = reply_to(self._view(request), response_format=request.response_format, json_schema=request.json_schema)
        return ChatResponse(
            text=text,
            prompt_tokens=None,
            completion_tokens=None,
            cache_hit=False,
            latency_s=time.perf_counter() - started,
            retries=0,
            response_format_used=request.response_format,
            raw={},
        )


class HeuristicAgent(MapGPTAgent):
    """MapGPTAgent answered by the heuristic: each episode's policy reads the parts of the prompts it builds."""

    def start_episode(self, episode: Episode, scan: Scan) -> MapGPTPolicy:
        policy = super().start_episode(episode, scan)
        policy.backend = HeuristicBackend(lambda: policy.last_prompt)
        return policy


def heuristic_agent(data_dir: Path, dataset: str = "r2r", **given: Any) -> HeuristicAgent:
    """The heuristic agent: MapGPT's prompts (text observations and text output unless given) answered by rule."""
    values: dict[str, Any] = {"observations": "text", "output": "text"}
    values.update({k: v for k, v in given.items() if v is not None})
    return HeuristicAgent(
        MapGPTOptions(dataset=dataset, **values), HeuristicBackend(), data_dir=Path(data_dir), model=MODEL_NAME
    )
