"""Reading a provider's rate-limit headers and 429 bodies."""

from __future__ import annotations

import pytest

from mapgpt_cli.llm.ratelimit_headers import (
    LimitHeaders,
    LimitState,
    describe_limit,
    is_quota_error,
    limit_headers,
    parse_duration,
)


@pytest.mark.parametrize(
    ("text", "seconds"),
    [("6m0s", 360.0), ("1s", 1.0), ("120ms", 0.12), ("1.5s", 1.5), ("1h2m3s", 3723.0), ("20", 20.0), ("0s", 0.0)],
)
def test_reset_durations(text, seconds):
    assert parse_duration(text) == pytest.approx(seconds)


@pytest.mark.parametrize("text", [None, "", "soon", "5x", "-3", "1s junk", "m5"])
def test_unreadable_durations_are_none(text):
    assert parse_duration(text) is None


def test_headers_of_both_limits():
    headers = {
        "x-ratelimit-limit-requests": "500",
        "x-ratelimit-remaining-requests": "499",
        "x-ratelimit-reset-requests": "120ms",
        "x-ratelimit-limit-tokens": "60000",
        "x-ratelimit-remaining-tokens": "0",
        "x-ratelimit-reset-tokens": "6m0s",
    }
    parsed = limit_headers(headers)
    assert parsed == LimitHeaders(requests=LimitState(500, 499, 0.12), tokens=LimitState(60000, 0, 360.0))
    assert parsed.exhausted() == "tokens"
    assert describe_limit(parsed) == "the tokens-per-minute limit (60,000)"


def test_missing_or_broken_headers():
    assert limit_headers({}) is None
    assert limit_headers({"x-ratelimit-limit-tokens": "many", "x-ratelimit-remaining-tokens": "3"}) is None
    only_tokens = limit_headers({"x-ratelimit-limit-tokens": "100", "x-ratelimit-remaining-tokens": "250"})
    assert only_tokens == LimitHeaders(tokens=LimitState(100, 100, None))  # never more left than the limit
    assert describe_limit(None) == "the rate limit" and describe_limit(only_tokens) == "the rate limit"


def test_quota_errors_by_code_or_type():
    assert is_quota_error({"error": {"code": "insufficient_quota", "type": "x"}})
    assert is_quota_error({"error": {"code": None, "type": "insufficient_quota"}})
    assert not is_quota_error({"error": {"code": "rate_limit_exceeded", "type": "requests"}})
    assert not is_quota_error(None) and not is_quota_error({"error": "quota"}) and not is_quota_error([1])
