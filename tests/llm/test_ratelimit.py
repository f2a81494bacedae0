"""RateLimiter: rpm and tpm hold at the server's clock, usage corrects bookings, 429s shrink concurrency."""

from __future__ import annotations

import asyncio
import time

import pytest

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.llm.ratelimit import (
    DEFAULT_COMPLETION_TOKENS,
    IMAGE_TOKENS_HIGH_DETAIL,
    IMAGE_TOKENS_LOW_DETAIL,
    RateLimiter,
    estimate_request_tokens,
)
from mapgpt_cli.testing import FaultPlan, ScriptedChatServer
from tests.llm._support import fast_client, image_part, run, user_request


@pytest.mark.parametrize(
    "kwargs", [{"rpm": 0}, {"rpm": -5}, {"tpm": 0}, {"tpm": -1}, {"rpm": True}, {"rpm": 1.5}, {"max_concurrency": 0}]
)
def test_non_positive_limits_are_config_errors(kwargs):
    with pytest.raises(ConfigError):
        RateLimiter(**kwargs)


def test_estimate_counts_text_images_and_max_tokens():
    text_only = {"messages": [{"role": "user", "content": "x" * 400}], "max_tokens": 50}
    assert estimate_request_tokens(text_only) == 4 + 100 + 50
    with_images = {
        "messages": [
            {
                "role": "user",
                "content": [{"type": "text", "text": "y" * 40}, image_part(b"a"), image_part(b"b", detail="high")],
            }
        ]
    }
    assert estimate_request_tokens(with_images) == (
        4 + 10 + IMAGE_TOKENS_LOW_DETAIL + IMAGE_TOKENS_HIGH_DETAIL + DEFAULT_COMPLETION_TOKENS
    )


async def _gather(base_url, limiter, requests):
    async with fast_client(base_url, rate_limiter=limiter) as client:
        return await asyncio.gather(*(client.complete(r) for r in requests))


def _max_in_window(times: list[float], window_s: float) -> int:
    return max(sum(1 for t in times if start <= t < start + window_s) for start in times)


def test_requests_per_minute_hold_at_the_server():
    rpm, n = 600, 12  # one start every 0.1 s
    with ScriptedChatServer() as srv:
        started = time.monotonic()
        run(_gather(srv.base_url, RateLimiter(rpm=rpm), [user_request(f"{i}") for i in range(n)]))
        elapsed = time.monotonic() - started
        times = srv.received_times()
    assert len(times) == n
    # At most 5 starts in any half second (plus one for the window's closed end and clock jitter).
    assert _max_in_window(times, 0.5) <= 6
    assert times[-1] - times[0] >= (n - 1) * 0.1 - 0.05
    assert elapsed < 3.0


def test_tokens_per_minute_hold_at_the_server():
    tpm = 120_000  # 2000 tokens per second
    rate = tpm / 60
    requests = [user_request(f"{i} " + "z" * 1000, max_tokens=8) for i in range(8)]
    with ScriptedChatServer() as srv:
        started = time.monotonic()
        run(_gather(srv.base_url, RateLimiter(tpm=tpm), requests))
        elapsed = time.monotonic() - started
        records = sorted(srv.requests, key=lambda r: r.received_at)
    used = [r.prompt_tokens + r.completion_tokens for r in records]
    biggest = max(used)
    # Tokens of requests started in [t_i, t_j) never exceed the rate over that span by more than one request.
    for i in range(len(records)):
        for j in range(i + 1, len(records)):
            span = records[j].received_at - records[i].received_at
            assert sum(used[i:j]) <= rate * span + biggest, (i, j, span, used)
    assert records[-1].received_at - records[0].received_at >= 0.9 * sum(used[:-1]) / rate
    assert elapsed < 3.0


def test_usage_corrects_the_booked_tokens():
    async def scenario():
        limiter = RateLimiter(tpm=60_000)  # 1000 tokens per second
        async with limiter.permit(1000) as permit:  # books a full second
            permit.record_usage(100)  # ...but only 100 tokens were used
        started = time.monotonic()
        async with limiter.permit(10):
            pass
        return time.monotonic() - started

    waited = run(scenario())
    assert 0.05 <= waited < 0.5


def test_rate_limited_halves_concurrency_once_per_wave_and_recovers_gradually():
    async def scenario():
        limiter = RateLimiter(max_concurrency=8)
        wave = [limiter.permit() for _ in range(3)]
        for permit in wave:
            await permit.__aenter__()
        for permit in wave:  # three 429s from requests that were in flight together
            permit.record_rate_limited(None)
            await permit.__aexit__(None, None, None)
        after_wave = limiter.concurrency_limit
        for _ in range(4):  # later 429s, one at a time, keep halving down to 1
            async with limiter.permit() as permit:
                permit.record_rate_limited(None)
        at_floor = limiter.concurrency_limit
        limits = []
        for _ in range(40):
            async with limiter.permit():
                pass
            limits.append(limiter.concurrency_limit)
        return after_wave, at_floor, limits

    after_wave, at_floor, limits = run(scenario())
    assert after_wave == 4
    assert at_floor == 1
    assert limits == sorted(limits) and limits[-1] == 8  # monotone recovery to the cap, never past it
    assert limits.index(8) > 20  # gradual: back to 8 only after many successes
    assert all(b - a <= 1 for a, b in zip(limits, limits[1:], strict=False))


def test_a_reduced_limit_caps_requests_in_flight():
    async def scenario():
        limiter = RateLimiter(max_concurrency=8)
        async with limiter.permit() as permit:
            permit.record_rate_limited(None)
        peak = 0

        async def hold():
            nonlocal peak
            async with limiter.permit():
                peak = max(peak, limiter.in_flight)
                await asyncio.sleep(0.05)

        await asyncio.gather(*(hold() for _ in range(12)))
        return peak

    peak = run(scenario())
    assert peak <= 5  # limit 4 after the 429, plus at most one slot won back during the run


def test_retry_after_pauses_every_new_request():
    async def scenario():
        limiter = RateLimiter()
        async with limiter.permit() as permit:
            permit.record_rate_limited(0.3)
        started = time.monotonic()
        await asyncio.gather(*(limiter.permit().__aenter__() for _ in range(3)))
        return time.monotonic() - started

    assert run(scenario()) >= 0.29


def test_server_429s_shrink_the_client_concurrency():
    plan = FaultPlan(script=("429",) * 4, retry_after_s=0.05)
    limiter = RateLimiter(max_concurrency=8)
    with ScriptedChatServer(latency_s=0.05, faults=plan) as srv:
        responses = run(_gather(srv.base_url, limiter, [user_request(f"{i}") for i in range(8)]))
        assert srv.request_count == 12
    assert all(r.text for r in responses)
    assert limiter.rate_limited_count == 4
    assert limiter.concurrency_limit < 8


def test_a_limiter_serves_successive_event_loops():
    limiter = RateLimiter(rpm=60_000, max_concurrency=2)

    async def use():
        async def one():
            async with limiter.permit(10):
                await asyncio.sleep(0.01)

        await asyncio.gather(*(one() for _ in range(4)))
        return limiter.in_flight

    assert run(use()) == 0
    assert run(use()) == 0  # a second asyncio.run reuses the same limiter
