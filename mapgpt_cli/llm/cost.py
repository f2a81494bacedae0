"""What a model call costs, from the server's token usage and the model's price."""

from __future__ import annotations

from mapgpt_cli.llm.models import ModelSpec
from mapgpt_cli.llm.types import ChatResponse

TOKENS_PER_PRICE_UNIT = 1_000_000


def cost_usd(
    spec: ModelSpec, prompt_tokens: int | None, completion_tokens: int | None, cached_prompt_tokens: int | None = None
) -> float:
    """USD for the given token counts; a count the server did not report counts as zero.

    `cached_prompt_tokens` (part of `prompt_tokens`) are billed at the model's cached-input
    rate, or at the full input rate when the model has none.
    """
    prompt = prompt_tokens or 0
    completion = completion_tokens or 0
    cached = cached_prompt_tokens or 0
    if prompt < 0 or completion < 0 or cached < 0:
        raise ValueError("token counts cannot be negative")
    if cached > prompt:
        raise ValueError(f"cached prompt tokens ({cached}) cannot exceed prompt tokens ({prompt})")
    cached_rate = spec.input_per_1m_usd if spec.cached_input_per_1m_usd is None else spec.cached_input_per_1m_usd
    return (
        (prompt - cached) * spec.input_per_1m_usd + cached * cached_rate + completion * spec.output_per_1m_usd
    ) / TOKENS_PER_PRICE_UNIT


def billed_output_tokens(completion_tokens: int | None, reasoning_tokens: int | None) -> int:
    """Output tokens to bill: OpenAI counts reasoning tokens inside completion_tokens; a server whose
    reasoning count exceeds its completion count reports them beside it, and both are output."""
    completion, reasoning = completion_tokens or 0, reasoning_tokens or 0
    return completion if reasoning <= completion else completion + reasoning


def response_cost_usd(spec: ModelSpec, response: ChatResponse, *, count_cache_hits: bool = False) -> float:
    """USD spent on one response: a cache hit costs nothing unless `count_cache_hits` (the cost of recording it)."""
    if response.cache_hit and not count_cache_hits:
        return 0.0
    output = billed_output_tokens(response.completion_tokens, response.reasoning_tokens)
    return cost_usd(spec, response.prompt_tokens, output, response.cached_prompt_tokens)
