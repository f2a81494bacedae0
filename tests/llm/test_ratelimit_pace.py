"""The pace learnt from 429s alone (llm/buckets.LearnedPace) and the limiter that uses it, on a virtual clock.

A server that sends no `x-ratelimit-*` headers (vLLM, llama.cpp, most gateways) says nothing
but 429 with Retry-After. The tokens it accepted between two refusals, over the time between,
is its rate; these tests pin that arithmetic exactly and run a benchmark-like headerless run
against testing/limits.ProviderLimits on the virtual clock. The same over real HTTP is in
tests/reliability/test_rate_limits.py.
"""

from __future__ import annotations

import asyncio

import httpx
import pytest

from mapgpt_cli.http_headers import retry_after_from
from mapgpt_cli.llm.buckets import (
    PACE_DECREASE,
    PACE_FLOOR,
    PACE_INCREASE,
    PACE_INCREASE_EVERY_S,
    PACE_MARGIN,
    PACE_WINDOW_S,
    LearnedPace,
)
from mapgpt_cli.llm.ratelimit import RateLimiter
from mapgpt_cli.llm.ratelimit_headers import LimitHeaders, LimitState
from mapgpt_cli.testing import ProviderLimits
from tests.support.virtual_time import run_virtual

KEEP = 1.0 - PACE_MARGIN


def _window(pace: LearnedPace, first: int, costs: list[float], start: float) -> int:
    """Book `costs` one a second from `start` (numbers from `first`); the next number."""
    for k, cost in enumerate(costs):
        pace.take(first + k, cost, start + k)
    return first + len(costs)


def test_the_pace_is_what_the_server_accepted_between_two_refusals():
    pace = LearnedPace()
    pace.congested(1, sent_at=0.0, now=0.0)
    assert pace.rate is None and pace.wait_s(10**6, 0.0) == 0.0  # one refusal says nothing of the rate
    after = _window(pace, 2, [1000.0] * 4, start=1.0)
    pace.refused(3)  # answered 429 too: the server did not take its tokens
    pace.congested(after, sent_at=5.0, now=5.0)
    assert pace.rate == pytest.approx(3000 / 5 * KEEP)


def test_refusals_with_nothing_accepted_between_them_hold_nothing_back():
    pace = LearnedPace()
    for number, at in enumerate([0.0, 1.0, 2.5], start=1):
        pace.congested(number, sent_at=at, now=at)
    assert pace.rate is None and pace.wait_s(5000, 3.0) == 0.0


def test_once_learnt_requests_wait_for_the_pace_from_an_empty_bucket():
    pace = LearnedPace()
    pace.congested(1, sent_at=0.0, now=0.0)
    after = _window(pace, 2, [1000.0] * 5, start=0.0)
    pace.congested(after, sent_at=5.0, now=5.0)  # 5000 tokens in 5 s
    rate = 1000 * KEEP
    assert pace.wait_s(950, 5.0) == pytest.approx(950 / rate)


def test_a_later_event_slows_the_pace_by_at_least_a_tenth_and_at_most_half():
    pace = LearnedPace()
    pace.congested(1, sent_at=0.0, now=0.0)
    after = _window(pace, 2, [1000.0] * 4, start=0.0)
    pace.congested(after, sent_at=1.0, now=1.0)  # a short first window: 4000 a second, too fast
    fast = pace.rate
    assert fast == pytest.approx(4000 * KEEP)
    # Over 0..11 s the server took 5000 tokens: far less than the pace, but one event halves at most.
    after = _window(pace, after + 1, [1000.0], start=5.0)
    pace.congested(after, sent_at=11.0, now=11.0)
    assert pace.rate == pytest.approx(fast * PACE_FLOOR)
    # Measured over the longest recent window (from 0 s): 5000 + 40 x 2000 tokens in 51 s, which is
    # between half the pace and nine tenths of it.
    slowed = pace.rate
    after = _window(pace, after + 1, [2000.0] * 40, start=11.0)
    pace.congested(after, sent_at=51.0, now=51.0)
    assert slowed * PACE_FLOOR < pace.rate < slowed * PACE_DECREASE
    assert pace.rate == pytest.approx(85_000 / 51 * KEEP)


def test_refusals_older_than_the_window_are_not_measured_from():
    pace = LearnedPace()
    pace.congested(1, sent_at=0.0, now=0.0)
    after = _window(pace, 2, [100.0] * 10, start=0.0)
    pace.congested(after, sent_at=10.0, now=10.0)  # 100 a second
    late = 10.0 + PACE_WINDOW_S + 50
    after = _window(pace, after + 1, [1000.0] * 4, start=late - 4)
    # Only the window since the refusal at 10 s counts: 4000 tokens over PACE_WINDOW_S + 50 s.
    before = pace.rate
    assert before is not None
    pace.congested(after, sent_at=late, now=late)
    expected = 4000 / (PACE_WINDOW_S + 50) * KEEP
    assert pace.rate == pytest.approx(min(before * PACE_DECREASE, max(expected, before * PACE_FLOOR)))


def test_the_pace_probes_up_only_while_it_holds_requests_back():
    def learnt() -> LearnedPace:
        pace = LearnedPace()
        pace.congested(1, sent_at=0.0, now=0.0)
        after = _window(pace, 2, [1000.0] * 10, start=0.0)
        pace.congested(after, sent_at=10.0, now=10.0)
        return pace

    busy, idle = learnt(), learnt()
    rate = busy.rate
    assert rate is not None
    assert busy.wait_s(1000, 10.0) > 0  # the pace is what holds this request back
    busy.take(20, 1000, 10.0 + PACE_INCREASE_EVERY_S)
    assert busy.rate == pytest.approx(rate * (1 + PACE_INCREASE))
    # Still no 429 and still held back: a bigger step, since a short window may have measured low.
    assert busy.wait_s(10**5, 10.0 + PACE_INCREASE_EVERY_S) > 0
    busy.take(21, 1000, 10.0 + 2 * PACE_INCREASE_EVERY_S)
    assert busy.rate == pytest.approx(rate * (1 + PACE_INCREASE) * (1 + 2 * PACE_INCREASE))
    idle.take(20, 1000, 10.0 + PACE_INCREASE_EVERY_S)  # nothing waited: no evidence the pace is too slow
    assert idle.rate == pytest.approx(rate)


def test_after_a_headerless_429_requests_go_alone_until_two_answers_and_the_pause_again():
    async def scenario(loop):
        limiter = RateLimiter(max_concurrency=8, clock=loop.time)
        t0 = loop.time()
        async with limiter.permit(10) as permit:
            permit.record_headers(None)
            permit.record_rate_limited(2.0)  # no pace yet: pause 2 s, then one at a time until 4 s
        starts: list[float] = []

        async def one() -> None:
            async with limiter.permit(10) as permit:
                starts.append(round(loop.time() - t0, 6))
                await asyncio.sleep(1.0)
                permit.record_headers(None)

        await asyncio.gather(*(one() for _ in range(6)))
        return starts

    assert run_virtual(scenario) == [2.0, 3.0, 4.0, 4.0, 4.0, 4.0]  # then the halved limit of 4


def test_a_429_with_rate_limit_headers_leaves_the_pace_unlearnt():
    limits = LimitHeaders(tokens=LimitState(6000, 0, None))

    async def scenario(loop):
        limiter = RateLimiter(max_concurrency=8, clock=loop.time)
        for _ in range(3):
            async with limiter.permit(1000) as permit:
                permit.record_headers(limits)
                permit.record_rate_limited(0.0, limits)
        return limiter.learnt_tpm, limiter.concurrency_limit

    assert run_virtual(scenario) == (None, 1)  # the server's bucket paces; concurrency halves as before


def _headerless_run(*, workers: int, steps: int, tpm: int, latency_s: float) -> tuple[int, int, float, float]:
    """A benchmark-like run on the virtual clock: admitted, refused, seconds, limit-bound seconds."""

    async def scenario(loop):
        limits = ProviderLimits(tpm=tpm, headers=False, clock=loop.time)
        limiter = RateLimiter(max_concurrency=workers, clock=loop.time)
        t0 = loop.time()

        async def episode(w: int) -> None:
            for step in range(steps):
                chars = 4 * (500 + (w * 131 + step * 71) % 700)  # prompts of 500 to 1200 tokens
                body = {"messages": [{"role": "user", "content": "x" * chars}], "max_tokens": 1000}
                answered = False
                while not answered:
                    async with limiter.permit(chars // 4 + 4 + 1000) as permit:
                        admission = limits.admit(body)
                        permit.record_headers(None)
                        if admission.admitted:
                            await asyncio.sleep(latency_s)
                            answered = True
                        else:
                            retry_after = retry_after_from(httpx.Headers(admission.headers))  # Retry-After only
                            assert retry_after is not None
                            assert permit.record_rate_limited(retry_after) is None
                await asyncio.sleep(0.05)  # the agent's own time between steps

        await asyncio.gather(*(episode(w) for w in range(workers)))
        counters = limits.counters
        return counters.admitted, counters.refused, loop.time() - t0, (counters.tokens_admitted - tpm) / (tpm / 60)

    return run_virtual(scenario)


@pytest.mark.parametrize(
    ("workers", "steps", "tpm", "latency_s"),
    [(16, 8, 60_000, 0.5), (16, 16, 60_000, 0.5), (16, 8, 30_000, 0.5), (32, 8, 60_000, 2.0)],
)
def test_a_headerless_limit_is_paced_with_few_429s_near_the_limit_bound_time(workers, steps, tpm, latency_s):
    admitted, refused, seconds, bound_s = _headerless_run(workers=workers, steps=steps, tpm=tpm, latency_s=latency_s)
    assert admitted == workers * steps
    # Halving concurrency alone had 50 % to 56 % of these requests refused.
    assert refused <= 0.1 * (admitted + refused), (refused, admitted)
    assert seconds <= 1.15 * bound_s, (seconds, bound_s)
