"""An async OpenAI Chat Completions client with retries, a response cache and format fallback.

Transient failures (5xx, timeouts, dropped connections, malformed bodies) are retried with
exponential backoff and jitter, honouring Retry-After, within a bounded number of attempts and
total time. A 429 spends none of that budget: the rate limiter (llm/ratelimit.py) holds the next
attempt back, and only its run-wide wait budget, or a 429 for an exhausted quota, stops the run.
Other 4xx fail at once with the server's message. Failures that every later request would
repeat (an unreachable server before it ever answered, a URL that is not a Chat Completions API,
a refused key, an unknown model, a read-only cache miss) raise FatalLLMError, which ends a run
instead of one episode. A refusal that names a request parameter, whatever its status (a 400, a
422, or a 500 as llama.cpp's server sends), steps that parameter down its ladder for the rest of
the run (llm/params.py: json_schema -> json_object -> text, max_tokens <-> max_completion_tokens,
temperature -> left out); one with no rung left, or a refusal of image input, ends the run in one
line. Until the server has answered once, requests go one at a time, so each adaptation costs
one refused request, not one per request in flight. The API key is sent in the Authorization
header only: it is redacted from every error and log line and never reaches the cache.
"""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import replace
from typing import Any

import httpx
from tenacity import RetryCallState

from mapgpt_cli.config import (
    DEFAULT_CONNECT_TIMEOUT_S,
    DEFAULT_MAX_ATTEMPTS,
    DEFAULT_MAX_RETRY_TIME_S,
    DEFAULT_TIMEOUT_S,
    CacheMode,
    SystemMessage,
)
from mapgpt_cli.errors import ConfigError, FatalLLMError, LLMError
from mapgpt_cli.http_headers import retry_after_from
from mapgpt_cli.llm.answers import ParameterRefused, read_answer
from mapgpt_cli.llm.cache import CACHE_MODES, ResponseCache, canonical_request_json, request_key
from mapgpt_cli.llm.endpoint import (
    API_KEY_ENV,
    BASE_URL_ENV,
    DEFAULT_BASE_URL,
    requires_api_key,
    resolve_api_key,
    resolve_base_url,
)
from mapgpt_cli.llm.first_answer import FirstAnswerGate
from mapgpt_cli.llm.messages import fold_system_messages
from mapgpt_cli.llm.params import RESPONSE_FORMAT, RequestShape, refusal_hint
from mapgpt_cli.llm.prompt_check import CHECKED_ANSWERS, dropped_prompt
from mapgpt_cli.llm.ratelimit import RateLimiter, estimate_request_tokens
from mapgpt_cli.llm.ratelimit_headers import is_quota_error, limit_headers
from mapgpt_cli.llm.retry_policy import Backoff, RateLimited, TransientError, budget_spent, failure, retrying
from mapgpt_cli.llm.types import ChatRequest, ChatResponse, ClientStats
from mapgpt_cli.llm.wire import (
    KeyedHTTPClient,
    cached_tokens,
    error_message,
    one_line,
    reasoning_tokens,
    response_from_raw,
    usage_counts,
)

# Re-exported: callers that reach the server through the client import them from here.
__all__ = [
    "API_KEY_ENV",
    "BASE_URL_ENV",
    "DEFAULT_BASE_URL",
    "ChatClient",
    "ChatRequest",
    "ChatResponse",
    "resolve_api_key",
    "resolve_base_url",
]

log = logging.getLogger("mapgpt.llm")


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
        cache_mode: str = CacheMode.READ_WRITE.value,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
        max_attempts: int = DEFAULT_MAX_ATTEMPTS,
        max_connect_attempts: int = 3,
        max_consecutive_failures: int = 5,
        max_retry_time_s: float = DEFAULT_MAX_RETRY_TIME_S,
        max_connections: int = 32,
        rate_limiter: RateLimiter | None = None,
        backoff_base_s: float = 1.0,
        backoff_max_s: float = 30.0,
        refresh_cache: bool = False,
        shape: RequestShape | None = None,
        system_message: str = SystemMessage.SYSTEM.value,
    ) -> None:
        # The library defaults are the command line's (config.py): a client built without them behaves
        # as `mapgpt run` without flags.
        if system_message not in ("system", "as-user"):
            raise ConfigError(f"system message mode must be system or as-user, not {system_message!r}")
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
        if not connect_timeout_s > 0:
            raise ConfigError(
                f"the connect timeout (--connect-timeout) must be a positive number of seconds, got {connect_timeout_s:g}"
            )
        self.base_url = base_url.rstrip("/")
        if not api_key and requires_api_key(self.base_url):
            raise ConfigError(f"no API key for {self.base_url}: set ${API_KEY_ENV}")
        self.cache = cache if cache_mode != "off" else None
        self.cache_mode = cache_mode
        self.timeout_s = float(timeout_s)  # waiting for the answer once connected
        self.connect_timeout_s = float(connect_timeout_s)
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
        # The rung each adaptable parameter stands on (shared with the Batch API backend).
        self.shape = shape or RequestShape()
        # Opened by the first usable Chat Completions answer (a 429 or a refused parameter is not one).
        self._gate = FirstAnswerGate()
        self.system_message = str(system_message)
        self._prompt_checks_left = CHECKED_ANSWERS  # answers whose prompt tokens are still to be compared
        self._fatal: FatalLLMError | None = None  # once a refusal ends the run, no request is sent again
        self._sent_at: dict[int, float] = {}  # requests on the wire: id -> monotonic start
        self._connect(
            api_key,
            httpx.Timeout(self.timeout_s, connect=self.connect_timeout_s, pool=None),
            httpx.Limits(max_connections=max_connections, max_keepalive_connections=max_connections),
        )

    @property
    def endpoint(self) -> str:
        return f"{self.base_url}/chat/completions"

    @property
    def response_format_level(self) -> str:
        """The most structured response format this server has accepted so far."""
        return self.shape.response_format

    def pending(self) -> tuple[int, float]:
        """(requests waiting for their answer now, seconds the oldest has waited), for a progress display."""
        sent = list(self._sent_at.values())
        return len(sent), (time.monotonic() - min(sent)) if sent else 0.0

    def prepare(self, request: ChatRequest) -> ChatRequest:
        """The request as this server is sent it (and cached): with `as-user`, no system message of its own."""
        if self.system_message != "as-user":
            return request
        folded = fold_system_messages(request.messages)
        return request if folded is request.messages else replace(request, messages=folded)

    async def complete(self, request: ChatRequest) -> ChatResponse:
        """The reply to one request: from the cache when recorded, else from the server."""
        started = time.monotonic()
        try:
            return await self._complete(self.prepare(request), started)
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
        probe = None
        if not self._gate.answered:
            # Until the server has answered once, one request at a time (llm/first_answer.py).
            async with self._gate.turn() as alone:
                if alone:
                    probe = await self._send(request)
        raw, used, retries = probe or await self._send(request)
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

    async def _send(self, request: ChatRequest) -> tuple[dict[str, Any], str, int]:
        """(raw answer, response format used, retries) of one request, stepping down refused parameters."""
        retries = 0
        while True:
            if self._fatal is not None:
                raise self._fatal
            level = self.shape.level_for(request)
            body = self.shape.body(request, level)
            try:
                raw, attempts = await self._post_with_retries(body, level)
                return raw, level, retries + attempts - 1
            except ParameterRefused as refused:
                self.stats.refused_requests += 1
                self._adapt(refused, body, level, request.model)

    def _adapt(self, refused: ParameterRefused, body: dict[str, Any], level: str, model: str) -> None:
        """Step the refused parameter down for the rest of the run, or end the run when no rung is left."""
        adaptation = None if refused.parameter not in body else self.shape.step_down(refused.parameter, body, level)
        if adaptation is None:
            self._fatal = FatalLLMError(
                self._redact(
                    f"model server refused the request: {refused.shown}; {refusal_hint(refused.parameter, model=model)}"
                )
            )
            raise self._fatal
        if adaptation.new:
            self.stats.parameter_adaptations += 1
            if refused.parameter == RESPONSE_FORMAT:
                self.stats.fallbacks_response_format += 1
            # Once per run: the manifest and the closing lines say where each ladder ended.
            log.warning("the model server refused a request (%s); from now on %s", refused.shown, adaptation.describe())

    def _response(
        self, raw: dict[str, Any], *, cache_hit: bool, started: float, retries: int, level: str
    ) -> ChatResponse:
        return response_from_raw(
            raw, cache_hit=cache_hit, latency_s=time.monotonic() - started, retries=retries, level=level
        )

    def request_body(self, request: ChatRequest, level: str | None = None) -> dict[str, Any]:
        """The JSON body complete() would POST for this request (at `level`, else the level that works now)."""
        return self.shape.body(request, level or self.shape.level_for(request))

    def _stop(self, state: RetryCallState, held: _RateHeld) -> bool:
        exc = failure(state)
        if isinstance(exc, RateLimited):
            # Waiting out a 429 spends no fault budget; the limiter's wait budget stops the run instead.
            return False
        if isinstance(exc, TransientError) and exc.connect and not self._gate.answered:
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

    async def _post_with_retries(self, body: dict[str, Any], level: str) -> tuple[dict[str, Any], int]:
        estimate = estimate_request_tokens(body)
        started = time.monotonic()
        attempts = 0
        held = _RateHeld()
        try:
            async for attempt in retrying(self.backoff, lambda state: self._stop(state, held), self._before_sleep):
                with attempt:
                    attempts += 1
                    raw = await self._post_once(body, level, estimate, held)
        except FatalLLMError:
            raise
        except LLMError as exc:
            # A refusal that is not about a parameter (e.g. one prompt too long) fails one episode;
            # the same refusal for request after request ends the run.
            self._consecutive_failures += 1
            if self._consecutive_failures >= self.max_consecutive_failures:
                raise FatalLLMError(
                    f"{exc}; {self._consecutive_failures} requests in a row were refused, so the run stops"
                ) from None
            raise
        except TransientError as exc:
            elapsed = time.monotonic() - started
            message = (
                f"model server {self.endpoint} failed after {attempts} attempt{'s' * (attempts != 1)} "
                f"over {elapsed:.1f} s: {exc.reason}"
            )
            if exc.connect and not self._gate.answered:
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
            token = object()
            self._sent_at[id(token)] = time.monotonic()
            try:
                # httpx's timeouts are per phase (connect, each read); this one bounds the whole answer.
                response = await asyncio.wait_for(
                    self._http.post(self.endpoint, json=body), self.timeout_s + self.connect_timeout_s
                )
            except httpx.ConnectTimeout:
                raise TransientError(f"no connection within {self.connect_timeout_s:g} s", connect=True) from None
            except (asyncio.TimeoutError, httpx.TimeoutException):
                raise TransientError(
                    f"no answer within {self.timeout_s:g} s (a slow server or a long reasoning model: raise --timeout)"
                ) from None
            except httpx.TransportError as exc:
                detail = one_line(self._redact(str(exc))) or type(exc).__name__
                raise TransientError(
                    f"connection failed ({detail})", connect=isinstance(exc, httpx.ConnectError)
                ) from None
            finally:
                del self._sent_at[id(token)]
            permit.record_headers(limit_headers(response.headers))
            try:
                raw = self._check(response, body, permit)
            except RateLimited:
                held.attempts += 1
                held.seconds += time.monotonic() - sent
                raise
            self._gate.open()
            prompt_tokens, completion_tokens = usage_counts(raw)
            if prompt_tokens is not None or completion_tokens is not None:
                permit.record_usage((prompt_tokens or 0) + (completion_tokens or 0))
                self.stats.prompt_tokens += prompt_tokens or 0
                self.stats.completion_tokens += completion_tokens or 0
                self.stats.cached_prompt_tokens += cached_tokens(raw) or 0
                self.stats.reasoning_tokens += reasoning_tokens(raw) or 0
                self._check_prompt_read(body, prompt_tokens)
            return raw

    def _check_prompt_read(self, body: dict[str, Any], prompt_tokens: int | None) -> None:
        """Stop the run when one of the first answers shows the server read far less than was sent."""
        if prompt_tokens is None or self._prompt_checks_left <= 0:
            return
        self._prompt_checks_left -= 1
        reason = dropped_prompt(body, prompt_tokens)
        if reason is not None:
            self._fatal = FatalLLMError(self._redact(f"model server {self.endpoint}: {reason}"))
            raise self._fatal

    def _check(self, response: httpx.Response, body: dict[str, Any], permit: Any) -> dict[str, Any]:
        """The parsed body of a usable answer; raises TransientError, ParameterRefused or LLMError otherwise."""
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
        return read_answer(
            response,
            body,
            message=message,
            param=param,
            endpoint=self.endpoint,
            answered=self._gate.answered,
            redact=self._redact,
        )


def _json_or_none(response: httpx.Response) -> Any:
    try:
        return response.json()
    except ValueError:
        return None
