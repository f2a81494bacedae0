"""One Chat Completions client from a `ClientConfig`: server and key, response cache, rate limiter, retry budget.

`mapgpt run` (agent/llm_setup.py) and `mapgpt views caption` (views/caption_run.py) both build theirs here.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from mapgpt_cli.config import CacheMode, ClientConfig
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.llm.cache import ResponseCache, default_cache_path
from mapgpt_cli.llm.client import ChatClient, resolve_api_key, resolve_base_url
from mapgpt_cli.llm.models import ModelSpec
from mapgpt_cli.llm.params import RequestShape
from mapgpt_cli.llm.ratelimit import RateLimiter
from mapgpt_cli.llm.retry_policy import Backoff

# Seconds of the first retry's backoff (doubling after each failure). Tests and local servers
# set it small; the default suits a hosted API.
BACKOFF_ENV = "MAPGPT_BACKOFF_BASE_S"
DEFAULT_BACKOFF_BASE_S = 1.0
# The cache mode, the retry budget and the system message's place are spelled the same in ClientConfig and ChatClient.
_SAME_NAMED = (
    "cache_mode",
    "timeout_s",
    "connect_timeout_s",
    "max_attempts",
    "max_retry_time_s",
    "refresh_cache",
    "system_message",
)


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
    """The response cache file inside --cache-dir, or the per-user default (one file for every command)."""
    return Path(cache_dir).expanduser() / default_cache_path().name if cache_dir else default_cache_path()


def open_cache(config: ClientConfig) -> ResponseCache | None:
    """The response cache `config` asks for (None with --cache off)."""
    if config.cache_mode is CacheMode.OFF:
        return None
    return ResponseCache(cache_path(config.cache_dir), create=config.cache_mode is not CacheMode.READ_ONLY)


def rate_limiter(config: ClientConfig, *, max_connections: int) -> RateLimiter:
    """The rate limiter of one model server: `config`'s --rpm / --tpm / --rate-limit-wait, the server's headers."""
    return RateLimiter(
        rpm=config.rpm,
        tpm=config.tpm,
        max_concurrency=max_connections,
        max_wait_s=config.rate_limit_wait_s,
        backoff=Backoff(backoff_base_s()),
    )


def chat_client(
    config: ClientConfig,
    *,
    max_connections: int,
    spec: ModelSpec | None = None,
    shared: tuple[ResponseCache | None, RateLimiter] | None = None,
) -> tuple[ChatClient, ResponseCache | None]:
    """The client `config` describes with `max_connections` requests in flight, and its cache (to close after it).

    `spec`: the model, whose table row says which request parameters to start with (llm/params.py).
    `shared`: a cache and a rate limiter other clients use too (a sweep's); then the caller closes the cache.
    """
    base_url = resolve_base_url(config.base_url)
    api_key = resolve_api_key(config.api_key_env, base_url=base_url)
    backoff_s = backoff_base_s()
    if shared is None:
        cache = open_cache(config)
        limiter = rate_limiter(config, max_connections=max_connections)
    else:
        cache, limiter = shared
    same = {name: getattr(config, name) for name in _SAME_NAMED}
    client = ChatClient(
        base_url,
        api_key,
        cache=cache,
        max_connections=max_connections,
        rate_limiter=limiter,
        backoff_base_s=backoff_s,
        shape=None
        if spec is None
        else RequestShape.starting_at(spec.first_response_format, reasoning_model=spec.reasoning),
        **same,
    )
    return client, cache
