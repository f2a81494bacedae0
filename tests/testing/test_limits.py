"""ProviderLimits: an OpenAI-style token bucket with headers, a headerless variant, a quota; and over HTTP."""

from __future__ import annotations

import httpx
import pytest

from mapgpt_cli.testing import ProviderLimits, ScriptedChatServer, request_cost
from mapgpt_cli.testing.limits import format_reset


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def _body(chars: int, max_tokens: int = 100) -> dict:
    return {"messages": [{"role": "user", "content": "x" * chars}], "max_tokens": max_tokens}


def test_cost_is_prompt_characters_over_four_plus_the_completion_limit():
    assert request_cost(_body(400, 100)) == 200
    assert request_cost({"messages": [{"role": "user", "content": "x" * 9}], "max_completion_tokens": 5}) == 8


@pytest.mark.parametrize(("seconds", "text"), [(0.12, "120ms"), (1.5, "1.5s"), (360, "6m0s"), (1, "1s")])
def test_reset_format(seconds, text):
    assert format_reset(seconds) == text


def test_bucket_admits_a_minute_then_refuses_with_the_wait_and_headers():
    clock = Clock()
    limits = ProviderLimits(tpm=600, clock=clock)  # 10 tokens a second
    first = limits.admit(_body(1600, 100))  # 500 tokens
    assert first.admitted and first.headers["x-ratelimit-remaining-tokens"] == "100"
    assert first.headers["x-ratelimit-limit-tokens"] == "600" and first.headers["x-ratelimit-reset-tokens"] == "50s"
    refused = limits.admit(_body(400, 100))  # 200 tokens, 100 left: 10 s short
    assert not refused.admitted and refused.retry_after_s == pytest.approx(10.0)
    assert refused.headers["Retry-After"] == "10" and refused.headers["retry-after-ms"] == "10000"
    assert "x-ratelimit-remaining-tokens" in refused.headers
    clock.now += 10
    assert limits.admit(_body(400, 100)).admitted
    assert (limits.counters.admitted, limits.counters.refused, limits.counters.tokens_admitted) == (2, 1, 700)


def test_headerless_limits_say_only_retry_after():
    clock = Clock()
    limits = ProviderLimits(tpm=600, headers=False, clock=clock)
    assert limits.admit(_body(2000, 100)).headers == {}
    assert limits.admit(_body(4, 10)).headers == {"Retry-After": "2"}  # 11 tokens short of 0 left: 1.1 s


def test_over_http_429_bodies_and_headers():
    limits = ProviderLimits(tpm=600)
    with ScriptedChatServer(limits=limits) as srv:
        url = f"{srv.base_url}/chat/completions"
        ok = httpx.post(url, json=_body(2000, 100))
        limited = httpx.post(url, json=_body(2000, 100))
        limits.quota_exhausted = True
        quota = httpx.post(url, json=_body(4, 1))
        faults = [r.fault for r in sorted(srv.requests, key=lambda r: r.index)]
    assert ok.status_code == 200 and ok.headers["x-ratelimit-limit-tokens"] == "600"
    assert limited.status_code == 429 and limited.json()["error"]["code"] == "rate_limit_exceeded"
    assert float(limited.headers["retry-after"]) >= 1 and "x-ratelimit-remaining-tokens" in limited.headers
    assert quota.status_code == 429 and quota.json()["error"]["type"] == "insufficient_quota"
    assert faults == [None, "rate_limit", "quota"]
