"""Wire the MapGPT agent to its backend: a Chat Completions client with cache and limits, or the heuristic."""

from __future__ import annotations

import math
import os
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

from mapgpt_cli.agent.mapgpt import MapGPTAgent, MapGPTConfig
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.llm.cache import ResponseCache, default_cache_path
from mapgpt_cli.llm.client import ChatClient, resolve_api_key, resolve_base_url
from mapgpt_cli.llm.models import load_prices, resolve_model
from mapgpt_cli.llm.ratelimit import RateLimiter

if TYPE_CHECKING:
    from mapgpt_cli.agent.factory import AgentHandle, AgentOptions

CACHE_FILE = "responses.sqlite"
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


def build_model_agent(options: AgentOptions, *, data_dir: Path, dataset: str, max_concurrency: int) -> AgentHandle:
    """MapGPT on the model `options.llm` names, or on the no-model heuristic backend."""
    from mapgpt_cli.agent.factory import AgentHandle

    if options.llm == "heuristic":
        from mapgpt_cli.agent.heuristic import heuristic_agent

        overrides = {
            "map_mode": options.map_mode,
            "planning": options.planning,
            "stop_after": options.stop_after,
            "output": options.output,
            "captions": options.captions_file,
        }
        return AgentHandle(agent=heuristic_agent(data_dir, dataset, **overrides))

    prices = load_prices(options.prices_file) if options.prices_file else None
    spec = resolve_model(options.llm, prices)
    config = MapGPTConfig.for_model(
        spec,
        data_dir,
        dataset=dataset,
        observations=options.observations,
        output=options.output,
        map_mode=options.map_mode,
        planning=options.planning,
        stop_after=options.stop_after,
        max_tokens=options.max_tokens,
        images_dir=options.images_dir,
        captions=options.captions_file,
        image_limit=options.image_limit,
    )
    base_url = resolve_base_url(options.base_url)
    api_key = resolve_api_key(options.api_key_env, base_url=base_url)
    backoff_s = backoff_base_s()
    cache = None
    if options.cache_mode != "off":
        cache = ResponseCache(cache_path(options.cache_dir), create=options.cache_mode != "read-only")
    limiter = RateLimiter(rpm=options.rpm, tpm=options.tpm, max_concurrency=max_concurrency)
    client = ChatClient(
        base_url,
        api_key,
        cache=cache,
        cache_mode=options.cache_mode,
        timeout_s=options.timeout_s,
        max_attempts=options.max_attempts,
        max_retry_time_s=options.max_retry_time_s,
        max_connections=max_concurrency,
        rate_limiter=limiter,
        backoff_base_s=backoff_s,
        refresh_cache=options.cache_refresh,
    )

    async def aclose() -> None:
        await client.aclose()
        if cache is not None:
            cache.close()

    return AgentHandle(
        agent=MapGPTAgent(config, client, spec),
        aclose=aclose,
        stats=lambda: {"llm": asdict(client.stats)},
        model=spec.model,
    )
