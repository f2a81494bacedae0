"""How real servers refuse what they do not take, for the scripted Chat Completions server.

Each profile answers a request body with the refusal a real server gives (status, error body),
or None to let it through: OpenAI's reasoning models (gpt-5.x, o-series) refuse `max_tokens` and a
temperature other than 1 with HTTP 400; llama-cpp-python's server refuses `json_schema` with a
500 whose message is its validation error; llama.cpp's `llama-server` without a vision projector
refuses images with a 500; llama-cpp-python started with `--chat_format gemma` drops the system
message without a word (its usage shows it). The wording of each body is what those servers send.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

# (status, message, param, code)
Refusal = tuple[int, str, str | None, str | None]

OPENAI_MAX_TOKENS_REFUSAL = (
    "Unsupported parameter: 'max_tokens' is not supported with this model. Use 'max_completion_tokens' instead."
)
OPENAI_TEMPERATURE_REFUSAL = "Unsupported value: 'temperature' does not support {value:g} with this model. Only the default (1) value is supported."
LLAMA_CPP_PYTHON_JSON_SCHEMA_REFUSAL = (
    "[{'type': 'literal_error', 'loc': ('body', 'response_format', 'type'), "
    "'msg': \"Input should be 'text' or 'json_object'\", 'input': 'json_schema', "
    "'ctx': {'expected': \"'text' or 'json_object'\"}}]"
)
LLAMA_SERVER_IMAGE_REFUSAL = (
    "image input is not supported - hint: if this is unexpected, you may need to provide the mmproj"
)
UNSUPPORTED_PARAMETER = "Unsupported parameter: '{name}' is not supported with this model."
# Hidden thinking tokens per visible reply token, by reasoning effort (a made-up but monotone rule).
THINKING_PER_VISIBLE_TOKEN = {"minimal": 1, "low": 2, "medium": 3, "high": 6}


def _has_images(body: Mapping[str, Any]) -> bool:
    for message in body.get("messages") or ():
        content = message.get("content") if isinstance(message, Mapping) else None
        if isinstance(content, list) and any(isinstance(p, Mapping) and p.get("type") == "image_url" for p in content):
            return True
    return False


@dataclass(frozen=True)
class ServerProfile:
    """What a server refuses; the default profile refuses nothing."""

    reasoning_model: bool = False  # OpenAI's gpt-5.x / o-series: max_tokens and temperature != 1 refused
    json_schema_500: bool = False  # llama-cpp-python: response_format json_schema refused with a 500
    images_500: bool = False  # llama-server without --mmproj: image parts refused with a 500
    refused_parameters: tuple[str, ...] = field(default=())  # any body key refused with a 400 (no rung left)
    # llama-cpp-python with --chat_format gemma: the chat format has no system role, so the model
    # never reads the system message (and usage does not count it), with no error.
    drops_system: bool = False

    def read_by_model(self, body: Mapping[str, Any]) -> Mapping[str, Any]:
        """The request as the model reads it: without its system messages where the chat format drops them."""
        if not self.drops_system:
            return body
        kept = [m for m in body.get("messages") or () if not (isinstance(m, Mapping) and m.get("role") == "system")]
        return {**body, "messages": kept}

    def refusal(self, body: Mapping[str, Any]) -> Refusal | None:
        """The refusal this server answers `body` with, or None."""
        for name in self.refused_parameters:
            if name in body:
                return 400, UNSUPPORTED_PARAMETER.format(name=name), name, "unsupported_parameter"
        if self.images_500 and _has_images(body):
            return 500, LLAMA_SERVER_IMAGE_REFUSAL, None, None
        fmt = body.get("response_format")
        if self.json_schema_500 and isinstance(fmt, Mapping) and fmt.get("type") == "json_schema":
            return 500, LLAMA_CPP_PYTHON_JSON_SCHEMA_REFUSAL, None, None
        if self.reasoning_model:
            if "max_tokens" in body:
                return 400, OPENAI_MAX_TOKENS_REFUSAL, "max_tokens", "unsupported_parameter"
            temperature = body.get("temperature")
            if isinstance(temperature, int | float) and temperature != 1:
                return 400, OPENAI_TEMPERATURE_REFUSAL.format(value=temperature), "temperature", "unsupported_value"
        return None

    def reasoning_usage(self, visible_tokens: int, body: Mapping[str, Any]) -> dict[str, Any]:
        """`usage` fields a reasoning model adds: it thinks before it writes, and counts both as completion."""
        if not self.reasoning_model:
            return {}
        effort = str(body.get("reasoning_effort") or "medium")
        thinking = THINKING_PER_VISIBLE_TOKEN.get(effort, 3) * max(1, visible_tokens)
        return {
            "completion_tokens": visible_tokens + thinking,
            "completion_tokens_details": {"reasoning_tokens": thinking},
        }
