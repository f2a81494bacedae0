"""The client against servers that refuse parameters as real ones do (loopback, real HTTP)."""

from __future__ import annotations

import asyncio

import pytest

from mapgpt_cli.config import ClientConfig
from mapgpt_cli.errors import FatalLLMError
from mapgpt_cli.llm.connect import chat_client
from mapgpt_cli.llm.models import resolve_model
from mapgpt_cli.testing import ScriptedChatServer, ServerProfile
from tests.llm._support import fast_client, image_part, run, user_request

SCHEMA = {"type": "object", "properties": {"action": {"type": "string"}}}


def test_llama_cpp_python_json_schema_500_steps_down_once() -> None:
    async def two(base_url: str):
        async with fast_client(base_url) as client:
            first = await client.complete(user_request(response_format="json_schema", json_schema=SCHEMA))
            second = await client.complete(user_request("again", response_format="json_schema", json_schema=SCHEMA))
            return client, first, second

    with ScriptedChatServer(profile=ServerProfile(json_schema_500=True)) as srv:
        client, first, second = run(two(srv.base_url))
        formats = [r.response_format for r in srv.requests]
    assert formats == ["json_schema", "json_object", "json_object"]  # one refused request, never retried as a fault
    assert first.response_format_used == second.response_format_used == "json_object"
    assert client.stats.refused_requests == 1 and client.stats.retries == 0
    assert client.shape.to_json()["adapted"] == ["response_format: json_schema -> json_object"]


def test_reasoning_model_one_refusal_per_parameter_even_with_requests_in_flight() -> None:
    async def many(base_url: str):
        async with fast_client(base_url) as client:
            replies = await asyncio.gather(
                *(client.complete(user_request(f"q{i}", max_tokens=500, reasoning_effort="high")) for i in range(8))
            )
            return client, replies

    with ScriptedChatServer(profile=ServerProfile(reasoning_model=True), latency_s=0.05) as srv:
        client, replies = run(many(srv.base_url))
        statuses = [r.status for r in sorted(srv.requests, key=lambda r: r.received_at)]
        last = srv.requests[-1].body
    assert statuses[:2] == [400, 400] and statuses[2:] == [200] * 8
    assert last is not None and last["max_completion_tokens"] == 500 and "temperature" not in last
    assert last["reasoning_effort"] == "high"
    assert all(r.reasoning_tokens and r.reasoning_tokens < r.completion_tokens for r in replies)  # type: ignore[operator]
    assert client.stats.reasoning_tokens == sum(r.reasoning_tokens or 0 for r in replies)
    assert not client.shape.greedy


def test_images_refused_by_a_text_only_server_end_the_run_after_one_request() -> None:
    request = user_request()
    content = [{"type": "text", "text": "Image 1:"}, image_part(b"\xff\xd8jpeg")]
    request = user_request(content)  # type: ignore[arg-type]

    async def two(base_url: str):
        async with fast_client(base_url) as client:
            with pytest.raises(FatalLLMError) as first:
                await client.complete(request)
            with pytest.raises(FatalLLMError):
                await client.complete(request)  # nothing is sent again
            return str(first.value)

    with ScriptedChatServer(profile=ServerProfile(images_500=True)) as srv:
        message = run(two(srv.base_url))
        assert srv.request_count == 1
    assert "--observations text" in message and "mmproj" in message and "\n" not in message


def test_a_refusal_with_no_rung_left_stops_after_one_request() -> None:
    async def one(base_url: str):
        async with fast_client(base_url) as client:
            await client.complete(user_request(reasoning_effort="low"))

    with ScriptedChatServer(profile=ServerProfile(refused_parameters=("reasoning_effort",))) as srv:
        with pytest.raises(FatalLLMError, match="drop --reasoning-effort"):
            run(one(srv.base_url))
        assert srv.request_count == 1


def test_gpt_4o_2024_05_13_starts_at_json_object() -> None:
    spec = resolve_model("openai:gpt-4o-2024-05-13")

    async def one(base_url: str):
        client, _ = chat_client(ClientConfig(base_url=base_url, cache_mode="off"), max_connections=2, spec=spec)
        async with client:
            await client.complete(user_request(response_format="json_schema", json_schema=SCHEMA))

    with ScriptedChatServer() as srv:
        run(one(srv.base_url))
        assert [r.response_format for r in srv.requests] == ["json_object"]


def test_reasoning_alias_sends_its_parameters_from_the_first_request() -> None:
    spec = resolve_model("gpt-5.1")
    assert spec.model == "gpt-5.1-2025-11-13" and spec.reasoning and spec.price_known

    async def one(base_url: str):
        client, _ = chat_client(ClientConfig(base_url=base_url, cache_mode="off"), max_connections=2, spec=spec)
        async with client:
            await client.complete(user_request(max_tokens=300))

    with ScriptedChatServer(profile=ServerProfile(reasoning_model=True)) as srv:
        run(one(srv.base_url))
        assert [r.status for r in srv.requests] == [200]
