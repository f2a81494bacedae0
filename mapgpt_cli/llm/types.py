"""The records of one Chat Completions call: the request, the response, a client's counters.

Shared by the client, the cache, cost accounting and every chat backend (the heuristic agent's
included); importing them costs no HTTP stack.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

# Most to least structured; a rejected level falls back to the next one.
RESPONSE_FORMATS = ("json_schema", "json_object", "text")
# What OpenAI's reasoning models take as `reasoning_effort`.
REASONING_EFFORTS = ("minimal", "low", "medium", "high")


@dataclass(frozen=True)
class ChatRequest:
    """One Chat Completions call; `messages` are OpenAI message dicts (images as data-URI parts)."""

    model: str
    messages: tuple[Any, ...]
    temperature: float = 0.0
    max_tokens: int | None = None
    response_format: str = "text"  # "text" | "json_schema" | "json_object"
    json_schema: dict[str, Any] | None = None  # the reply's JSON Schema, or a full {"name", "schema", "strict"} object
    reasoning_effort: str | None = None  # a reasoning model's effort (minimal, low, medium, high); None = not sent

    def __post_init__(self) -> None:
        if not isinstance(self.messages, tuple):
            object.__setattr__(self, "messages", tuple(self.messages))
        if self.response_format not in RESPONSE_FORMATS:
            raise ValueError(f"response_format must be one of {RESPONSE_FORMATS}, not {self.response_format!r}")
        if self.response_format == "json_schema" and not self.json_schema:
            raise ValueError("response_format json_schema needs a json_schema")
        if self.max_tokens is not None and self.max_tokens <= 0:
            raise ValueError("max_tokens must be positive")
        if self.reasoning_effort is not None and self.reasoning_effort not in REASONING_EFFORTS:
            raise ValueError(f"reasoning_effort must be one of {REASONING_EFFORTS}, not {self.reasoning_effort!r}")


@dataclass(frozen=True)
class ChatResponse:
    text: str
    prompt_tokens: int | None
    completion_tokens: int | None
    cache_hit: bool
    latency_s: float  # wall time of complete(), retries and backoff included
    retries: int  # HTTP attempts beyond the first (format fallbacks not counted)
    response_format_used: str
    raw: dict[str, Any]
    finish_reason: str | None = None
    cached_prompt_tokens: int | None = None  # usage.prompt_tokens_details.cached_tokens, when reported
    # usage.completion_tokens_details.reasoning_tokens, when reported; OpenAI counts them inside completion_tokens.
    reasoning_tokens: int | None = None


@dataclass
class ClientStats:
    """Counters over a client's lifetime."""

    http_calls: int = 0
    cache_hits: int = 0
    retries: int = 0
    fallbacks_response_format: int = 0
    errors: int = 0  # complete() calls that raised
    rate_limited: int = 0  # 429 answers
    rate_limit_wait_s: float = 0.0  # seconds requests were held back by a rate limit (pacing and 429s; not overlapping)
    prompt_tokens: int = 0  # as reported by the server, cache hits excluded
    completion_tokens: int = 0
    cached_prompt_tokens: int = 0  # of prompt_tokens, served from the provider's prompt cache
    reasoning_tokens: int = 0  # of completion_tokens, a reasoning model's hidden thinking
    refused_requests: int = 0  # answered by a refusal of a request parameter, then sent again adapted
    parameter_adaptations: int = 0  # steps down a parameter's ladder (response_format ones counted above too)
