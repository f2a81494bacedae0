"""RateLimiter on a virtual clock: buckets from flags and headers, the first-answer gate, 429 pauses, AIMD.

Every wait is exact here (tests/support/virtual_time.py): starts are compared with the times the
limits allow to the millisecond, with no real sleeping. The client's use of it over real HTTP is
in tests/reliability/test_rate_limits.py.
"""

from __future__ import annotations

import asyncio
import struct

import pytest

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.llm.ratelimit import (
    DEFAULT_COMPLETION_TOKENS,
    IMAGE_TOKENS_HIGH_DETAIL,
    IMAGE_TOKENS_LOW_DETAIL,
    RateLimiter,
    estimate_request_tokens,
)
from mapgpt_cli.llm.ratelimit_headers import LimitHeaders, LimitState
from mapgpt_cli.llm.retry_policy import Backoff
from tests.llm._support import image_part, run
from tests.support.virtual_time import run_virtual


@pytest.mark.parametrize(
    "kwargs",
    [{"rpm": 0}, {"rpm": -5}, {"tpm": 0}, {"tpm": -1}, {"rpm": True}, {"rpm": 1.5}, {"max_concurrency": 0},
     {"max_wait_s": -1}],
)  # fmt: skip
def test_non_positive_limits_are_config_errors(kwargs):
    with pytest.raises(ConfigError):
        RateLimiter(**kwargs)


def test_estimate_counts_text_images_and_the_completion_limit():
    text_only = {"messages": [{"role": "user", "content": "x" * 400}], "max_tokens": 50}
    assert estimate_request_tokens(text_only) == 4 + 100 + 50
    newer = {"messages": [{"role": "user", "content": "x" * 400}], "max_completion_tokens": 70}
    assert estimate_request_tokens(newer) == 4 + 100 + 70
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


def _tokens(limit: int, remaining: int) -> LimitHeaders:
    return LimitHeaders(tokens=LimitState(limit, remaining, None))


async def _starts(loop, limiter: RateLimiter, costs: list[int], *, hold_s: float = 0.0, answer=None) -> list[float]:
    """Start times (from the loop's start) of requests of these token costs, each held `hold_s` in flight."""
    t0 = loop.time()
    starts: list[float] = [0.0] * len(costs)

    async def one(i: int, cost: int) -> None:
        async with limiter.permit(cost) as permit:
            starts[i] = round(loop.time() - t0, 6)
            await asyncio.sleep(hold_s)
            permit.record_headers(answer(permit) if answer else None)

    await asyncio.gather(*(one(i, c) for i, c in enumerate(costs)))
    return starts


def test_tpm_allows_a_minute_of_tokens_at_once_then_the_rate():
    async def scenario(loop):
        limiter = RateLimiter(tpm=6000, clock=loop.time)  # 100 tokens a second
        return await _starts(loop, limiter, [1000] * 9)

    starts = run_virtual(scenario)
    # The first request goes alone (nothing has answered yet); then the bucket's 6000 tokens, then 10 s each.
    assert starts == [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0, 20.0, 30.0]


def test_rpm_allows_a_minute_of_requests_at_once_then_the_rate():
    async def scenario(loop):
        limiter = RateLimiter(rpm=3, max_concurrency=8, clock=loop.time)  # one request every 20 s
        return await _starts(loop, limiter, [10] * 5)

    assert run_virtual(scenario) == [0.0, 0.0, 0.0, 20.0, 40.0]


def test_reported_usage_beyond_the_estimate_is_booked_but_never_refunded():
    async def scenario(loop):
        limiter = RateLimiter(tpm=6000, clock=loop.time)
        async with limiter.permit(3000) as permit:
            permit.record_headers(None)
            permit.record_usage(5000)  # the provider counted 2000 more than estimated
        async with limiter.permit(1000) as permit:
            permit.record_usage(10)  # ...and this one far less: the completion limit stays booked
        t0 = loop.time()
        async with limiter.permit(1000):
            return loop.time() - t0

    # 6000 - 5000 - 1000 = 0 left: the next 1000 tokens take 10 s.
    assert run_virtual(scenario) == pytest.approx(10.0)


def test_until_the_server_answers_one_request_at_a_time():
    async def scenario(loop):
        limiter = RateLimiter(max_concurrency=4, clock=loop.time)
        peaks: list[int] = []

        async def one() -> None:
            async with limiter.permit(1) as permit:
                peaks.append(limiter.in_flight)
                await asyncio.sleep(1.0)
                permit.record_headers(None)

        await asyncio.gather(*(one() for _ in range(9)))
        return peaks, loop.time()

    peaks, _ = run_virtual(scenario)
    assert peaks[0] == 1 and max(peaks) == 4


def test_server_headers_hold_requests_back_without_flags():
    async def scenario(loop):
        limiter = RateLimiter(max_concurrency=8, clock=loop.time)
        answers = iter([_tokens(6000, 2000)])
        # The server has 6000 tokens a minute (100 a second) and reports 2000 left after the first request.
        return await _starts(loop, limiter, [1000] * 5, answer=lambda permit: next(answers, None))

    # After the first answer: 2000 left, so two go at once, the next ones 10 s apart.
    assert run_virtual(scenario) == [0.0, 0.0, 0.0, 10.0, 20.0]


def test_an_answer_for_an_early_request_counts_what_was_sent_after_it():
    async def scenario(loop):
        limiter = RateLimiter(max_concurrency=8, clock=loop.time)
        first = limiter.permit(1000)
        async with first:
            first.record_headers(_tokens(6000, 5000))
        early = limiter.permit(1000)
        await early.__aenter__()  # booked at t = 0; the server says 4000 left when it admits it
        later = [limiter.permit(1000) for _ in range(2)]
        for permit in later:  # booked after it, not yet counted by the server
            await permit.__aenter__()
        early.record_headers(_tokens(6000, 4000))
        for permit in (early, *later):
            await permit.__aexit__(None, None, None)
        t0 = loop.time()
        async with limiter.permit(3000):
            return loop.time() - t0

    # 4000 - 2 x 1000 booked since = 2000 left: 3000 tokens need 10 s more.
    assert run_virtual(scenario) == pytest.approx(10.0)


def test_no_refill_is_assumed_between_booking_and_answer():
    async def scenario(loop):
        limiter = RateLimiter(max_concurrency=8, clock=loop.time)
        first = limiter.permit(1000)
        async with first:
            first.record_headers(_tokens(6000, 5000))
        slow = limiter.permit(1000)
        await slow.__aenter__()
        # Answered 5 s after it was booked; the server may have counted it just before answering.
        await asyncio.sleep(5.0)
        slow.record_headers(_tokens(6000, 0))
        await slow.__aexit__(None, None, None)
        t0 = loop.time()
        async with limiter.permit(500):
            return loop.time() - t0

    # 0 left at the answer (not 0 + 5 s x 100 a second): 500 tokens need 5 s from then.
    assert run_virtual(scenario) == pytest.approx(5.0)


def test_an_answer_counts_what_was_still_in_flight_when_its_request_was_booked():
    async def scenario(loop):
        limiter = RateLimiter(max_concurrency=8, clock=loop.time)
        first = limiter.permit(1000)
        async with first:
            first.record_headers(_tokens(6000, 5000))
        overtaken = limiter.permit(2000)
        await overtaken.__aenter__()  # booked first, but reaches the server after the next one
        quick = limiter.permit(1000)
        await quick.__aenter__()
        quick.record_headers(_tokens(6000, 4000))  # the server has not counted `overtaken` yet
        await quick.__aexit__(None, None, None)
        t0 = loop.time()
        async with limiter.permit(3000):
            waited = loop.time() - t0
        await overtaken.__aexit__(None, None, None)
        return waited

    # 4000 - 2000 still to be charged = 2000 left: 3000 tokens need 10 s more.
    assert run_virtual(scenario) == pytest.approx(10.0)


def test_a_429_pauses_every_new_start_and_counts_against_the_wait_budget():
    async def scenario(loop):
        limiter = RateLimiter(max_concurrency=8, max_wait_s=100, clock=loop.time)
        async with limiter.permit() as permit:
            permit.record_headers(None)
            assert permit.record_rate_limited(30.0) is None
        t0 = loop.time()

        async def one() -> None:
            async with limiter.permit():
                pass

        await asyncio.gather(*(one() for _ in range(3)))
        return loop.time() - t0, limiter.waited_s, limiter.waited_429_s

    waited, total, for_429s = run_virtual(scenario)
    assert waited == pytest.approx(30.0)
    assert total == pytest.approx(30.0) and for_429s == pytest.approx(30.0)  # one head waited; the others queued


def test_a_429_without_retry_after_backs_off():
    async def scenario(loop):
        limiter = RateLimiter(backoff=Backoff(base_s=4.0, max_s=4.0), clock=loop.time)
        async with limiter.permit() as permit:
            permit.record_headers(None)
            permit.record_rate_limited(None)
        t0 = loop.time()
        async with limiter.permit():
            return loop.time() - t0

    assert 2.0 <= run_virtual(scenario) <= 4.0  # equal jitter: half fixed, half random


def test_a_wait_past_the_budget_is_the_reason_to_stop_naming_the_limit():
    async def scenario(loop):
        limiter = RateLimiter(max_wait_s=100, clock=loop.time)
        async with limiter.permit() as permit:
            permit.record_headers(None)
            within = permit.record_rate_limited(60.0)
        async with limiter.permit() as permit:  # waits the 60 s out
            beyond = permit.record_rate_limited(50.0, _tokens(60_000, 0))
        async with limiter.permit() as permit:  # no pause was taken for the refused wait
            hours = permit.record_rate_limited(5 * 3600.0)
        return within, beyond, hours, limiter.waited_429_s

    within, beyond, hours, waited = run_virtual(scenario)
    assert within is None and waited == pytest.approx(60.0)
    assert "the tokens-per-minute limit (60,000)" in beyond and "--rate-limit-wait" in beyond
    assert "5.0 h" in hours and "the rate limit" in hours


def test_a_refused_request_gives_its_tokens_back_to_the_flag_bucket():
    async def scenario(loop):
        limiter = RateLimiter(tpm=6000, clock=loop.time)
        async with limiter.permit(6000) as permit:
            permit.record_headers(None)
            permit.record_rate_limited(0.0)
        t0 = loop.time()
        async with limiter.permit(6000):
            return loop.time() - t0

    assert run_virtual(scenario) == 0.0


def test_holds_are_reported_when_they_start_and_end():
    async def scenario(loop):
        heard: list[float] = []
        limiter = RateLimiter(tpm=600, clock=loop.time, on_hold=heard.append)  # 10 tokens a second
        await _starts(loop, limiter, [600, 300])
        return heard

    assert run_virtual(scenario) == [pytest.approx(30.0), 0.0]


def test_rate_limited_halves_concurrency_once_per_wave_and_recovers_gradually():
    async def scenario(loop):
        limiter = RateLimiter(max_concurrency=8, clock=loop.time)
        async with limiter.permit() as permit:
            permit.record_headers(None)
        wave = [limiter.permit() for _ in range(3)]
        for permit in wave:
            await permit.__aenter__()
        for permit in wave:  # three 429s from requests that were in flight together
            permit.record_rate_limited(0.0)
            await permit.__aexit__(None, None, None)
        after_wave = limiter.concurrency_limit
        for _ in range(4):  # later 429s, one at a time, keep halving down to 1
            async with limiter.permit() as permit:
                permit.record_rate_limited(0.0)
        at_floor = limiter.concurrency_limit
        limits = []
        for _ in range(40):
            async with limiter.permit():
                pass
            limits.append(limiter.concurrency_limit)
        return after_wave, at_floor, limits

    after_wave, at_floor, limits = run_virtual(scenario)
    assert after_wave == 4
    assert at_floor == 1
    assert limits == sorted(limits) and limits[-1] == 8  # monotone recovery to the cap, never past it
    assert limits.index(8) > 20  # gradual: back to 8 only after many successes
    assert all(b - a <= 1 for a, b in zip(limits, limits[1:], strict=False))


def test_slots_go_to_requests_in_arrival_order():
    async def scenario(loop):
        limiter = RateLimiter(max_concurrency=1, clock=loop.time)
        order: list[str] = []

        async def one(name: str) -> None:
            async with limiter.permit():
                order.append(name)

        first = limiter.permit()
        await first.__aenter__()
        first.record_headers(None)
        waiting = asyncio.create_task(one("waiting"))
        await asyncio.sleep(0)  # it queues for the one slot
        await first.__aexit__(None, None, None)
        await one("later")  # arrives once the slot is free, before the waiting task has run again
        await waiting
        return order

    assert run_virtual(scenario) == ["waiting", "later"]


def test_a_cancelled_waiter_gives_up_its_place():
    async def scenario(loop):
        limiter = RateLimiter(max_concurrency=1, clock=loop.time)
        first = limiter.permit()
        await first.__aenter__()
        first.record_headers(None)
        doomed = asyncio.create_task(limiter.permit().__aenter__())
        await asyncio.sleep(0)
        doomed.cancel()
        await first.__aexit__(None, None, None)
        async with limiter.permit():
            return limiter.in_flight

    assert run_virtual(scenario) == 1


def test_a_reduced_limit_caps_requests_in_flight():
    async def scenario(loop):
        limiter = RateLimiter(max_concurrency=8, clock=loop.time)
        async with limiter.permit() as permit:
            permit.record_headers(None)
            permit.record_rate_limited(0.0)
        peak = 0

        async def hold():
            nonlocal peak
            async with limiter.permit():
                peak = max(peak, limiter.in_flight)
                await asyncio.sleep(0.05)

        await asyncio.gather(*(hold() for _ in range(12)))
        return peak

    assert run_virtual(scenario) <= 5  # limit 4 after the 429, plus at most one slot won back during the run


def test_a_limiter_serves_successive_event_loops():
    limiter = RateLimiter(rpm=60_000, max_concurrency=2)

    async def use():
        async def one():
            async with limiter.permit(10) as permit:
                permit.record_headers(None)
                await asyncio.sleep(0.01)

        await asyncio.gather(*(one() for _ in range(4)))
        return limiter.in_flight

    assert run(use()) == 0
    assert run(use()) == 0  # a second asyncio.run reuses the same limiter


def _png(width: int, height: int) -> bytes:
    return b"\x89PNG\r\n\x1a\n" + b"\x00\x00\x00\rIHDR" + struct.pack(">II", width, height) + b"\x08\x02\x00\x00\x00"


def _jpeg(width: int, height: int) -> bytes:
    app0 = b"\xff\xe0" + struct.pack(">H", 16) + b"JFIF\x00" + b"\x00" * 9
    sof = b"\xff\xc0" + struct.pack(">HBHH", 17, 8, height, width) + b"\x03" + b"\x00" * 9
    return b"\xff\xd8" + app0 + sof + b"\xff\xd9"


@pytest.mark.parametrize("encode", [_png, _jpeg])
def test_high_detail_images_are_counted_by_their_tiles(encode):
    body = {"messages": [{"role": "user", "content": [image_part(encode(2048, 1024), detail="high")]}]}
    # 2048 x 1024 scales to 1536 x 768: 3 x 2 tiles of 170 tokens, plus 85.
    assert estimate_request_tokens(body) == 4 + 85 + 6 * 170 + DEFAULT_COMPLETION_TOKENS
    unreadable = {"messages": [{"role": "user", "content": [image_part(b"GIF89a", detail="auto")]}]}
    assert estimate_request_tokens(unreadable) == 4 + IMAGE_TOKENS_HIGH_DETAIL + DEFAULT_COMPLETION_TOKENS
