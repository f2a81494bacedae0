"""The heuristic's reply in the prompt's output format, and the chat backend and agent built on it."""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mapgpt_cli.agent.heuristic.heuristic_policy import HeuristicPolicy, PickedOption
from mapgpt_cli.agent.heuristic.prompt_reader import PromptView, read_prompt
from mapgpt_cli.agent.heuristic.tuning import MODEL_NAME
from mapgpt_cli.agent.mapgpt import MapGPTAgent, MapGPTConfig
from mapgpt_cli.llm.types import ChatRequest, ChatResponse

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
    """The heuristic's reply to one prompt, in the prompt's output format."""
    view = read_prompt(messages)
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
    """A chat backend that answers MapGPT prompts with the heuristic; no network, no tokens."""

    async def complete(self, request: ChatRequest) -> ChatResponse:
        started = time.perf_counter()
        text = reply_for(request.messages, response_format=request.response_format, json_schema=request.json_schema)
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


def heuristic_agent(data_dir: Path, dataset: str, **prompt_overrides: Any) -> MapGPTAgent:
    """MapGPTAgent on the heuristic backend: text observations and text output unless overridden."""
    values: dict[str, Any] = {"observations": "text", "output": "text"}
    values.update({k: v for k, v in prompt_overrides.items() if v is not None})
    config = MapGPTConfig(model=MODEL_NAME, data_dir=Path(data_dir), dataset=dataset, **values)
    return MapGPTAgent(config, HeuristicBackend())
