"""The Chat Completions wire format outside the client: request bodies, error bodies, usage counts."""

from __future__ import annotations

import re
from types import TracebackType
from typing import Any, TypeVar

import httpx

from mapgpt_cli.llm.messages import message_text
from mapgpt_cli.llm.types import ChatResponse

_MAX_MESSAGE_CHARS = 300


def one_line(text: str) -> str:
    line = re.sub(r"\s+", " ", text).strip()
    return line if len(line) <= _MAX_MESSAGE_CHARS else line[: _MAX_MESSAGE_CHARS - 3] + "..."


def error_message(response: httpx.Response) -> tuple[str | None, str | None]:
    """(message, param) from an OpenAI-style error body, or (None, None) when it is not one."""
    try:
        body = response.json()
    except ValueError:
        return None, None
    if not isinstance(body, dict):
        return None, None
    error = body.get("error", body.get("detail"))
    if isinstance(error, dict):
        message = error.get("message")
        return (str(message) if message is not None else None), (
            str(error.get("param")) if error.get("param") else None
        )
    if isinstance(error, str):
        return error, None
    if isinstance(error, list) and error:  # FastAPI's validation list: [{"loc": [...], "msg": ...}, ...]
        return str(error), None
    if isinstance(body.get("message"), str):
        return body["message"], None
    return None, None


def is_format_complaint(message: str | None, param: str | None) -> bool:
    if param == "response_format":
        return True
    text = (message or "").lower()
    return any(word in text for word in ("response_format", "json_schema", "json_object", "response format"))


def usage_counts(raw: dict[str, Any]) -> tuple[int | None, int | None]:
    usage = raw.get("usage")
    if not isinstance(usage, dict):
        return None, None

    def count(name: str) -> int | None:
        value = usage.get(name)
        return int(value) if isinstance(value, int | float) and not isinstance(value, bool) else None

    return count("prompt_tokens"), count("completion_tokens")


def _usage_detail(raw: dict[str, Any], details_name: str, name: str) -> int | None:
    usage = raw.get("usage")
    details = usage.get(details_name) if isinstance(usage, dict) else None
    value = details.get(name) if isinstance(details, dict) else None
    return int(value) if isinstance(value, int | float) and not isinstance(value, bool) else None


def cached_tokens(raw: dict[str, Any]) -> int | None:
    """usage.prompt_tokens_details.cached_tokens (OpenAI's prompt caching), None when not reported."""
    return _usage_detail(raw, "prompt_tokens_details", "cached_tokens")


def reasoning_tokens(raw: dict[str, Any]) -> int | None:
    """usage.completion_tokens_details.reasoning_tokens (a reasoning model's hidden thinking), None when not reported."""
    return _usage_detail(raw, "completion_tokens_details", "reasoning_tokens")


def response_from_raw(
    raw: dict[str, Any], *, cache_hit: bool, latency_s: float, retries: int, level: str
) -> ChatResponse:
    """A ChatResponse from a Chat Completions body, for the direct client and the Batch API alike."""
    choice = raw["choices"][0]
    message = choice.get("message") or {}
    prompt_tokens, completion_tokens = usage_counts(raw)
    return ChatResponse(
        text=message_text(message.get("content"), sep=""),
        prompt_tokens=prompt_tokens,
        completion_tokens=completion_tokens,
        cache_hit=cache_hit,
        latency_s=latency_s,
        retries=retries,
        response_format_used=level,
        raw=raw,
        finish_reason=choice.get("finish_reason"),
        cached_prompt_tokens=cached_tokens(raw),
        reasoning_tokens=reasoning_tokens(raw),
    )


_Client = TypeVar("_Client", bound="KeyedHTTPClient")
USER_AGENT = "mapgpt-cli"
DEFAULT_POOL = httpx.Limits(max_connections=100, max_keepalive_connections=20)  # httpx's own default


class KeyedHTTPClient:
    """What the Chat Completions and Batch API clients share: an httpx client, a key to keep out of messages."""

    _http: httpx.AsyncClient
    _api_key: str | None

    def _connect(self, api_key: str | None, timeout: httpx.Timeout, limits: httpx.Limits = DEFAULT_POOL) -> None:
        """Keep the key (to redact it) and open the httpx client that sends it as a Bearer token."""
        self._api_key = api_key or None
        headers = {"User-Agent": USER_AGENT}
        if self._api_key:
            headers["Authorization"] = f"Bearer {self._api_key}"
        self._http = httpx.AsyncClient(headers=headers, timeout=timeout, limits=limits, follow_redirects=False)

    async def __aenter__(self: _Client) -> _Client:
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        await self._http.aclose()

    def _redact(self, text: str) -> str:
        return text.replace(self._api_key, "***") if self._api_key else text
