"""What a scripted Chat Completions server answers: responders and the usage it reports.

A responder maps the request's JSON body to the reply text; `first_move_responder` is a
GPT-style policy that picks the first way forward among the prompt's action options (and answers
NavGPT's ReAct prompts through testing/navgpt_responder.py).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from typing import Any

# Re-exported by the testing face: scripts and tests read a prompt's options as the scripted server does.
from mapgpt_cli.agent.action_options import parse_action_options as parse_action_options
from mapgpt_cli.llm.messages import message_text
from mapgpt_cli.testing.navgpt_responder import is_navgpt_prompt, navgpt_reply

CHARS_PER_TOKEN = 4
TOKENS_PER_MESSAGE = 4
TOKENS_PER_IMAGE = 85

Responder = Callable[[dict[str, Any]], str]


class ScriptedHTTPError(Exception):
    """Raise from a responder to answer with an OpenAI-style error body."""

    def __init__(
        self, status: int, message: str, *, param: str | None = None, headers: Mapping[str, str] | None = None
    ) -> None:
        super().__init__(message)
        self.status = status
        self.message = message
        self.param = param
        self.headers = dict(headers or {})


def estimate_usage(request_json: Mapping[str, Any], reply: str) -> tuple[int, int]:
    """(prompt_tokens, completion_tokens) estimated from text length, a flat count per image."""
    prompt = 0
    for message in request_json.get("messages", []) or []:
        if not isinstance(message, dict):
            continue
        prompt += TOKENS_PER_MESSAGE + math.ceil(len(message_text(message.get("content"))) / CHARS_PER_TOKEN)
        content = message.get("content")
        if isinstance(content, list):
            prompt += TOKENS_PER_IMAGE * sum(1 for p in content if isinstance(p, dict) and p.get("type") == "image_url")
    return prompt, max(1, math.ceil(len(reply) / CHARS_PER_TOKEN))


def _fill_schema(schema: Mapping[str, Any], action: str, thought: str) -> dict[str, Any]:
    reply: dict[str, Any] = {}
    for name, prop in (schema.get("properties") or {}).items():
        kind = prop.get("type") if isinstance(prop, dict) else None
        lowered = name.lower()
        if "action" in lowered:
            reply[name] = action
        elif kind in ("number", "integer"):
            reply[name] = 0
        elif kind == "boolean":
            reply[name] = False
        elif "plan" in lowered:
            reply[name] = "Explore the nearest unvisited place."
        else:
            reply[name] = thought
    return reply


def first_move_responder(request_json: dict[str, Any]) -> str:
    """Pick the first non-stop action option of the prompt (stop when it is the only one).

    A NavGPT prompt (ReAct, no lettered options) gets navgpt_responder's answer instead.
    """
    messages = [m for m in request_json.get("messages", []) if isinstance(m, dict)]
    user_texts = [message_text(m.get("content")) for m in reversed(messages) if m.get("role") == "user"]
    if user_texts and is_navgpt_prompt(user_texts[0]) and not parse_action_options(user_texts[0]):
        return navgpt_reply(user_texts[0])
    other_texts = [message_text(m.get("content")) for m in reversed(messages) if m.get("role") != "user"]
    options: list[tuple[str, str]] = []
    for text in user_texts + other_texts:  # the last user message first
        options = parse_action_options(text)
        if options:
            break
    moves = [o for o in options if not o[1].lower().startswith("stop")]
    chosen = moves[0] if moves else (options[0] if options else None)
    action = chosen[0] if chosen else "stop"
    thought = f"Scripted reply: option {action} is the first way forward." if moves else "Scripted reply: stopping."
    fmt = request_json.get("response_format")
    fmt_type = fmt.get("type") if isinstance(fmt, dict) else None
    if fmt_type == "json_schema" and isinstance(fmt, dict):
        wrapper = fmt.get("json_schema") or {}
        schema = wrapper.get("schema", wrapper) if isinstance(wrapper, dict) else {}
        return json.dumps(_fill_schema(schema, action, thought))
    if fmt_type == "json_object":
        return json.dumps(
            {"thought": thought, "new_planning": "Explore the nearest unvisited place.", "action": action}
        )
    return f"Thought: {thought}\nNew Planning: Explore the nearest unvisited place.\nAction: {action}"


GROUNDING_HEADER = "Candidate objects:"  # agent/grounding_prompt.py's list of lettered objects


def grounding_options(text: str) -> list[tuple[str, str]]:
    """(label, text) of the lettered objects of a grounding prompt's user text; empty for any other prompt."""
    lines = text.splitlines()
    if GROUNDING_HEADER not in lines:
        return []
    options = []
    for line in lines[lines.index(GROUNDING_HEADER) + 1 :]:
        label, dot, rest = line.partition(". ")
        if not dot or not label.isalpha() or not label.isupper() or len(label) > 2:
            break
        options.append((label, rest))
    return options


def _instruction(text: str) -> str:
    return next((line.partition(":")[2] for line in text.splitlines() if line.startswith("Instruction:")), "")


def _reply(request_json: Mapping[str, Any], action: str, thought: str) -> str:
    """A reply naming `action` in the request's format (a JSON schema's fields, or MapGPT's text)."""
    fmt = request_json.get("response_format")
    if isinstance(fmt, dict) and fmt.get("type") == "json_schema":
        wrapper = fmt.get("json_schema") or {}
        schema = wrapper.get("schema", wrapper) if isinstance(wrapper, dict) else {}
        return json.dumps(_fill_schema(schema, action, thought))
    return f"Thought: {thought}\nAction: {action}"


def stop_and_ground_responder(request_json: dict[str, Any]) -> str:
    """Stop as soon as stopping is offered (else the first way forward); then ground by the instruction's words.

    A grounding prompt (agent/grounding_prompt.py) is answered with the first object whose name
    shares a word with the instruction, else option A: a REVERIE run with --grounding ends every
    episode with a predObjId.
    """
    messages = [m for m in request_json.get("messages", []) if isinstance(m, dict)]
    user = next((message_text(m.get("content")) for m in reversed(messages) if m.get("role") == "user"), "")
    objects = grounding_options(user)
    if objects:
        words = set(_instruction(user).lower().replace(".", " ").replace(",", " ").split())
        # The option text is "<direction> to <name>": the name follows the direction's " to ".
        named = [(label, text.partition(" to ")[2] or text) for label, text in objects]
        label = next((lb for lb, name in named if words & set(name.lower().split())), objects[0][0])
        return _reply(request_json, label, f"Scripted grounding: option {label} matches the instruction.")
    options = parse_action_options(user)
    stop = next((label for label, text in options if text.lower().startswith("stop")), None)
    if stop is not None:
        return _reply(request_json, stop, "Scripted reply: stopping here.")
    return first_move_responder(request_json)
