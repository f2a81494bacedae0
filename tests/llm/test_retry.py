"""The retry policy both HTTP clients share: equal-jitter backoff, Retry-After, the attempt and time budget."""

from __future__ import annotations

import asyncio
import random

import pytest
from tenacity import AsyncRetrying, RetryCallState

from mapgpt_cli.llm.retry_policy import Backoff, TransientError, budget_spent, retrying


def test_backoff_doubles_up_to_its_ceiling_with_half_of_it_random() -> None:
    random.seed(0)
    backoff = Backoff(base_s=1.0, max_s=8.0)
    for attempt, ceiling in [(1, 1.0), (2, 2.0), (3, 4.0), (4, 8.0), (9, 8.0)]:
        waits = [backoff.wait_s(attempt) for _ in range(200)]
        assert ceiling / 2 <= min(waits) and max(waits) <= ceiling
        assert max(waits) - min(waits) > ceiling / 4  # jittered, not fixed


def test_retry_after_wins_over_backoff_plus_less_than_one_base() -> None:
    waits = [Backoff(base_s=0.5, max_s=30.0).wait_s(6, retry_after_s=7.0) for _ in range(100)]
    assert all(7.0 <= w <= 7.5 for w in waits)


def _state(attempt: int, elapsed_s: float, upcoming_s: float) -> RetryCallState:
    state = RetryCallState(AsyncRetrying(), None, (), {})
    state.attempt_number = attempt
    state.start_time -= elapsed_s
    state.outcome_timestamp = state.start_time + elapsed_s
    state.upcoming_sleep = upcoming_s
    return state


def test_budget_is_spent_at_the_attempt_limit_or_when_the_next_wait_passes_the_time_limit() -> None:
    assert not budget_spent(_state(2, elapsed_s=1.0, upcoming_s=1.0), max_attempts=3, max_retry_time_s=10.0)
    assert budget_spent(_state(3, elapsed_s=1.0, upcoming_s=1.0), max_attempts=3, max_retry_time_s=10.0)
    assert budget_spent(_state(2, elapsed_s=9.0, upcoming_s=2.0), max_attempts=3, max_retry_time_s=10.0)


def test_retrying_retries_transient_errors_only_and_reraises_the_last() -> None:
    calls: list[str] = []

    async def attempt_all(error: Exception) -> None:
        calls.clear()
        policy = retrying(Backoff(0.001, 0.002), lambda s: budget_spent(s, 3, 5.0), lambda s: calls.append("sleep"))
        async for attempt in policy:
            with attempt:
                calls.append("try")
                raise error

    with pytest.raises(TransientError, match="busy"):
        asyncio.run(attempt_all(TransientError("busy", retry_after_s=0.001)))
    assert calls == ["try", "sleep", "try", "sleep", "try"]
    with pytest.raises(ValueError):
        asyncio.run(attempt_all(ValueError("a bug, not a blip")))
    assert calls == ["try"]
