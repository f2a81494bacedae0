"""A shared async limiter: requests per minute, tokens per minute, and adaptive concurrency.

Request starts are spaced evenly (60 / rpm seconds apart) and each start books its estimated
tokens against the token rate, corrected once the server reports usage. A 429 halves the number
of requests allowed in flight (at most once per wave of requests) and pauses new starts for the
server's Retry-After; successes win the concurrency back one slot at a time.
One limiter serves one event loop.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable, Mapping
from types import TracebackType
from typing import Any

from mapgpt_cli.errors import ConfigError

SECONDS_PER_MINUTE = 60.0
CHARS_PER_TOKEN = 4
TOKENS_PER_MESSAGE = 4
IMAGE_TOKENS_HIGH_DETAIL = 765  # a 1024x1024 image at high detail in OpenAI's accounting
IMAGE_TOKENS_LOW_DETAIL = 85
DEFAULT_COMPLETION_TOKENS = 256  # booked when the request sets no max_tokens
DEFAULT_MAX_CONCURRENCY = 32


def _positive_or_none(value: int | None, name: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ConfigError(f"{name} must be a positive whole number (or unset for no limit), not {value!r}")
    return value


def _content_tokens(content: Any) -> int:
    if content is None:
        return 0
    if isinstance(content, str):
        return math.ceil(len(content) / CHARS_PER_TOKEN)
    tokens = 0
    for part in content if isinstance(content, list | tuple) else [content]:
        if not isinstance(part, Mapping):
            tokens += math.ceil(len(str(part)) / CHARS_PER_TOKEN)
        elif part.get("type") == "image_url":
            image = part.get("image_url")
            detail = image.get("detail") if isinstance(image, Mapping) else None
            tokens += IMAGE_TOKENS_LOW_DETAIL if detail == "low" else IMAGE_TOKENS_HIGH_DETAIL
        else:
            tokens += math.ceil(len(str(part.get("text", ""))) / CHARS_PER_TOKEN)
    return tokens


def estimate_request_tokens(body: Mapping[str, Any]) -> int:
    """Tokens a Chat Completions request will count against the limit: prompt estimate plus max_tokens."""
    prompt = 0
    for message in body.get("messages", ()):
        prompt += TOKENS_PER_MESSAGE
        if isinstance(message, Mapping):
            prompt += _content_tokens(message.get("content"))
    completion = body.get("max_tokens") or DEFAULT_COMPLETION_TOKENS
    return prompt + int(completion)


class RatePermit:
    """One request's slot: entered before the HTTP call, exited after it."""

    def __init__(self, limiter: RateLimiter, estimated_tokens: int) -> None:
        self._limiter = limiter
        self.estimated_tokens = max(0, int(estimated_tokens))
        self._generation = 0
        self._rate_limited = False
        self._usage_recorded = False

    def record_usage(self, total_tokens: int | None) -> None:
        """Correct the booked tokens with what the server reported."""
        if total_tokens is None or self._usage_recorded:
            return
        self._usage_recorded = True
        self._limiter._correct_tokens(int(total_tokens) - self.estimated_tokens)

    def record_rate_limited(self, retry_after_s: float | None) -> None:
        """The server answered 429: shrink concurrency and pause new starts."""
        self._rate_limited = True
        self._limiter._on_rate_limited(self._generation, retry_after_s)

    async def __aenter__(self) -> RatePermit:
        self._generation = await self._limiter._acquire(self.estimated_tokens)
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self._limiter._release(success=exc_type is None and not self._rate_limited)


class RateLimiter:
    """Requests/tokens per minute (None = unlimited) and a concurrency cap that adapts to 429s."""

    def __init__(
        self,
        rpm: int | None = None,
        tpm: int | None = None,
        *,
        max_concurrency: int = DEFAULT_MAX_CONCURRENCY,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.rpm = _positive_or_none(rpm, "requests per minute (rpm)")
        self.tpm = _positive_or_none(tpm, "tokens per minute (tpm)")
        cap = _positive_or_none(max_concurrency, "max concurrency")
        if cap is None:
            raise ConfigError("max concurrency must be a positive whole number")
        self.max_concurrency = cap
        self._clock = clock
        self._seconds_per_request = SECONDS_PER_MINUTE / self.rpm if self.rpm else 0.0
        self._seconds_per_token = SECONDS_PER_MINUTE / self.tpm if self.tpm else 0.0
        self._next_request_at = -math.inf
        self._next_token_at = -math.inf
        self._paused_until = -math.inf
        self._limit = float(cap)  # fractional so that recovery can be gradual
        self._in_flight = 0
        self._generation = 0  # bumped at every decrease, so one wave of 429s halves once
        self._condition: asyncio.Condition | None = None
        self._schedule_lock: asyncio.Lock | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self.rate_limited_count = 0

    @property
    def concurrency_limit(self) -> int:
        """How many requests may be in flight right now."""
        return max(1, int(self._limit))

    @property
    def in_flight(self) -> int:
        return self._in_flight

    def permit(self, estimated_tokens: int = 0) -> RatePermit:
        """`async with limiter.permit(tokens) as p:` around one HTTP call."""
        return RatePermit(self, estimated_tokens)

    def _primitives(self) -> tuple[asyncio.Condition, asyncio.Lock]:
        # asyncio primitives belong to one loop; a limiter reused by a later asyncio.run (nothing
        # in flight any more) gets fresh ones instead of failing.
        loop = asyncio.get_running_loop()
        if self._condition is None or self._schedule_lock is None or (self._loop is not loop and not self._in_flight):
            self._condition = asyncio.Condition()
            self._schedule_lock = asyncio.Lock()
            self._loop = loop
        return self._condition, self._schedule_lock

    async def _acquire(self, estimated_tokens: int) -> int:
        condition, schedule_lock = self._primitives()
        async with condition:
            await condition.wait_for(lambda: self._in_flight < self.concurrency_limit)
            self._in_flight += 1
        try:
            # One start is booked at a time, in arrival order, so the spacing is exact.
            async with schedule_lock:
                while True:
                    now = self._clock()
                    start = max(self._next_request_at, self._next_token_at, self._paused_until)
                    if start <= now:
                        break
                    await asyncio.sleep(start - now)
                self._next_request_at = now + self._seconds_per_request
                self._next_token_at = max(now, self._next_token_at) + estimated_tokens * self._seconds_per_token
        except BaseException:
            await self._release(success=False)
            raise
        return self._generation

    async def _release(self, *, success: bool) -> None:
        condition, _ = self._primitives()
        async with condition:
            self._in_flight -= 1
            if success and self._limit < self.max_concurrency:
                # Additive increase: one more slot after about `limit` successes.
                self._limit = min(float(self.max_concurrency), self._limit + 1.0 / self._limit)
            condition.notify_all()

    def _correct_tokens(self, delta_tokens: int) -> None:
        self._next_token_at += delta_tokens * self._seconds_per_token

    def _on_rate_limited(self, generation: int, retry_after_s: float | None) -> None:
        self.rate_limited_count += 1
        if generation == self._generation:
            self._limit = float(max(1, int(self._limit) // 2))
            self._generation += 1
        if retry_after_s is not None and retry_after_s > 0:
            self._paused_until = max(self._paused_until, self._clock() + retry_after_s)
