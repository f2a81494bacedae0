"""The retry policy the Chat Completions and Batch API clients share.

A failure worth retrying is raised as TransientError; the wait before the next attempt is the
server's Retry-After when it gave one, else exponential backoff with "equal jitter" (half fixed,
half random); attempts stop at a count or when the next wait would pass a total time budget.
A RateLimited (the Chat Completions client's 429) is retried without a wait of its own: the
client's rate limiter holds the next attempt back instead.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass

from tenacity import AsyncRetrying, RetryCallState, retry_if_exception_type


class TransientError(Exception):
    """A failure worth retrying, with the wait the server asked for (Retry-After) when it named one."""

    def __init__(
        self, reason: str, retry_after_s: float | None = None, *, connect: bool = False, maybe_done: bool = False
    ) -> None:
        super().__init__(reason)
        self.reason = reason
        self.retry_after_s = retry_after_s
        self.connect = connect  # no connection could be made at all (refused, unknown host)
        self.maybe_done = maybe_done  # the server may have acted on the request before the answer was lost


class RateLimited(TransientError):
    """A 429: sent again at once, since the rate limiter holds the next attempt back for the wait the server asked."""


@dataclass(frozen=True)
class Backoff:
    """How long to wait before attempt n + 1 (seconds)."""

    base_s: float = 1.0
    max_s: float = 30.0

    def wait_s(self, attempt: int, retry_after_s: float | None = None) -> float:
        """The wait after failed attempt `attempt` (1-based); Retry-After wins, plus a little jitter."""
        if retry_after_s is not None:
            # The jitter keeps many waiting tasks from returning in the same instant.
            return float(retry_after_s) + random.uniform(0.0, self.base_s)
        ceiling = min(self.max_s, self.base_s * 2.0 ** (attempt - 1))
        return float(ceiling / 2 + random.uniform(0.0, ceiling / 2))


def failure(state: RetryCallState) -> BaseException | None:
    """The exception the attempt behind `state` raised, if any."""
    return state.outcome.exception() if state.outcome is not None else None


def budget_spent(state: RetryCallState, max_attempts: int, max_retry_time_s: float) -> bool:
    """True when no attempt is left, or the next wait would pass the total time budget."""
    if state.attempt_number >= max_attempts:
        return True
    upcoming = float(getattr(state, "upcoming_sleep", 0.0) or 0.0)
    return (state.seconds_since_start or 0.0) + upcoming > max_retry_time_s


def retrying(
    backoff: Backoff, stop: Callable[[RetryCallState], bool], before_sleep: Callable[[RetryCallState], None]
) -> AsyncRetrying:
    """`async for attempt in retrying(...)`: retries TransientError only, re-raising the last one."""

    def wait(state: RetryCallState) -> float:
        exc = failure(state)
        if isinstance(exc, RateLimited):
            return 0.0
        return backoff.wait_s(state.attempt_number, exc.retry_after_s if isinstance(exc, TransientError) else None)

    return AsyncRetrying(
        stop=stop, wait=wait, retry=retry_if_exception_type(TransientError), before_sleep=before_sleep, reraise=True
    )
