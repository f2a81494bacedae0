"""Real-tokenizer usage from the loopback server: billed counts and prompt-cache hits over real HTTP."""

from __future__ import annotations

from mapgpt_cli.llm.cost import cost_usd, response_cost_usd
from mapgpt_cli.llm.models import resolve_model
from mapgpt_cli.llm.tokens import CL100K, O200K, count_request_tokens, count_text_tokens, request_token_ids
from mapgpt_cli.llm.types import ChatRequest
from mapgpt_cli.testing.scripted_server import ScriptedChatServer
from mapgpt_cli.testing.token_usage import TokenUsage
from tests.llm._support import OPTIONS_PROMPT, fast_client, image_part, run, user_request

REPLY = "Thought: the kitchen is ahead.\nAction: C"
# About 1500 o200k tokens of text every request of one "conversation" starts with.
LONG_CONTEXT = " ".join(f"Place {i} is a hallway with a rug, a lamp and a door." for i in range(110))


def _system_then(text: str) -> tuple[dict, dict]:
    return ({"role": "system", "content": LONG_CONTEXT}, {"role": "user", "content": text})


def test_usage_is_counted_with_the_models_tokenizer() -> None:
    with ScriptedChatServer(lambda body: REPLY, usage=TokenUsage()) as srv:

        async def go():
            async with fast_client(srv.base_url) as client:
                a = await client.complete(user_request(model="gpt-4o-2024-08-06"))
                b = await client.complete(user_request(model="gpt-4-0613"))
                c = await client.complete(
                    user_request(
                        [{"type": "text", "text": OPTIONS_PROMPT}, image_part(b"x"), image_part(b"y")], model="gpt-4o"
                    )
                )
                return a, b, c

        a, b, c = run(go())
    messages = [{"role": "user", "content": OPTIONS_PROMPT}]
    assert a.prompt_tokens == count_request_tokens(messages, O200K)
    assert b.prompt_tokens == count_request_tokens(messages, CL100K)
    assert c.prompt_tokens == a.prompt_tokens + 2 * 85
    assert a.completion_tokens == count_text_tokens(REPLY, O200K)
    # Short prompts are never cached.
    assert (a.cached_prompt_tokens, b.cached_prompt_tokens, c.cached_prompt_tokens) == (0, 0, 0)


def test_cached_tokens_follow_the_shared_prefix_and_are_billed_exactly() -> None:
    spec = resolve_model("gpt-4o")
    first = ChatRequest(model=spec.model, messages=_system_then("Step 0: which way?"))
    second = ChatRequest(model=spec.model, messages=_system_then("Step 1: which way now?"))
    with ScriptedChatServer(lambda body: REPLY, usage=TokenUsage()) as srv:

        async def go():
            async with fast_client(srv.base_url) as client:
                return await client.complete(first), await client.complete(second), client.stats

        one, two, stats = run(go())
        records = srv.requests
    ids_one = request_token_ids(first.messages, O200K)
    ids_two = request_token_ids(second.messages, O200K)
    shared = next(i for i, (x, y) in enumerate(zip(ids_one, ids_two, strict=False)) if x != y)
    assert shared > 1024
    expected_cached = 1024 + 128 * ((shared - 1024) // 128)
    assert one.cached_prompt_tokens == 0 and two.cached_prompt_tokens == expected_cached
    assert records[1].cached_tokens == expected_cached
    assert stats.cached_prompt_tokens == expected_cached
    uncached = two.prompt_tokens - expected_cached
    assert (
        response_cost_usd(spec, two)
        == (uncached * 2.5 + expected_cached * 1.25 + two.completion_tokens * 10.0) / 1_000_000
    )
    assert response_cost_usd(spec, two) < cost_usd(spec, two.prompt_tokens, two.completion_tokens)


def test_servers_that_do_not_report_cached_tokens_leave_them_unknown() -> None:
    with ScriptedChatServer(lambda body: REPLY, usage=TokenUsage(report_cached=False)) as srv:

        async def go():
            async with fast_client(srv.base_url) as client:
                return await client.complete(user_request())

        response = run(go())
    assert response.cached_prompt_tokens is None
    assert "prompt_tokens_details" not in response.raw["usage"]
