"""Rate limits the way OpenAI enforces them, for the scripted Chat Completions server.

`ProviderLimits(tpm=60_000)` keeps a token bucket of a minute's worth (full at the start,
refilled continuously); a request costs its prompt characters / 4 plus its `max_tokens` (or
`max_completion_tokens`), booked when it arrives. Over the limit the answer is 429 with
`Retry-After` (whole seconds) and `retry-after-ms`; every answer carries
`x-ratelimit-{limit,remaining,reset}-tokens` (and `-requests` with an `rpm`). `headers=False` is
a server that only says `Retry-After` on its 429s (a gateway, vLLM behind a proxy);
`quota_exhausted` answers every request with a 429 `insufficient_quota`. `burst_s` shrinks the
bucket to that many seconds of the rate (a gateway's smaller burst; tests whose limit must bind
from the start).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from mapgpt_cli.llm.messages import message_text

CHARS_PER_TOKEN = 4
TOKENS_PER_IMAGE = 85
QUOTA_MESSAGE = "You exceeded your current quota, please check your plan and billing details."


def request_cost(body: Mapping[str, Any]) -> int:
    """Tokens a request counts against the limit: prompt characters / 4 (85 per image) plus its completion limit."""
    chars, images = 0, 0
    for message in body.get("messages", []) or []:
        if not isinstance(message, Mapping):
            continue
        content = message.get("content")
        chars += len(message_text(content))
        if isinstance(content, list):
            images += sum(1 for p in content if isinstance(p, Mapping) and p.get("type") == "image_url")
    completion = body.get("max_completion_tokens") or body.get("max_tokens") or 0
    return math.ceil(chars / CHARS_PER_TOKEN) + TOKENS_PER_IMAGE * images + int(completion)


def format_reset(seconds: float) -> str:
    """A reset duration as OpenAI writes it: `120ms`, `1.5s`, `6m0s`."""
    if seconds < 1:
        return f"{max(0, round(seconds * 1000))}ms"
    if seconds < 60:
        return f"{seconds:.3f}".rstrip("0").rstrip(".") + "s"
    minutes, rest = divmod(seconds, 60)
    return f"{int(minutes)}m{rest:.0f}s"


@dataclass
class _Bucket:
    per_minute: float
    capacity: float
    level: float
    updated: float

    @property
    def rate(self) -> float:
        return self.per_minute / 60.0

    def refill(self, now: float) -> None:
        self.level = min(self.capacity, self.level + (now - self.updated) * self.rate)
        self.updated = now

    def wait_s(self, cost: float) -> float:
        return max(0.0, (cost - self.level) / self.rate)

    def reset_s(self) -> float:
        return (self.capacity - self.level) / self.rate


@dataclass(frozen=True)
class Admission:
    """What the server does with one request: admit it, or answer 429 (a rate limit or the quota)."""

    admitted: bool
    headers: dict[str, str]
    retry_after_s: float | None = None
    quota: bool = False
    message: str = ""


@dataclass
class LimitCounters:
    """What the limit saw: admitted requests and their tokens, refusals, first and last admission times."""

    admitted: int = 0
    refused: int = 0
    tokens_admitted: int = 0
    first_admitted_at: float | None = None
    last_admitted_at: float | None = None


@dataclass
class ProviderLimits:
    """An OpenAI-style tokens-per-minute (and optional requests-per-minute) limit; thread-safe."""

    tpm: int | None = None
    rpm: int | None = None
    headers: bool = True  # False: 429s carry only Retry-After, answers no x-ratelimit-*
    burst_s: float = 60.0  # the bucket holds this many seconds of the rate (OpenAI's: a minute)
    quota_exhausted: bool = False
    clock: Callable[[], float] = time.monotonic
    counters: LimitCounters = field(default_factory=LimitCounters)

    def __post_init__(self) -> None:
        if (self.tpm is not None and self.tpm <= 0) or (self.rpm is not None and self.rpm <= 0):
            raise ValueError("tpm and rpm must be positive")
        if not self.burst_s > 0:
            raise ValueError("burst_s must be positive")
        now = self.clock()
        self._buckets = {
            name: _Bucket(float(limit), limit * self.burst_s / 60.0, limit * self.burst_s / 60.0, now)
            for name, limit in (("tokens", self.tpm), ("requests", self.rpm))
            if limit is not None
        }
        self._lock = threading.Lock()

    def admit(self, body: Mapping[str, Any]) -> Admission:
        """Book `body` against the limits now, or say why not."""
        if self.quota_exhausted:
            with self._lock:
                self.counters.refused += 1
            return Admission(False, {}, quota=True, message=QUOTA_MESSAGE)
        costs = {"tokens": float(request_cost(body)), "requests": 1.0}
        with self._lock:
            now = self.clock()
            for bucket in self._buckets.values():
                bucket.refill(now)
            short = {name: b.wait_s(costs[name]) for name, b in self._buckets.items() if b.wait_s(costs[name]) > 0}
            if short:
                self.counters.refused += 1
                name = max(short, key=lambda n: short[n])
                wait = short[name]
                bucket = self._buckets[name]
                message = (
                    f"Rate limit reached on {name} per min: Limit {int(bucket.per_minute)}, "
                    f"Used {int(bucket.capacity - bucket.level)}, Requested {int(costs[name])}. "
                    f"Please try again in {format_reset(wait)}."
                )
                headers = {"Retry-After": str(max(1, math.ceil(wait)))}
                if self.headers:
                    headers["retry-after-ms"] = str(math.ceil(wait * 1000))
                    headers.update(self._limit_headers())
                return Admission(False, headers, retry_after_s=wait, message=message)
            for name, bucket in self._buckets.items():
                bucket.level -= costs[name]
            self.counters.admitted += 1
            self.counters.tokens_admitted += int(costs["tokens"])
            if self.counters.first_admitted_at is None:
                self.counters.first_admitted_at = now
            self.counters.last_admitted_at = now
            return Admission(True, self._limit_headers() if self.headers else {})

    def _limit_headers(self) -> dict[str, str]:
        headers: dict[str, str] = {}
        for name, bucket in self._buckets.items():
            headers[f"x-ratelimit-limit-{name}"] = str(int(bucket.per_minute))
            headers[f"x-ratelimit-remaining-{name}"] = str(max(0, math.floor(bucket.level)))
            headers[f"x-ratelimit-reset-{name}"] = format_reset(bucket.reset_s())
        return headers
