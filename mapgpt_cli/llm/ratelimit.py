"""A shared async limiter: the provider's limits (from its headers or the user's flags) and adaptive concurrency.

Every limit is a token bucket holding a minute's worth, as providers keep them (llm/buckets.py):
--rpm and --tpm give buckets of their own, and the `x-ratelimit-*` headers of each answer give
the server's, so requests are held back before the server would refuse them even when no flag
says what the tier allows. Starts are booked one at a time, in arrival order; a request waits
at the head of the queue until every bucket has room for it.

A 429 is not a fault: new starts pause for its Retry-After (else a backoff), the number of
requests in flight halves (at most once per wave of 429s) and successes win it back one slot at
a time (AIMD, never above the cap). A server that sends no headers gets a pace instead, learnt
from its 429s (buckets.LearnedPace: the tokens it accepted between two refusals over the time
between); until one is learnt, requests after a 429 go one at a time, and once it is, a 429
slows the pace rather than halving the concurrency. The seconds spent waiting out 429s are
counted across the run; a 429 that would take them past `max_wait_s` is the end of the run, not
of one episode. Until the server has answered
once, one request at a time is sent (llm/first_answer.py), so a wrong URL or an exhausted quota
costs one request.
One limiter serves one event loop at a time.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from types import TracebackType
from typing import Any

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.llm.buckets import Bucket, LearnedPace, ServerBucket
from mapgpt_cli.llm.first_answer import FirstAnswerGate
from mapgpt_cli.llm.image_size import data_uri_image_size
from mapgpt_cli.llm.ratelimit_headers import DIMENSIONS, LimitHeaders, describe_limit, format_seconds
from mapgpt_cli.llm.retry_policy import Backoff
from mapgpt_cli.llm.tokens import image_tokens

CHARS_PER_TOKEN = 4
TOKENS_PER_MESSAGE = 4
IMAGE_TOKENS_HIGH_DETAIL = 765  # a 1024x1024 image at high detail in OpenAI's accounting
IMAGE_TOKENS_LOW_DETAIL = 85
DEFAULT_COMPLETION_TOKENS = 256  # booked when the request sets no completion limit
DEFAULT_MAX_CONCURRENCY = 32
DEFAULT_MAX_WAIT_S = 3600.0
HOLD_NOTICE_S = 1.0  # shorter holds are not worth telling a person about
PROBE_SUCCESSES = 2  # answers, one at a time, that end the probing after a 429 without headers


def _positive_or_none(value: int | None, name: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ConfigError(f"{name} must be a positive whole number (or unset for no limit), not {value!r}")
    return value


def _image_tokens(image: Any) -> int:
    detail = image.get("detail") if isinstance(image, Mapping) else None
    if detail == "low":
        return IMAGE_TOKENS_LOW_DETAIL
    url = image.get("url") if isinstance(image, Mapping) else image
    size = data_uri_image_size(url) if isinstance(url, str) else None
    # OpenAI's tile rule needs the size; without it, a 1024 x 1024 image's count.
    return image_tokens("high", *size) if size is not None else IMAGE_TOKENS_HIGH_DETAIL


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
            tokens += _image_tokens(part.get("image_url"))
        else:
            tokens += math.ceil(len(str(part.get("text", ""))) / CHARS_PER_TOKEN)
    return tokens


def estimate_request_tokens(body: Mapping[str, Any]) -> int:
    """Tokens a request counts against the limit as OpenAI counts them: prompt estimate plus its completion limit."""
    prompt = 0
    for message in body.get("messages", ()):
        prompt += TOKENS_PER_MESSAGE
        if isinstance(message, Mapping):
            prompt += _content_tokens(message.get("content"))
    # The provider books the whole completion limit when it admits the request, used or not.
    completion = body.get("max_completion_tokens") or body.get("max_tokens") or DEFAULT_COMPLETION_TOKENS
    return prompt + int(completion)


class RatePermit:
    """One request's slot: entered before the HTTP call, exited after it."""

    def __init__(self, limiter: RateLimiter, estimated_tokens: int) -> None:
        self._limiter = limiter
        self.estimated_tokens = max(0, int(estimated_tokens))
        self.waited_s = 0.0  # seconds this request held the head of the queue waiting for a limit
        self.sent_at: float | None = None
        self._booked_after: dict[str, float] = {}  # server bucket -> its bookings right after this one
        self._unanswered_before: dict[str, float] = {}  # dimension -> booked earlier, in flight at this booking
        self._generation = 0
        self._number = 0  # its place in the order of bookings
        self._rate_limited = False
        self._usage_recorded = False

    def cost(self, dimension: str) -> float:
        return 1.0 if dimension == "requests" else float(self.estimated_tokens)

    def record_headers(self, headers: LimitHeaders | None) -> None:
        """The server answered (any status); `headers` are its `x-ratelimit-*` values, if it sent them."""
        self._limiter._observe(self, headers)

    def record_usage(self, total_tokens: int | None) -> None:
        """Book the tokens the server reported beyond the estimate (never less: it counts the completion limit)."""
        if total_tokens is None or self._usage_recorded:
            return
        self._usage_recorded = True
        self._limiter._correct_tokens(int(total_tokens) - self.estimated_tokens)

    def record_rate_limited(self, retry_after_s: float | None, headers: LimitHeaders | None = None) -> str | None:
        """The server answered 429: pause new starts, shrink concurrency; the reason to stop the run, if any."""
        self._rate_limited = True
        return self._limiter._on_rate_limited(self, retry_after_s, headers)

    async def __aenter__(self) -> RatePermit:
        self._generation = await self._limiter._acquire(self)
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self._limiter._release(self, success=exc_type is None and not self._rate_limited)


class RateLimiter:
    """Token buckets (flags, server headers), 429 pauses within a wait budget, and a concurrency cap that adapts."""

    def __init__(
        self,
        rpm: int | None = None,
        tpm: int | None = None,
        *,
        max_concurrency: int = DEFAULT_MAX_CONCURRENCY,
        max_wait_s: float = DEFAULT_MAX_WAIT_S,
        backoff: Backoff | None = None,
        clock: Callable[[], float] = time.monotonic,
        on_hold: Callable[[float], None] | None = None,
    ) -> None:
        self.rpm = _positive_or_none(rpm, "requests per minute (rpm)")
        self.tpm = _positive_or_none(tpm, "tokens per minute (tpm)")
        cap = _positive_or_none(max_concurrency, "max concurrency")
        if cap is None:
            raise ConfigError("max concurrency must be a positive whole number")
        if not max_wait_s >= 0:
            raise ConfigError(f"the rate-limit wait (--rate-limit-wait) must be 0 or more seconds, got {max_wait_s}")
        self.max_concurrency = cap
        self.max_wait_s = float(max_wait_s)
        self.backoff = backoff or Backoff()
        self._clock = clock
        # Told the seconds a request is held back for when a hold starts, and 0 when requests flow again.
        self.on_hold = on_hold
        now = clock()
        flags = {"requests": self.rpm, "tokens": self.tpm}
        self._flag_buckets = {name: Bucket(limit, now) for name, limit in flags.items() if limit}
        self._server_buckets: dict[str, ServerBucket] = {}
        self._pace = LearnedPace()  # what holds requests back when the server says nothing but 429
        self._bookings = 0
        self._paused_until = -math.inf
        self._limit = float(cap)  # fractional so that recovery can be gradual
        self._in_flight = 0
        self._outstanding = {name: 0.0 for name in DIMENSIONS}  # booked by requests still in flight
        self._generation = 0  # bumped at every decrease, so one wave of 429s halves once
        self._gate = FirstAnswerGate()  # one slot until any answer comes back
        self._consecutive_429 = 0
        # After a 429 with nothing learnt yet, requests go one at a time (those booked after this
        # number) until PROBE_SUCCESSES of them are answered and as long again as the pause has
        # passed: what the bucket refilled in the pause is then used up without a burst of 429s.
        self._probe_from: int | None = None
        self._probe_ok = 0
        self._probe_until = -math.inf
        # Requests waiting for a slot, served in arrival order: a request whose episode just got its
        # answer must not overtake one that has waited since the concurrency was cut.
        self._slot_waiters: deque[asyncio.Future[None]] = deque()
        self._schedule_lock: asyncio.Lock | None = None
        self._changed: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self.rate_limited_count = 0
        self.waited_s = 0.0  # seconds the head of the queue was held back, for any limit
        self.waited_429_s = 0.0  # of those, seconds spent waiting out 429s (the --rate-limit-wait budget)

    @property
    def concurrency_limit(self) -> int:
        """How many requests may be in flight right now."""
        return max(1, int(self._limit))

    @property
    def in_flight(self) -> int:
        return self._in_flight

    @property
    def learnt_tpm(self) -> float | None:
        """Tokens per minute learnt from 429s without headers, paced at now; None when nothing was learnt."""
        rate = self._pace.rate
        return rate * 60.0 if rate is not None else None

    @property
    def server_limits(self) -> dict[str, int]:
        """The per-minute limits the server's headers reported so far, by dimension."""
        return {name: int(bucket.capacity) for name, bucket in self._server_buckets.items()}

    def permit(self, estimated_tokens: int = 0) -> RatePermit:
        """`async with limiter.permit(tokens) as p:` around one HTTP call."""
        return RatePermit(self, estimated_tokens)

    def _primitives(self) -> tuple[asyncio.Lock, asyncio.Event]:
        # asyncio primitives belong to one loop; a limiter reused by a later asyncio.run (nothing
        # in flight any more) gets fresh ones instead of failing.
        loop = asyncio.get_running_loop()
        if self._schedule_lock is None or self._changed is None or (self._loop is not loop and not self._in_flight):
            self._schedule_lock = asyncio.Lock()
            self._changed = asyncio.Event()
            self._loop = loop
        return self._schedule_lock, self._changed

    def _buckets(self) -> list[tuple[str, Bucket]]:
        return [*self._flag_buckets.items(), *self._server_buckets.items()]

    def _paced(self) -> bool:
        # The server's own headers, once seen, are better than anything learnt from its 429s.
        return not self._server_buckets

    def _open_slots(self) -> bool:
        slots = 1 if self._probe_from is not None else self._gate.slots(self.concurrency_limit)
        return self._in_flight < slots

    async def _take_slot(self) -> None:
        if not self._slot_waiters and self._open_slots():
            self._in_flight += 1
            return
        waiter: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._slot_waiters.append(waiter)
        try:
            await waiter  # _hand_over counted the slot as ours before waking us
        except BaseException:
            if waiter.done() and not waiter.cancelled():
                self._in_flight -= 1  # handed over, but cancelled before it could be used
                self._hand_over()
            elif waiter in self._slot_waiters:
                self._slot_waiters.remove(waiter)
            raise

    def _hand_over(self) -> None:
        while self._slot_waiters and self._open_slots():
            waiter = self._slot_waiters.popleft()
            if not waiter.done():
                self._in_flight += 1
                waiter.set_result(None)

    async def _acquire(self, permit: RatePermit) -> int:
        schedule_lock, changed = self._primitives()
        await self._take_slot()
        try:
            async with schedule_lock:
                await self._wait_for_room(permit, changed)
        except BaseException:
            await self._release(permit, success=False)
            raise
        return self._generation

    async def _wait_for_room(self, permit: RatePermit, changed: asyncio.Event) -> None:
        held = False
        while True:
            now = self._clock()
            pause = max(0.0, self._paused_until - now)
            waits = [bucket.wait_s(permit.cost(name), now) for name, bucket in self._buckets()]
            if self._paced():
                waits.append(self._pace.wait_s(permit.estimated_tokens, now))
            wait = max([pause, *waits])
            if wait <= 0:
                break
            if wait >= HOLD_NOTICE_S and self.on_hold is not None:
                self.on_hold(wait)
                held = True
            changed.clear()
            try:
                # A fresher answer (its headers, a longer pause) may change the wait: look again then.
                await asyncio.wait_for(changed.wait(), wait)
            except asyncio.TimeoutError:
                pass
            slept = max(0.0, self._clock() - now)
            permit.waited_s += slept
            self.waited_s += slept
            self.waited_429_s += min(slept, pause)
        for name in DIMENSIONS:
            permit._unanswered_before[name] = self._outstanding[name]
        for name, bucket in self._buckets():
            bucket.take(permit.cost(name), now)
            if isinstance(bucket, ServerBucket):
                permit._booked_after[name] = bucket.booked
        for name in DIMENSIONS:
            self._outstanding[name] += permit.cost(name)
        self._bookings += 1
        permit._number = self._bookings
        if self._paced():
            self._pace.take(permit._number, permit.estimated_tokens, now)
        permit.sent_at = now
        if held and self.on_hold is not None:
            self.on_hold(0.0)

    async def _release(self, permit: RatePermit, *, success: bool) -> None:
        self._in_flight -= 1
        if permit.sent_at is not None:
            for name in DIMENSIONS:
                self._outstanding[name] -= permit.cost(name)
        if success:
            self._consecutive_429 = 0
            if self._probe_from is not None and permit._number > self._probe_from:
                self._probe_ok += 1
                if self._probe_ok >= PROBE_SUCCESSES and self._clock() >= self._probe_until:
                    self._probe_from = None
            if self._limit < self.max_concurrency:
                # Additive increase: one more slot after about `limit` successes.
                self._limit = min(float(self.max_concurrency), self._limit + 1.0 / self._limit)
        self._hand_over()

    def _observe(self, permit: RatePermit, headers: LimitHeaders | None) -> None:
        self._gate.open()
        if headers is None or permit.sent_at is None:
            return
        now = self._clock()
        for name in DIMENSIONS:
            state = getattr(headers, name)
            if state is None:
                continue
            bucket = self._server_buckets.get(name)
            if bucket is None:
                bucket = self._server_buckets[name] = ServerBucket(state, now)
                # What else was sent before the server's limits were known may not be counted yet.
                bucket.level = min(bucket.capacity, state.remaining) - (self._outstanding[name] - permit.cost(name))
            elif name in permit._booked_after:
                bucket.observe(
                    state,
                    booked_after=permit._booked_after[name],
                    unanswered_before=permit._unanswered_before.get(name, 0.0),
                    now=now,
                )
        if self._changed is not None:
            self._changed.set()

    def _correct_tokens(self, extra_tokens: int) -> None:
        bucket = self._flag_buckets.get("tokens")
        if bucket is not None and extra_tokens > 0:
            bucket.take(extra_tokens, self._clock())

    def _on_rate_limited(
        self, permit: RatePermit, retry_after_s: float | None, headers: LimitHeaders | None
    ) -> str | None:
        self.rate_limited_count += 1
        self._consecutive_429 += 1
        now = self._clock()
        self._pace.refused(permit._number)
        if permit._generation == self._generation:
            self._generation += 1
            if headers is None and self._paced() and permit.sent_at is not None:
                self._pace.congested(permit._number, permit.sent_at, now)
            if self._pace.rate is None or not self._paced():
                self._limit = float(max(1, int(self._limit) // 2))
            # Without headers or a pace, the next requests go alone: a 429 then costs one request.
            learning = headers is None and self._paced() and self._pace.rate is None
            self._probe_from = self._bookings if learning else None
        self._probe_ok = 0
        if permit.sent_at is not None:
            # A refused request is not charged: give its booking back to the flags' buckets.
            for name, bucket in self._flag_buckets.items():
                bucket.level = min(bucket.capacity, bucket.level + permit.cost(name))
        if retry_after_s is not None:
            wait = max(0.0, float(retry_after_s))
        else:
            wait = self.backoff.wait_s(self._consecutive_429)
        pause_end = max(self._paused_until, now + wait)
        left = self.max_wait_s - self.waited_429_s
        if pause_end - now > left:
            return (
                f"{describe_limit(headers)} was reached and waiting {format_seconds(pause_end - now)} more "
                f"would pass --rate-limit-wait ({format_seconds(self.max_wait_s)} across the run, "
                f"{format_seconds(self.waited_429_s)} already spent waiting out 429s)"
            )
        self._paused_until = pause_end
        self._probe_until = pause_end + (pause_end - now)
        if self._changed is not None:
            self._changed.set()
        return None
