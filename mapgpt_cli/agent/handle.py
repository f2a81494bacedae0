"""What building an agent hands the run: the agent, how to release what it holds, and its counters.

A module of its own so that factory.py (which picks the agent) and llm_setup.py (which wires a
model agent) both depend on it and not on each other.
"""

from __future__ import annotations

from collections.abc import Callable, Coroutine
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from mapgpt_cli.agent.base import Agent

if TYPE_CHECKING:  # the model stack loads only when a model agent is built
    from mapgpt_cli.llm.batching import LockstepBackend
    from mapgpt_cli.llm.ratelimit import RateLimiter


def _no_stats() -> dict[str, Any]:
    return {}


@dataclass(frozen=True)
class AgentHandle:
    """An agent, how to release what it holds (an HTTP client, a cache), and its counters."""

    agent: Agent
    aclose: Callable[[], Coroutine[Any, Any, None]] | None = None
    stats: Callable[[], dict[str, Any]] = field(default=_no_stats)
    tracker: LockstepBackend | None = None  # a Batch API backend: the runner tells it how many episodes are live
    model: str | None = None  # the model name sent to the server (a pinned snapshot for the aliases)
    # Where the client's request parameters ended (llm/params.RequestShape.to_json): for the manifest.
    request_shape: Callable[[], dict[str, Any]] = field(default=_no_stats)
    # Requests waiting for their answer now and the oldest one's wait in seconds, for a progress display.
    pending: Callable[[], tuple[int, float]] | None = None
    rate_limiter: RateLimiter | None = None  # the model client's, so a progress display can show its holds
