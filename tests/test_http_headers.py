"""The one Retry-After parser shared by the LLM client and the downloader."""

from email.utils import formatdate

import httpx
import pytest

from mapgpt_cli.http_headers import parse_retry_after, retry_after_from


def test_parse_retry_after_forms():
    now = 1_700_000_000.0
    assert parse_retry_after("3") == 3.0
    assert parse_retry_after(" 1.5 ") == 1.5
    assert parse_retry_after("-2") == 0.0
    assert parse_retry_after(formatdate(now + 7, usegmt=True), now_epoch_s=now) == pytest.approx(7.0)
    assert parse_retry_after(formatdate(now - 7, usegmt=True), now_epoch_s=now) == 0.0
    assert parse_retry_after("soon") is None
    assert parse_retry_after(None) is None
    assert parse_retry_after("nan") is None


def test_milliseconds_header_wins_and_names_are_case_insensitive():
    assert retry_after_from(httpx.Headers({"Retry-After-Ms": "250", "Retry-After": "9"})) == 0.25
    assert retry_after_from(httpx.Headers({"Retry-After": "2"})) == 2.0
    assert retry_after_from(httpx.Headers({"retry-after-ms": "x", "Retry-After": "4"})) == 4.0
    assert retry_after_from(httpx.Headers({})) is None
