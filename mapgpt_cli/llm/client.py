"""An async OpenAI Chat Completions client with retries, a response cache and format fallback.

Transient failures (5xx, timeouts, dropped connections, malformed bodies) are retried with
exponential backoff and jitter, honouring Retry-After, within a bounded number of attempts and
total time. A 429 spends none of that budget: the rate limiter (llm/ratelimit.py) holds the next
attempt back, and only its run-wide wait budget, or a 429 for an exhausted quota, stops the run.
Other 4xx fail at once with the server's message. Failures that every later request would
repeat (an unreachable server before it ever answered, a URL that is not a Chat Completions API,
a refused key, an unknown model, a read-only cache miss) raise FatalLLMError, which ends a run
instead of one episode. When a server rejects a response_format, the client steps down
json_schema -> json_object -> text and remembers the level that worked. The API key is sent in the Authorization header only: it is redacted from
every error and log line and never reaches the cache.
"""

from __future__ import annotations

import asyncio
import logging
import os
import time
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

import httpx
from tenacity import RetryCallState

from mapgpt_cli.errors import ConfigError, FatalLLMError, LLMError
from mapgpt_cli.http_headers import retry_after_from
from mapgpt_cli.llm.cache import CACHE_MODES, ResponseCache, canonical_request_json, request_key
from mapgpt_cli.llm.ratelimit import RateLimiter, estimate_request_tokens
from mapgpt_cli.llm.ratelimit_headers import is_quota_error, limit_headers
from mapgpt_cli.llm.retry import Backoff, RateLimited, TransientError, budget_spent, failure, retrying
from mapgpt_cli.llm.types import RESPONSE_FORMATS, ChatRequest, ChatResponse, ClientStats
from mapgpt_cli.llm.wire import (
    KeyedHTTPClient,
    cached_tokens,
    error_message,
    is_format_complaint,
    one_line,
    response_format_body,
    response_from_raw,
    usage_counts,
)

log = logging.getLogger("mapgpt.llm")

DEFAULT_BASE_URL = "https://api.openai.com/v1"
BASE_URL_ENV = "OPENAI_BASE_URL"
API_KEY_ENV = "OPENAI_API_KEY"
OPENAI_HOST = "api.openai.com"


def resolve_base_url(flag: str | None = None) -> str:
    """The server: the flag, else $OPENAI_BASE_URL, else the OpenAI API; trailing slash removed."""
    if flag:
        url, source = flag, "--base-url"
    elif os.environ.get(BASE_URL_ENV):
        url, source = os.environ[BASE_URL_ENV], f"${BASE_URL_ENV}"
    else:
        url, source = DEFAULT_BASE_URL, "the default"
    url = url.strip().rstrip("/")
    parts = urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.netloc:
        raise ConfigError(f"base URL {url!r} (from {source}) must look like http://host:port/v1 or https://host/v1")
    return url


def requires_api_key(base_url: str) -> bool:
    """Only the OpenAI API insists on a key; local servers run without one."""
    return (urlsplit(base_url).hostname or "").lower() == OPENAI_HOST


def resolve_api_key(env_name: str | None = None, *, base_url: str = DEFAULT_BASE_URL) -> str | None:
    """The API key from $OPENAI_API_KEY (or the named variable); missing is an error only for api.openai.com."""
    name = env_name or API_KEY_ENV
    key = os.environ.get(name, "").strip() or None
    if key is None and requires_api_key(base_url):
        raise ConfigError(f"no API key: set ${name} (the key is read from the environment, never from a flag)")
    return key


class _FormatRejected(Exception):
    """The server refused the response_format level tried."""


@dataclass
class _RateHeld:
    """What one request spent on rate limits (attempts answered 429, seconds held back): not its fault budget."""

    attempts: int = 0
    seconds: float = 0.0


class ChatClient(KeyedHTTPClient):
    """Sends ChatRequests to one Chat Completions server; use as `async with ChatClient(...) as c:`."""

    def __init__(
        self,
        base_url: str = DEFAULT_BASE_URL,
        api_key: str | None = None,
        *,
        cache: ResponseCache | None = None,
        cache_mode: str = "read-write",
        timeout_s: float = 60,
        max_attempts: int = 6,
        max_connect_attempts: int = 3,
        max_consecutive_failures: int = 5,
        max_retry_time_s: float = 300,
        max_connections: int = 32,
        rate_limiter: RateLimiter | None = None,
        backoff_base_s: float = 1.0,
        backoff_max_s: float = 30.0,
        refresh_cache: bool = False,
    ) -> None:
        if cache_mode not in CACHE_MODES:
            raise ConfigError(f"cache mode must be one of {', '.join(CACHE_MODES)}, not {cache_mode!r}")
        if cache_mode == "read-only" and cache is None:
            raise ConfigError("cache mode read-only needs a response cache file")
        if max_attempts < 1 or max_connect_attempts < 1 or max_connections < 1 or max_retry_time_s < 0:
            raise ConfigError("max attempts and connections must be at least 1")
        if not timeout_s > 0:
            raise ConfigError(
                f"the request timeout (--timeout) must be a positive number of seconds, got {timeout_s:g}"
            )
        self.base_url = base_url.rstrip("/")
        if not api_key and requires_api_key(self.base_url):
            raise ConfigError(f"no API key for {self.base_url}: set ${API_KEY_ENV}")
        self.cache = cache if cache_mode != "off" else None
        self.cache_mode = cache_mode
        self.timeout_s = float(timeout_s)
        self.max_attempts = int(max_attempts)
        # Before the server has ever answered, a refused connection is most likely a wrong URL or
        # a server that is not running: give up after fewer attempts and stop the run.
        self.max_connect_attempts = int(max_connect_attempts)
        # A server that went away mid-run fails every request after its full retry budget; after
        # this many requests in a row have, the run stops instead of recording every remaining
        # episode as an API error one slow retry budget at a time.
        self.max_consecutive_failures = max(1, int(max_consecutive_failures))
        self._consecutive_failures = 0
        # Ask the server even when a reply is cached (new replies still replace the stored ones).
        self.refresh_cache = bool(refresh_cache)
        self.max_retry_time_s = float(max_retry_time_s)
        self.backoff = Backoff(float(backoff_base_s), float(backoff_max_s))
        # Without a shared limiter the client still adapts its concurrency to 429s.
        self.rate_limiter = rate_limiter or RateLimiter(max_concurrency=max_connections, backoff=self.backoff)
        self.stats = ClientStats()
        self._format_floor = 0  # index into RESPONSE_FORMATS of the most structured level that works
        self._answered = False  # has the server given one usable Chat Completions answer yet?
        self._connect(
            api_key,
            httpx.Timeout(self.timeout_s, pool=None),
            httpx.Limits(max_connections=max_connections, max_keepalive_connections=max_connections),
        )

    @property
    def endpoint(self) -> str:
        return f"{self.base_url}/chat/completions"

    @property
    def response_format_level(self) -> str:
        """The most structured response format this server has accepted so far."""
        return RESPONSE_FORMATS[self._format_floor]

    async def complete(self, request: ChatRequest) -> ChatResponse:
        """The reply to one request: from the cache when recorded, else from the server."""
        started = time.monotonic()
        try:
            return await self._complete(request, started)
        except Exception:
            self.stats.errors += 1
            raise

    async def _complete(self, request: ChatRequest, started: float) -> ChatResponse:
        key = None
        if self.cache is not None:
            key = request_key(request, self.base_url)
            # Refreshing only makes sense where new replies can be stored.
            refresh = self.refresh_cache and self.cache_mode == "read-write"
            entry = None if refresh else await self.cache.aget(key)
            if entry is not None:
                self.stats.cache_hits += 1
                return self._response(
                    entry.raw, cache_hit=True, started=started, retries=0, level=entry.response_format_used
                )
            if self.cache_mode == "read-only":
                raise FatalLLMError(
                    f"cache miss in read-only mode for {request.model} request {key[:12]} "
                    f"(cache {self.cache.path}); record it with cache mode read-write"
                )
        level = max(RESPONSE_FORMATS.index(request.response_format), self._format_floor)
        retries = 0
        while True:
            try:
                raw, attempts = await self._post_with_retries(request, RESPONSE_FORMATS[level])
                retries += attempts - 1
                break
            except _FormatRejected:
                # Never raised at the text level, so there is always a next level.
                level += 1
                self.stats.fallbacks_response_format += 1
                self._format_floor = max(self._format_floor, level)
                log.info(
                    "server refused response_format %s; falling back to %s",
                    RESPONSE_FORMATS[level - 1],
                    RESPONSE_FORMATS[level],
                )
        used = RESPONSE_FORMATS[level]
        if self.cache is not None and key is not None and self.cache_mode == "read-write":
            await self.cache.aput(
                key,
                model=request.model,
                base_url=self.base_url,
                response_format_used=used,
                request_json=canonical_request_json(request, self.base_url),
                raw=raw,
            )
        return self._response(raw, cache_hit=False, started=started, retries=retries, level=used)

    def _response(
        self, raw: dict[str, Any], *, cache_hit: bool, started: float, retries: int, level: str
    ) -> ChatResponse:
        return response_from_raw(
            raw, cache_hit=cache_hit, latency_s=time.monotonic() - started, retries=retries, level=level
        )

    def _body(self, request: ChatRequest, level: str) -> dict[str, Any]:
        body: dict[str, Any] = {
            "model": request.model,
            "messages": list(request.messages),
            "temperature": request.temperature,
        }
        if request.max_tokens is not None:
            body["max_tokens"] = request.max_tokens
        response_format = response_format_body(request, level)
        if response_format is not None:
            body["response_format"] = response_format
        return body

    def request_body(self, request: ChatRequest, level: str | None = None) -> dict[str, Any]:
        """The JSON body complete() would POST for this request (at `level`, else the level that works now)."""
        if level is None:
            level = RESPONSE_FORMATS[max(RESPONSE_FORMATS.index(request.response_format), self._format_floor)]
        return self._body(request, level)

    def _stop(self, state: RetryCallState, held: _RateHeld) -> bool:
        exc = failure(state)
        if isinstance(exc, RateLimited):
            # Waiting out a 429 spends no fault budget; the limiter's wait budget stops the run instead.
            return False
        if isinstance(exc, TransientError) and exc.connect and not self._answered:
            return state.attempt_number - held.attempts >= min(self.max_connect_attempts, self.max_attempts)
        return budget_spent(state, self.max_attempts + held.attempts, self.max_retry_time_s + held.seconds)

    def _before_sleep(self, state: RetryCallState) -> None:
        exc = failure(state)
        self.stats.retries += 1
        if isinstance(exc, RateLimited):
            log.info("model server answered 429 (%s); the rate limiter holds the next attempt back", exc.reason)
            return
        # Info, not warning: the caller reports retries per step, and a progress display owns stderr.
        log.info(
            "model server attempt %d failed (%s); retrying in %.2f s",
            state.attempt_number,
            self._redact(str(exc)),
            getattr(state, "upcoming_sleep", 0.0) or 0.0,
        )

    async def _post_with_retries(self, request: ChatRequest, level: str) -> tuple[dict[str, Any], int]:
        body = self._body(request, level)
        estimate = estimate_request_tokens(body)
        started = time.monotonic()
        attempts = 0
        held = _RateHeld()
        try:
            async for attempt in retrying(self.backoff, lambda state: self._stop(state, held), self._before_sleep):
                with attempt:
                    attempts += 1
                    raw = await self._post_once(body, level, estimate, held)
        except TransientError as exc:
            elapsed = time.monotonic() - started
            message = (
                f"model server {self.endpoint} failed after {attempts} attempt{'s' * (attempts != 1)} "
                f"over {elapsed:.1f} s: {exc.reason}"
            )
            if exc.connect and not self._answered:
                raise FatalLLMError(
                    self._redact(f"{message}; check --base-url (or ${BASE_URL_ENV}) and that the server is running")
                ) from None
            self._consecutive_failures += 1
            if self._consecutive_failures >= self.max_consecutive_failures:
                raise FatalLLMError(
                    self._redact(
                        f"{message}; {self._consecutive_failures} requests in a row have failed, so the run stops "
                        "(once the server is back, `mapgpt run --retry-failed RUN` re-runs the episodes that ended with an API error)"
                    )
                ) from None
            raise LLMError(self._redact(message)) from None
        self._consecutive_failures = 0
        return raw, attempts

    async def _post_once(self, body: dict[str, Any], level: str, estimate: int, held: _RateHeld) -> dict[str, Any]:
        asked = time.monotonic()
        async with self.rate_limiter.permit(estimate) as permit:
            sent = time.monotonic()
            held.seconds += sent - asked
            self.stats.rate_limit_wait_s += permit.waited_s
            self.stats.http_calls += 1
            try:
                response = await asyncio.wait_for(self._http.post(self.endpoint, json=body), self.timeout_s)
            except (asyncio.TimeoutError, httpx.TimeoutException):
                raise TransientError(f"no answer within {self.timeout_s:g} s") from None
            except httpx.TransportError as exc:
                detail = one_line(self._redact(str(exc))) or type(exc).__name__
                raise TransientError(
                    f"connection failed ({detail})", connect=isinstance(exc, httpx.ConnectError)
                ) from None
            permit.record_headers(limit_headers(response.headers))
            try:
                raw = self._check(response, level, permit)
            except RateLimited:
                held.attempts += 1
                held.seconds += time.monotonic() - sent
                raise
            self._answered = True
            prompt_tokens, completion_tokens = usage_counts(raw)
            if prompt_tokens is not None or completion_tokens is not None:
                permit.record_usage((prompt_tokens or 0) + (completion_tokens or 0))
                self.stats.prompt_tokens += prompt_tokens or 0
                self.stats.completion_tokens += completion_tokens or 0
                self.stats.cached_prompt_tokens += cached_tokens(raw) or 0
            return raw

    def _not_chat_completions(self, what: str) -> LLMError:
        return FatalLLMError(
            self._redact(
                f"{self.endpoint} is not a Chat Completions API ({what}); check the base URL (it usually ends in /v1)"
            )
        )

    def _check(self, response: httpx.Response, level: str, permit: Any) -> dict[str, Any]:
        """The parsed body of a usable answer; raises TransientError, _FormatRejected or LLMError otherwise."""
        status = response.status_code
        message, param = error_message(response)
        shown = one_line(self._redact(message)) if message else None
        if status == 429:
            self.stats.rate_limited += 1
            if is_quota_error(_json_or_none(response)):
                # Out of credit: every later request would be refused alike, however long the wait.
                raise FatalLLMError(
                    self._redact(
                        f"model server {self.endpoint} answered 429 insufficient_quota "
                        f"({shown or 'quota exceeded'}); add credit or raise the account's limit, "
                        "then run the same command to resume"
                    )
                )
            retry_after = retry_after_from(response.headers)
            stop = permit.record_rate_limited(retry_after, limit_headers(response.headers))
            if stop is not None:
                raise FatalLLMError(
                    self._redact(
                        f"model server {self.endpoint} answered 429: {stop}; run the same command later to resume"
                    )
                )
            raise RateLimited(f"429 rate limited{': ' + shown if shown else ''}", retry_after)
        if status >= 500:
            raise TransientError(
                f"{status} server error{': ' + shown if shown else ''}", retry_after_from(response.headers)
            )
        if status in (400, 422) and level != "text" and is_format_complaint(message, param):
            raise _FormatRejected(shown or f"{status} about response_format")
        if status in (404, 405) and message is None:
            raise self._not_chat_completions(f"HTTP {status} on POST")
        if 300 <= status < 400:
            raise self._not_chat_completions(f"HTTP {status} redirect to {response.headers.get('location', '?')}")
        if status in (401, 403, 404):
            # A refused key or an unknown model fails every request alike.
            hint = (
                f"check the API key (${API_KEY_ENV} or --api-key-env)"
                if status != 404
                else "check --llm and --base-url"
            )
            raise FatalLLMError(
                self._redact(
                    f"model server refused the request (HTTP {status}): {shown or one_line(response.text) or 'no message'}; {hint}"
                )
            )
        if status >= 400:
            raise LLMError(
                self._redact(
                    f"model server refused the request (HTTP {status}): {shown or one_line(response.text) or 'no message'}"
                )
            )
        content_type = response.headers.get("content-type", "").lower()
        try:
            raw = response.json()
        except ValueError:
            if "html" in content_type:
                if self._answered:
                    # It has answered as an API before: a proxy or gateway page in between is transient.
                    raise TransientError("an HTML page instead of a Chat Completions body") from None
                raise self._not_chat_completions("it answered with an HTML page") from None
            raise TransientError("malformed body: not JSON") from None
        if not isinstance(raw, dict) or "choices" not in raw:
            if shown:
                raise TransientError(f"malformed body: no choices ({shown})")
            raise TransientError("malformed body: no choices")
        choices = raw["choices"]
        if not isinstance(choices, list) or not choices:
            raise TransientError("malformed body: empty choices")
        if not isinstance(choices[0], dict) or not isinstance(choices[0].get("message"), dict):
            raise TransientError("malformed body: a choice without a message")
        return raw


def _json_or_none(response: httpx.Response) -> Any:
    try:
        return response.json()
    except ValueError:
        return None
