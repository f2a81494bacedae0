"""Chat Completions: the request and response records, the async client, the cache, rate limits, models and cost.

What other layers and users may import from `mapgpt_cli.llm`; names load on first use, so
importing the package stays light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mapgpt_cli._lazy import lazy_exports

if TYPE_CHECKING:
    from mapgpt_cli.llm.cache import CACHE_MODES as CACHE_MODES
    from mapgpt_cli.llm.cache import ResponseCache as ResponseCache
    from mapgpt_cli.llm.cache import default_cache_path as default_cache_path
    from mapgpt_cli.llm.client import ChatClient as ChatClient
    from mapgpt_cli.llm.client import resolve_api_key as resolve_api_key
    from mapgpt_cli.llm.client import resolve_base_url as resolve_base_url
    from mapgpt_cli.llm.cost import cost_usd as cost_usd
    from mapgpt_cli.llm.messages import message_text as message_text
    from mapgpt_cli.llm.models import BUILTIN_MODELS as BUILTIN_MODELS
    from mapgpt_cli.llm.models import ModelSpec as ModelSpec
    from mapgpt_cli.llm.models import resolve_model as resolve_model
    from mapgpt_cli.llm.ratelimit import RateLimiter as RateLimiter
    from mapgpt_cli.llm.types import RESPONSE_FORMATS as RESPONSE_FORMATS
    from mapgpt_cli.llm.types import ChatRequest as ChatRequest
    from mapgpt_cli.llm.types import ChatResponse as ChatResponse
    from mapgpt_cli.llm.types import ClientStats as ClientStats

_EXPORTS = {
    "BUILTIN_MODELS": "mapgpt_cli.llm.models",
    "CACHE_MODES": "mapgpt_cli.llm.cache",
    "ChatClient": "mapgpt_cli.llm.client",
    "ChatRequest": "mapgpt_cli.llm.types",
    "ChatResponse": "mapgpt_cli.llm.types",
    "ClientStats": "mapgpt_cli.llm.types",
    "ModelSpec": "mapgpt_cli.llm.models",
    "RESPONSE_FORMATS": "mapgpt_cli.llm.types",
    "RateLimiter": "mapgpt_cli.llm.ratelimit",
    "ResponseCache": "mapgpt_cli.llm.cache",
    "cost_usd": "mapgpt_cli.llm.cost",
    "default_cache_path": "mapgpt_cli.llm.cache",
    "message_text": "mapgpt_cli.llm.messages",
    "resolve_api_key": "mapgpt_cli.llm.client",
    "resolve_base_url": "mapgpt_cli.llm.client",
    "resolve_model": "mapgpt_cli.llm.models",
}

__all__ = [
    "BUILTIN_MODELS",
    "CACHE_MODES",
    "ChatClient",
    "ChatRequest",
    "ChatResponse",
    "ClientStats",
    "ModelSpec",
    "RESPONSE_FORMATS",
    "RateLimiter",
    "ResponseCache",
    "cost_usd",
    "default_cache_path",
    "message_text",
    "resolve_api_key",
    "resolve_base_url",
    "resolve_model",
]

__getattr__ = lazy_exports(__name__, _EXPORTS)
