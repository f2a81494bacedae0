"""ChatClient against a real loopback server: replies, retries per fault, fail-fast 4xx, format fallback."""

from __future__ import annotations

import asyncio
import json
import logging
import socket
import time

import pytest

from mapgpt_cli.errors import ConfigError, FatalLLMError, LLMError
from mapgpt_cli.llm.client import (
    ChatClient,
    ChatRequest,
    resolve_api_key,
    resolve_base_url,
)
from mapgpt_cli.testing import TRANSIENT_FAULTS, FaultPlan, ProviderLimits, ScriptedChatServer, ScriptedHTTPError
from tests.llm._support import API_KEY, fast_client, run, user_request

REPLY_SCHEMA = {
    "type": "object",
    "properties": {"thought": {"type": "string"}, "new_planning": {"type": "string"}, "action": {"type": "string"}},
    "required": ["thought", "new_planning", "action"],
}


async def _one(base_url: str, request: ChatRequest | None = None, **kwargs):
    async with fast_client(base_url, **kwargs) as client:
        response = await client.complete(request or user_request())
        return response, client.stats


def test_text_reply_usage_and_request_body():
    with ScriptedChatServer() as srv:
        response, stats = run(_one(srv.base_url, user_request(max_tokens=120, temperature=0.3)))
        (recorded,) = srv.requests
    assert response.text.splitlines()[-1] == "Action: B"
    assert (response.prompt_tokens, response.completion_tokens) == (recorded.prompt_tokens, recorded.completion_tokens)
    assert response.prompt_tokens > 0 and response.completion_tokens > 0
    assert not response.cache_hit and response.retries == 0 and response.response_format_used == "text"
    assert response.finish_reason == "stop"
    assert recorded.headers["authorization"] == f"Bearer {API_KEY}"
    assert recorded.body["model"] == "scripted-model"
    assert recorded.body["temperature"] == 0.3 and recorded.body["max_tokens"] == 120
    assert "response_format" not in recorded.body
    assert stats.http_calls == 1 and stats.retries == 0


def test_usage_is_optional():
    with ScriptedChatServer(include_usage=False) as srv:
        response, _ = run(_one(srv.base_url))
    assert response.prompt_tokens is None and response.completion_tokens is None
    assert response.text.endswith("Action: B")


def test_local_server_needs_no_key():
    with ScriptedChatServer() as srv:
        response, _ = run(_one(srv.base_url, api_key=None))
        assert "authorization" not in srv.requests[0].headers
    assert response.text.endswith("Action: B")


@pytest.mark.parametrize("fault", TRANSIENT_FAULTS)
def test_each_transient_fault_is_retried(fault):
    plan = FaultPlan(script=(fault, fault), timeout_sleep_s=1.0)
    timeout_s = 0.3 if fault == "timeout" else 2.0
    with ScriptedChatServer(faults=plan) as srv:
        response, stats = run(_one(srv.base_url, timeout_s=timeout_s))
        count = srv.request_count
    assert response.text.endswith("Action: B")
    assert response.retries == 2 and stats.retries == 2
    assert count == 3 and stats.http_calls == 3
    assert stats.rate_limited == (2 if fault == "429" else 0)


def test_retries_are_bounded_by_attempts():
    with ScriptedChatServer(faults=FaultPlan(rate=1.0, kinds=("503",))) as srv:
        with pytest.raises(LLMError) as info:
            run(_one(srv.base_url, max_attempts=3))
        assert srv.request_count == 3
    message = str(info.value)
    assert "after 3 attempts" in message and "503" in message and "\n" not in message


def test_a_server_that_keeps_failing_stops_the_run():
    """After the server has answered once, a run of exhausted requests ends in FatalLLMError."""
    answered = {"n": 0}

    def responder(request):
        answered["n"] += 1
        if answered["n"] > 1:
            raise ScriptedHTTPError(503, "server going down")
        return "Action: B"

    async def go(base_url: str) -> list[type]:
        outcomes = []
        async with fast_client(base_url, max_attempts=2, max_consecutive_failures=3) as client:
            await client.complete(user_request())
            for _ in range(3):
                try:
                    await client.complete(user_request())
                except LLMError as exc:
                    outcomes.append(type(exc))
        return outcomes

    with ScriptedChatServer(responder) as srv:
        outcomes = run(go(srv.base_url))
    # Two failures are the episodes' own API errors; the third in a row stops the run.
    assert outcomes == [LLMError, LLMError, FatalLLMError]


def test_retries_are_bounded_by_total_time():
    # Retry-After asks for 5 s; a 1 s budget means giving up instead of sleeping past it.
    plan = FaultPlan(rate=1.0, kinds=("503",), retry_after_s=5.0)
    with ScriptedChatServer(faults=plan) as srv:
        started = time.monotonic()
        with pytest.raises(LLMError, match="503 server error"):
            run(_one(srv.base_url, max_retry_time_s=1.0))
        elapsed = time.monotonic() - started
        assert srv.request_count == 1
    assert elapsed < 4.5  # it did not sleep the 5 s asked for (a margin for a loaded machine, not a speed test)


def test_429s_spend_no_fault_retry_budget():
    # Two attempts in all for faults, yet eight 429s in a row are waited out and the request succeeds.
    plan = FaultPlan(script=("429",) * 8, retry_after_s=0.0)
    with ScriptedChatServer(faults=plan) as srv:
        response, stats = run(_one(srv.base_url, max_attempts=2, max_retry_time_s=0.0))
        assert srv.request_count == 9
    assert response.text.endswith("Action: B")
    assert stats.rate_limited == 8 and response.retries == 8 and stats.errors == 0


def test_a_fault_after_429s_still_has_its_whole_budget():
    plan = FaultPlan(script=("429", "429", "429", "503"), retry_after_s=0.0)
    with ScriptedChatServer(faults=plan) as srv:
        response, stats = run(_one(srv.base_url, max_attempts=2))
    assert response.text.endswith("Action: B") and stats.rate_limited == 3


def test_a_retry_after_of_hours_stops_the_run_after_one_request_naming_the_limit():
    plan = FaultPlan(script=("429",), retry_after_s=5 * 3600)
    with ScriptedChatServer(faults=plan) as srv:
        with pytest.raises(FatalLLMError) as info:
            run(_one(srv.base_url))
        assert srv.request_count == 1
    message = str(info.value)
    assert "429" in message and "5.0 h" in message and "--rate-limit-wait" in message and "\n" not in message


def test_a_quota_429_stops_at_once_with_the_servers_words():
    with ScriptedChatServer(limits=ProviderLimits(quota_exhausted=True)) as srv:
        with pytest.raises(FatalLLMError) as info:
            run(_one(srv.base_url))
        assert srv.request_count == 1
    message = str(info.value)
    assert "insufficient_quota" in message and "exceeded your current quota" in message and "\n" not in message


@pytest.mark.parametrize("fault", ["429", "503"])
def test_retry_after_seconds_is_honoured(fault):
    plan = FaultPlan(script=(fault,), retry_after_s=0.4)
    with ScriptedChatServer(faults=plan) as srv:
        response, _ = run(_one(srv.base_url))
        first, second = sorted(srv.requests, key=lambda r: r.index)
    assert response.retries == 1
    assert second.received_at - first.finished_at >= 0.4


def test_retry_after_http_date_is_honoured():
    # An HTTP date has whole seconds: the server sends ceil(now + 1), so the wait lies in [1, 2) s.
    plan = FaultPlan(script=("429",), retry_after_s=1.0, retry_after_as_date=True)
    with ScriptedChatServer(faults=plan) as srv:
        run(_one(srv.base_url))
        first, second = sorted(srv.requests, key=lambda r: r.index)
    assert 0.9 <= second.received_at - first.finished_at < 2.5


@pytest.mark.parametrize("status", [400, 401, 403, 404, 422])
def test_client_errors_fail_fast_with_the_server_message(status):
    def responder(_request):
        raise ScriptedHTTPError(status, "Invalid value for 'temperature':\n must be at most 2.")

    with ScriptedChatServer(responder) as srv:
        with pytest.raises(LLMError) as info:
            run(_one(srv.base_url))
        assert srv.request_count == 1
    message = str(info.value)
    assert f"HTTP {status}" in message
    assert "Invalid value for 'temperature': must be at most 2." in message
    assert "\n" not in message


def test_api_key_never_appears_in_errors_or_logs(caplog):
    # Servers may echo the key back; the client must redact it everywhere.
    def echo_key(request):
        raise ScriptedHTTPError(401, f"Incorrect API key provided: {API_KEY}. Find your key at the dashboard.")

    def flaky_echo(request):
        raise ScriptedHTTPError(500, f"backend rejected token {API_KEY}")

    caplog.set_level(logging.DEBUG, logger="mapgpt.llm")
    with ScriptedChatServer(echo_key) as srv:
        with pytest.raises(LLMError) as refused:
            run(_one(srv.base_url))
    with ScriptedChatServer(flaky_echo) as srv:
        with pytest.raises(LLMError) as exhausted:
            run(_one(srv.base_url, max_attempts=2))
    for text in (str(refused.value), str(exhausted.value), caplog.text):
        assert API_KEY not in text
    assert "Incorrect API key provided: ***" in str(refused.value)
    assert "retrying" in caplog.text  # the retry was logged, redacted


def test_json_schema_is_sent_and_used():
    with ScriptedChatServer() as srv:
        request = user_request(response_format="json_schema", json_schema=REPLY_SCHEMA)
        response, stats = run(_one(srv.base_url, request))
        (recorded,) = srv.requests
    sent = recorded.body["response_format"]
    assert sent["type"] == "json_schema" and sent["json_schema"]["schema"] == REPLY_SCHEMA
    assert response.response_format_used == "json_schema" and stats.fallbacks_response_format == 0
    assert json.loads(response.text)["action"] == "B"


def test_response_format_falls_back_and_remembers_the_level():
    plan = FaultPlan(reject_json_schema=True)
    request = user_request(response_format="json_schema", json_schema=REPLY_SCHEMA)

    async def two_calls(base_url):
        async with fast_client(base_url) as client:
            first = await client.complete(request)
            second = await client.complete(request)
            return first, second, client

    with ScriptedChatServer(faults=plan) as srv:
        first, second, client = run(two_calls(srv.base_url))
        formats = [r.response_format for r in sorted(srv.requests, key=lambda r: r.index)]
    assert formats == ["json_schema", "json_object", "json_object"]
    assert first.response_format_used == second.response_format_used == "json_object"
    assert client.stats.fallbacks_response_format == 1 and client.response_format_level == "json_object"
    assert first.retries == 0  # a fallback is not a retry
    assert json.loads(second.text)["action"] == "B"


def test_response_format_falls_back_to_text():
    plan = FaultPlan(reject_json_schema=True, reject_json_object=True)
    with ScriptedChatServer(faults=plan) as srv:
        request = user_request(response_format="json_schema", json_schema=REPLY_SCHEMA)
        response, stats = run(_one(srv.base_url, request))
        formats = [r.response_format for r in sorted(srv.requests, key=lambda r: r.index)]
    assert formats == ["json_schema", "json_object", "text"]
    assert response.response_format_used == "text" and stats.fallbacks_response_format == 2
    assert response.text.endswith("Action: B")


def test_a_path_that_is_not_chat_completions_is_a_clear_error():
    with ScriptedChatServer() as srv:
        wrong = f"http://127.0.0.1:{srv.port}"  # missing /v1: the server answers 404 with HTML
        with pytest.raises(LLMError, match="is not a Chat Completions API.*HTTP 404.*ends in /v1"):
            run(_one(wrong))
        assert srv.request_count == 1


def test_an_html_page_is_a_clear_error_without_retries():
    with ScriptedChatServer(faults=FaultPlan(script=("html",))) as srv:
        with pytest.raises(LLMError, match="HTML page"):
            run(_one(srv.base_url))
        assert srv.request_count == 1


def test_connection_refused_is_retried_then_reported():
    with socket.socket() as sock:  # a port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    base_url = f"http://127.0.0.1:{port}/v1"
    with pytest.raises(LLMError) as info:
        run(_one(base_url, max_attempts=2))
    message = str(info.value)
    assert "after 2 attempts" in message and "connection failed" in message and base_url in message


def test_requests_run_concurrently_once_the_server_has_answered():
    k = 8

    async def many(base_url):
        async with fast_client(base_url) as client:
            # The first request goes alone (a refusal every request would meet is met once).
            await client.complete(user_request("first"))
            return await asyncio.gather(*(client.complete(user_request(f"{i}")) for i in range(k)))

    with ScriptedChatServer(latency_s=0.3) as srv:
        responses = run(many(srv.base_url))
        assert srv.max_in_flight == k
    assert len(responses) == k


def test_before_the_first_answer_requests_go_one_at_a_time():
    async def many(base_url):
        async with fast_client(base_url) as client:
            return await asyncio.gather(*(client.complete(user_request(f"{i}")) for i in range(4)))

    with ScriptedChatServer(latency_s=0.2) as srv:
        run(many(srv.base_url))
        first, second = sorted(srv.requests, key=lambda r: r.received_at)[:2]
    # The second request arrives only once the first is answered; the others may then overlap.
    assert second.received_at >= first.finished_at


def test_max_connections_caps_requests_in_flight():
    async def many(base_url):
        async with fast_client(base_url, max_connections=3) as client:
            await asyncio.gather(*(client.complete(user_request(f"{i}")) for i in range(9)))

    with ScriptedChatServer(latency_s=0.1) as srv:
        run(many(srv.base_url))
        assert srv.max_in_flight == 3 and srv.request_count == 9


def test_resolve_base_url(monkeypatch):
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)
    assert resolve_base_url(None) == "https://api.openai.com/v1"
    monkeypatch.setenv("OPENAI_BASE_URL", "http://127.0.0.1:9999/v1/")
    assert resolve_base_url(None) == "http://127.0.0.1:9999/v1"
    assert resolve_base_url("http://localhost:8000/v1") == "http://localhost:8000/v1"
    with pytest.raises(ConfigError, match="--base-url"):
        resolve_base_url("localhost:8000")


def test_resolve_api_key(monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.delenv("MY_KEY", raising=False)
    assert resolve_api_key(base_url="http://127.0.0.1:8000/v1") is None
    with pytest.raises(ConfigError, match=r"\$OPENAI_API_KEY"):
        resolve_api_key(base_url="https://api.openai.com/v1")
    with pytest.raises(ConfigError, match=r"\$MY_KEY"):
        resolve_api_key("MY_KEY")
    monkeypatch.setenv("OPENAI_API_KEY", "sk-a")
    monkeypatch.setenv("MY_KEY", "sk-b")
    assert resolve_api_key() == "sk-a"
    assert resolve_api_key("MY_KEY") == "sk-b"


def test_bad_client_settings_are_config_errors():
    with pytest.raises(ConfigError, match="no API key"):
        ChatClient("https://api.openai.com/v1", None)
    with pytest.raises(ConfigError, match="cache mode"):
        ChatClient("http://127.0.0.1:1/v1", None, cache_mode="sometimes")
    with pytest.raises(ConfigError, match="read-only needs"):
        ChatClient("http://127.0.0.1:1/v1", None, cache=None, cache_mode="read-only")


def test_chat_request_validation():
    with pytest.raises(ValueError, match="response_format"):
        user_request(response_format="yaml")
    with pytest.raises(ValueError, match="needs a json_schema"):
        user_request(response_format="json_schema")
    request = ChatRequest("m", [{"role": "user", "content": "hi"}])
    assert isinstance(request.messages, tuple)
