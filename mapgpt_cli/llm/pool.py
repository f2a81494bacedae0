"""Clients shared by many runs in one process (a sweep's cells): one budget and one cache per model server.

Per base URL there is one rate limiter (requests, tokens, requests in flight) and one response
cache, so cells that talk to the same server never compete for its limits as separate runs
would. Per (base URL, model) there is one ChatClient on them: a client also remembers which
request parameters its model refused (llm/params.py), and one model's refusals must not change
another's requests. Every client is reached through a `DedupBackend`, which sends a request
that is already on its way once: the second asker waits for the first answer (the cache key is
the request, so this is the same question), and both get it.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, replace

from mapgpt_cli.config import ClientConfig
from mapgpt_cli.llm.cache import ResponseCache, request_key
from mapgpt_cli.llm.client import ChatClient, resolve_base_url
from mapgpt_cli.llm.connect import chat_client, open_cache, rate_limiter
from mapgpt_cli.llm.models import ModelSpec
from mapgpt_cli.llm.ratelimit import RateLimiter
from mapgpt_cli.llm.types import ChatRequest, ChatResponse


@dataclass
class DedupStats:
    """How many answers were shared with a request that asked the same while it was on its way."""

    shared: int = 0


class DedupBackend:
    """A client's `complete`, with identical requests in flight at once sent only once."""

    def __init__(self, client: ChatClient) -> None:
        self.client = client
        self.stats = DedupStats()
        self._in_flight: dict[str, asyncio.Future[ChatResponse]] = {}

    async def complete(self, request: ChatRequest) -> ChatResponse:
        """The client's answer; a request equal to one in flight waits for that one's answer instead."""
        request = self.client.prepare(request)
        key = request_key(request, self.client.base_url)
        waiting = self._in_flight.get(key)
        if waiting is not None:
            response = await asyncio.shield(waiting)
            self.stats.shared += 1
            # Served without a request of its own: it costs what a cache hit costs.
            return replace(response, cache_hit=True, retries=0)
        future: asyncio.Future[ChatResponse] = asyncio.get_running_loop().create_future()
        self._in_flight[key] = future
        try:
            response = await self.client.complete(request)
        except BaseException as exc:
            # The same question meets the same failure (asked once, failed once); a cancelled asker
            # leaves its waiters cancelled, as the run that cancels it is ending anyway.
            future.set_exception(exc if isinstance(exc, Exception) else asyncio.CancelledError())
            future.exception()  # retrieved here, so an unawaited future does not warn
            raise
        else:
            future.set_result(response)
            return response
        finally:
            del self._in_flight[key]


@dataclass(frozen=True)
class PooledClient:
    """A shared client and the de-duplicating backend an agent talks to."""

    client: ChatClient
    backend: DedupBackend


class ClientPool:
    """The clients of one process, made on first use: `pool.get(client_config, spec)`; `await pool.aclose()`."""

    def __init__(self, *, max_connections: int) -> None:
        self.max_connections = max_connections
        self._servers: dict[str, tuple[ResponseCache | None, RateLimiter]] = {}
        self._clients: dict[tuple[str, str, str], PooledClient] = {}

    def get(self, config: ClientConfig, spec: ModelSpec) -> PooledClient:
        """The client for `config`'s server, `spec`'s model and system-message mode (the first config of a server sets its limits)."""
        base_url = resolve_base_url(config.base_url).rstrip("/")
        # The system message's place changes the requests: a client per mode, as per model.
        key = (base_url, spec.model, str(config.system_message))
        if key not in self._clients:
            if base_url not in self._servers:
                limiter = rate_limiter(config, max_connections=self.max_connections)
                self._servers[base_url] = (open_cache(config), limiter)
            client, _ = chat_client(
                config, max_connections=self.max_connections, spec=spec, shared=self._servers[base_url]
            )
            self._clients[key] = PooledClient(client, DedupBackend(client))
        return self._clients[key]

    @property
    def clients(self) -> list[PooledClient]:
        return list(self._clients.values())

    async def aclose(self) -> None:
        """Close every client, then every cache."""
        for pooled in self._clients.values():
            await pooled.client.aclose()
        for cache, _ in self._servers.values():
            if cache is not None:
                cache.close()
        self._clients.clear()
        self._servers.clear()
