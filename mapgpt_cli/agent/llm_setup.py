"""Wire the MapGPT agent to its backend: a Chat Completions client with cache and limits, or the heuristic."""

from __future__ import annotations

import math
import os
from dataclasses import asdict
from pathlib import Path

from mapgpt_cli.agent.handle import AgentHandle
from mapgpt_cli.agent.mapgpt import MapGPTAgent, MapGPTConfig
from mapgpt_cli.config import BASELINE_LLMS, CacheMode, ClientConfig, RunConfig
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.llm.batching import BatchSettings, LockstepBackend
from mapgpt_cli.llm.cache import ResponseCache, default_cache_path
from mapgpt_cli.llm.client import ChatClient, resolve_api_key, resolve_base_url
from mapgpt_cli.llm.models import batch_priced, load_prices, resolve_model
from mapgpt_cli.llm.ratelimit import RateLimiter

CACHE_FILE = "responses.sqlite"
_SAME_NAMED = ("cache_mode", "timeout_s", "max_attempts", "max_retry_time_s", "refresh_cache")
# Seconds of the first retry's backoff (doubling after each failure). Tests and local servers
# set it small; the default suits a hosted API.
BACKOFF_ENV = "MAPGPT_BACKOFF_BASE_S"
DEFAULT_BACKOFF_BASE_S = 1.0


def backoff_base_s() -> float:
    """The client's backoff base from $MAPGPT_BACKOFF_BASE_S, else the default."""
    text = os.environ.get(BACKOFF_ENV, "").strip()
    if not text:
        return DEFAULT_BACKOFF_BASE_S
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0):
        raise ConfigError(f"${BACKOFF_ENV} must be a number of seconds of 0 or more, got {text!r}")
    return value


def cache_path(cache_dir: Path | None) -> Path:
    """The response cache file inside --cache-dir, or the per-user default."""
    return Path(cache_dir).expanduser() / CACHE_FILE if cache_dir else default_cache_path()


def build_model_agent(config: RunConfig, *, data_dir: Path, batch: BatchSettings | None = None) -> AgentHandle:
    """MapGPT on the model `config.agent.llm` names (through the Batch API with `batch`), or on the heuristic."""
    agent = config.agent
    if agent.llm == "heuristic":
        from mapgpt_cli.agent.heuristic import heuristic_agent  # its tables load only for this agent

        # The heuristic reads text and writes text; of the prompt flags it follows these.
        followed = ("map_mode", "planning", "stop_after", "output", "captions", "objects")
        overrides = {k: v for k, v in MapGPTConfig.overrides_from(agent).items() if k in followed}
        return AgentHandle(agent=heuristic_agent(data_dir, config.dataset.value, **overrides))

    prices = load_prices(config.client.prices_file) if config.client.prices_file else None
    spec = resolve_model(agent.llm, prices, agents=(*BASELINE_LLMS, "heuristic"))
    mapgpt = MapGPTConfig.for_model(spec, data_dir, dataset=config.dataset.value, **MapGPTConfig.overrides_from(agent))
    client, cache = _chat_client(config.client, max_concurrency=config.max_concurrency)
    lockstep = None
    if batch is not None:
        api_key = resolve_api_key(config.client.api_key_env, base_url=client.base_url)
        lockstep = LockstepBackend.over(client, api_key, batch)

    async def aclose() -> None:
        if lockstep is not None:
            await lockstep.aclose()
        await client.aclose()
        if cache is not None:
            cache.close()

    if lockstep is not None:
        # Costs at the Batch API rate; the direct client only serves the response cache.
        return AgentHandle(
            agent=MapGPTAgent(mapgpt, lockstep, batch_priced(spec)),
            aclose=aclose,
            stats=lambda: {"llm": asdict(client.stats), "batch": lockstep.stats_dict()},
            tracker=lockstep,
        )
    return AgentHandle(
        agent=MapGPTAgent(mapgpt, client, spec),
        aclose=aclose,
        stats=lambda: {"llm": asdict(client.stats)},
        model=spec.model,
    )


def _chat_client(options: ClientConfig, *, max_concurrency: int) -> tuple[ChatClient, ResponseCache | None]:
    """The Chat Completions client `options` describe, and the response cache it writes (to close after it)."""
    base_url = resolve_base_url(options.base_url)
    api_key = resolve_api_key(options.api_key_env, base_url=base_url)
    backoff_s = backoff_base_s()
    cache = None
    if options.cache_mode is not CacheMode.OFF:
        cache = ResponseCache(cache_path(options.cache_dir), create=options.cache_mode is not CacheMode.READ_ONLY)
    limiter = RateLimiter(rpm=options.rpm, tpm=options.tpm, max_concurrency=max_concurrency)
    # The cache mode and the retry budget are spelled the same in ClientConfig and ChatClient.
    same = {name: getattr(options, name) for name in _SAME_NAMED}
    client = ChatClient(
        base_url,
        api_key,
        cache=cache,
        max_connections=max_concurrency,
        rate_limiter=limiter,
        backoff_base_s=backoff_s,
        **same,
    )
    return client, cache
