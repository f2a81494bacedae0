"""The clients a sweep shares: one per server and model, one limiter and cache per server, identical requests in flight sent once."""

from __future__ import annotations

import asyncio
import threading

from mapgpt_cli.config import ClientConfig
from mapgpt_cli.llm.models import resolve_model
from mapgpt_cli.llm.pool import ClientPool
from mapgpt_cli.testing import ScriptedChatServer
from tests.llm._support import user_request


class HeldResponder:
    """Answers once released, counting the requests that arrived meanwhile."""

    def __init__(self) -> None:
        self.release = threading.Event()
        self.arrived = threading.Semaphore(0)

    def __call__(self, body):
        self.arrived.release()
        self.release.wait(30)
        return "Thought: the hallway.\nAction: B"


def test_identical_requests_in_flight_together_reach_the_server_once(tmp_path):
    responder = HeldResponder()
    with ScriptedChatServer(responder) as server:
        pool = ClientPool(max_connections=4)
        config = ClientConfig(base_url=server.base_url, cache_mode="off")
        pooled = pool.get(config, resolve_model("openai:scripted-model"))

        async def ask_twice():
            first = asyncio.create_task(pooled.backend.complete(user_request()))
            # The first request is at the server (held there) before the second is asked.
            await asyncio.to_thread(responder.arrived.acquire)
            second = asyncio.create_task(pooled.backend.complete(user_request()))
            # Callbacks run in order: the second task reaches the de-dup table before the server answers.
            asyncio.get_running_loop().call_soon(responder.release.set)
            answers = await asyncio.gather(first, second)
            await pool.aclose()
            return answers

        first, second = asyncio.run(ask_twice())
        assert server.request_count == 1
    assert first.text == second.text
    assert (first.cache_hit, second.cache_hit) == (False, True)
    assert pooled.backend.stats.shared == 1


def test_one_client_per_server_and_model_sharing_the_servers_limiter_and_cache(tmp_path):
    pool = ClientPool(max_connections=3)
    config = ClientConfig(base_url="http://127.0.0.1:9/v1", cache_dir=tmp_path)
    a = pool.get(config, resolve_model("openai:model-a"))
    again = pool.get(config, resolve_model("openai:model-a"))
    b = pool.get(config, resolve_model("openai:model-b"))
    other = pool.get(
        ClientConfig(base_url="http://127.0.0.1:10/v1", cache_dir=tmp_path), resolve_model("openai:model-a")
    )
    assert a is again and a.client is not b.client
    # One budget per server: the two models on one server share the limiter and the cache file.
    assert a.client.rate_limiter is b.client.rate_limiter and a.client.cache is b.client.cache
    assert other.client.rate_limiter is not a.client.rate_limiter
    assert len(pool.clients) == 3
    asyncio.run(pool.aclose())
    assert pool.clients == []
