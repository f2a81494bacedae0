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

__getattr__ = lazy_exports(__name__)
