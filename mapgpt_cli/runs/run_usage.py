"""What a model run used, read from its summary.json: cost, tokens, requests, cache hits, retries, wall time.

Cost, tokens, retries and parse fallbacks are the `run` block's totals over the run's episodes;
requests and cache hits are the client's counters (`run.llm`) of the session that wrote the
summary, as is the wall time. Reasoning tokens appear once the client reports them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any


@dataclass(frozen=True)
class RunUsage:
    """A model run's bill and effort, as its closing lines and `mapgpt score RUN` show them."""

    cost_usd: float
    prompt_tokens: int
    cached_prompt_tokens: int
    completion_tokens: int
    requests: int  # HTTP calls the client made (retries included)
    cache_hits: int  # replies served from the response cache
    retries: int
    parse_fallbacks: int  # steps whose reply had no readable action
    wall_time_s: float | None = None  # None for runs recorded before it was measured
    reasoning_tokens: int | None = None  # of completion_tokens, where the server reports them

    def as_dict(self) -> dict[str, Any]:
        """The JSON object `mapgpt score --format json` gives as `usage` (reasoning only when known)."""
        data = asdict(self)
        if self.reasoning_tokens is None:
            data.pop("reasoning_tokens")
        return data


def _int(value: Any) -> int:
    return int(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else 0


def _reasoning(*blocks: Mapping[str, Any]) -> int | None:
    for block in blocks:
        for key in ("reasoning_tokens", "reasoning"):
            value = block.get(key)
            # Every model run counts them; only a reasoning model's count is more than 0.
            if isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0:
                return int(value)
    return None


def run_usage(summary: Mapping[str, Any] | None) -> RunUsage | None:
    """The usage a summary records; None for runs without a model (no client counters) or without a summary."""
    run = (summary or {}).get("run")
    if not isinstance(run, Mapping) or not isinstance(run.get("llm"), Mapping):
        return None
    llm: Mapping[str, Any] = run["llm"]
    wall = run.get("wall_time_s")
    return RunUsage(
        cost_usd=float(run.get("cost_usd") or 0.0),
        prompt_tokens=_int(run.get("prompt_tokens")),
        cached_prompt_tokens=_int(run.get("cached_prompt_tokens")),
        completion_tokens=_int(run.get("completion_tokens")),
        requests=_int(llm.get("http_calls")),
        cache_hits=_int(llm.get("cache_hits")),
        retries=_int(run.get("retries")),
        parse_fallbacks=_int(run.get("parse_fallbacks")),
        wall_time_s=float(wall) if isinstance(wall, (int, float)) and not isinstance(wall, bool) else None,
        reasoning_tokens=_reasoning(run, llm),
    )
