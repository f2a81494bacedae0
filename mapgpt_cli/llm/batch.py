"""An async client of the OpenAI Batch API over httpx: files (upload, content) and batches.

Transient failures (429, 5xx, timeouts, dropped connections) are retried with exponential
backoff and jitter, honouring Retry-After, as the Chat Completions client does. Creating a batch
is not idempotent: before a retry of a create whose answer was lost, the recent batches are
searched for one with the same metadata, so a flaky connection never starts a batch twice.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import httpx
from tenacity import RetryCallState

from mapgpt_cli.errors import FatalLLMError, LLMError
from mapgpt_cli.http_headers import retry_after_from
from mapgpt_cli.llm.batch_files import CHAT_ENDPOINT
from mapgpt_cli.llm.retry_policy import Backoff, TransientError, budget_spent, failure, retrying
from mapgpt_cli.llm.wire import KeyedHTTPClient, one_line

log = logging.getLogger("mapgpt.llm.batch")

COMPLETION_WINDOW = "24h"
TERMINAL_STATUSES = ("completed", "failed", "expired", "cancelled")
LIST_PAGE_SIZE = 100


@dataclass(frozen=True)
class RequestCounts:
    total: int = 0
    completed: int = 0
    failed: int = 0


@dataclass(frozen=True)
class BatchInfo:
    """A batch object as the server reports it."""

    id: str
    status: str
    input_file_id: str | None
    output_file_id: str | None = None
    error_file_id: str | None = None
    metadata: Mapping[str, str] = field(default_factory=dict)
    counts: RequestCounts = field(default_factory=RequestCounts)
    errors: str | None = None  # the validation errors of a failed batch, one line

    @property
    def done(self) -> bool:
        return self.status in TERMINAL_STATUSES

    @classmethod
    def from_json(cls, body: Mapping[str, Any]) -> BatchInfo:
        """Read a batch object; raises LLMError when it is not one."""
        if not isinstance(body, Mapping) or not isinstance(body.get("id"), str) or "status" not in body:
            raise LLMError(f"Batch API answered with something that is not a batch object: {one_line(str(body))}")
        counts = body.get("request_counts") or {}
        errors = body.get("errors")
        messages: list[str] = []
        if isinstance(errors, Mapping):
            for item in errors.get("data") or []:
                if isinstance(item, Mapping):
                    where = f" (line {item['line']})" if item.get("line") is not None else ""
                    messages.append(f"{item.get('code') or 'error'}: {item.get('message') or ''}{where}")
        metadata = body.get("metadata") or {}
        return cls(
            id=body["id"],
            status=str(body["status"]),
            input_file_id=body.get("input_file_id"),
            output_file_id=body.get("output_file_id"),
            error_file_id=body.get("error_file_id"),
            metadata={str(k): str(v) for k, v in metadata.items()} if isinstance(metadata, Mapping) else {},
            counts=RequestCounts(
                total=int(counts.get("total") or 0),
                completed=int(counts.get("completed") or 0),
                failed=int(counts.get("failed") or 0),
            ),
            errors=one_line("; ".join(messages)) if messages else None,
        )


def _message(response: httpx.Response) -> str:
    try:
        body = response.json()
    except ValueError:
        return one_line(response.text) or "no message"
    error = body.get("error") if isinstance(body, dict) else None
    if isinstance(error, dict) and error.get("message"):
        return one_line(str(error["message"]))
    return one_line(response.text) or "no message"


class BatchClient(KeyedHTTPClient):
    """Files and batches on one OpenAI-compatible server; use as `async with BatchClient(...) as c:`."""

    def __init__(
        self,
        base_url: str,
        api_key: str | None = None,
        *,
        timeout_s: float = 120.0,
        max_attempts: int = 6,
        max_retry_time_s: float = 300.0,
        backoff_base_s: float = 1.0,
        backoff_max_s: float = 30.0,
    ) -> None:
        self.base_url = base_url.rstrip("/")
        self.max_attempts = max(1, int(max_attempts))
        self.max_retry_time_s = float(max_retry_time_s)
        self.backoff = Backoff(float(backoff_base_s), float(backoff_max_s))
        self.timeout_s = float(timeout_s)
        self.http_calls = 0
        self.retries = 0
        self._answered = False  # has the server answered once? (a refused connection before that is a wrong URL)
        self._connect(api_key, httpx.Timeout(self.timeout_s))

    # -- the endpoints
    async def upload_file(self, content: bytes, filename: str = "batch.jsonl", purpose: str = "batch") -> str:
        """Upload a JSONL file; returns its file id."""
        body = await self._json(
            "POST",
            "/files",
            data={"purpose": purpose},
            files={"file": (filename, content, "application/jsonl")},
        )
        if not isinstance(body.get("id"), str):
            raise LLMError(f"Batch API file upload at {self.base_url}/files answered without a file id")
        return str(body["id"])

    async def create_batch(
        self, input_file_id: str, metadata: Mapping[str, str], *, endpoint: str = CHAT_ENDPOINT
    ) -> BatchInfo:
        """Start a batch over an uploaded file; a retried create first looks for the batch it may have made."""
        payload = {
            "input_file_id": input_file_id,
            "endpoint": endpoint,
            "completion_window": COMPLETION_WINDOW,
            "metadata": dict(metadata),
        }
        attempts = 0
        while True:
            attempts += 1
            try:
                body = await self._json("POST", "/batches", json=payload, max_attempts=1)
                return BatchInfo.from_json(body)
            except TransientError as exc:
                if attempts >= self.max_attempts:
                    raise LLMError(
                        self._redact(f"Batch API create at {self.base_url}/batches failed: {exc.reason}")
                    ) from None
                await asyncio.sleep(self.backoff.wait_s(attempts, exc.retry_after_s))
                if exc.maybe_done:
                    found = await self.find_batch(metadata)
                    if found is not None:
                        return found

    async def retrieve_batch(self, batch_id: str) -> BatchInfo:
        return BatchInfo.from_json(await self._json("GET", f"/batches/{batch_id}"))

    async def cancel_batch(self, batch_id: str) -> BatchInfo:
        return BatchInfo.from_json(await self._json("POST", f"/batches/{batch_id}/cancel"))

    async def list_batches(self, page_size: int = LIST_PAGE_SIZE) -> AsyncIterator[BatchInfo]:
        """Every batch of the account, newest first, page by page (`after` the last id seen)."""
        after: str | None = None
        while True:
            params: dict[str, Any] = {"limit": page_size}
            if after is not None:
                params["after"] = after
            body = await self._json("GET", "/batches", params=params)
            page = body.get("data")
            if not isinstance(page, list):
                raise LLMError(f"Batch API list at {self.base_url}/batches answered without a data list")
            for item in page:
                yield BatchInfo.from_json(item)
            if not body.get("has_more") or not page:
                return
            after = str(body.get("last_id") or page[-1].get("id"))

    async def find_batch(self, metadata: Mapping[str, str]) -> BatchInfo | None:
        """The newest batch whose metadata holds all of `metadata`, or None."""
        async for batch in self.list_batches():
            if all(batch.metadata.get(k) == v for k, v in metadata.items()):
                return batch
        return None

    async def file_content(self, file_id: str) -> bytes:
        """The bytes of a file (a batch's output or error file)."""
        response = await self._send("GET", f"/files/{file_id}/content")
        return response.content

    # -- HTTP with retries
    async def _json(self, method: str, path: str, *, max_attempts: int | None = None, **kwargs: Any) -> dict[str, Any]:
        response = await self._send(method, path, max_attempts=max_attempts, **kwargs)
        try:
            body = response.json()
        except ValueError:
            raise LLMError(f"Batch API {method} {self.base_url}{path} answered with a body that is not JSON") from None
        if not isinstance(body, dict):
            raise LLMError(f"Batch API {method} {self.base_url}{path} answered with a body that is not an object")
        return body

    def _before_sleep(self, state: RetryCallState) -> None:
        self.retries += 1
        exc = failure(state)
        log.info("Batch API attempt %d failed (%s); retrying", state.attempt_number, self._redact(str(exc)))

    async def _send(self, method: str, path: str, *, max_attempts: int | None = None, **kwargs: Any) -> httpx.Response:
        """One API call with the retry policy; `max_attempts=1` leaves retrying to the caller (raises TransientError)."""
        limit = max_attempts or self.max_attempts
        url = f"{self.base_url}{path}"

        def stop(state: RetryCallState) -> bool:
            return budget_spent(state, limit, self.max_retry_time_s)

        try:
            async for attempt in retrying(self.backoff, stop, self._before_sleep):
                with attempt:
                    response = await self._send_once(method, url, **kwargs)
        except TransientError as exc:
            if max_attempts == 1:
                raise
            raise LLMError(self._redact(f"Batch API {method} {url} failed: {exc.reason}")) from None
        return response

    async def _send_once(self, method: str, url: str, **kwargs: Any) -> httpx.Response:
        self.http_calls += 1
        try:
            response = await self._http.request(method, url, **kwargs)
        except httpx.TimeoutException:
            raise TransientError(f"no answer within {self.timeout_s:g} s", maybe_done=True) from None
        except httpx.ConnectError as exc:
            if self._answered:  # it was there a moment ago: a restart or a blip
                raise TransientError(f"connection refused ({one_line(str(exc))})") from None
            raise FatalLLMError(
                self._redact(f"Batch API at {self.base_url} is unreachable ({one_line(str(exc))}); check --base-url")
            ) from None
        except httpx.TransportError as exc:
            raise TransientError(
                f"connection failed ({one_line(str(exc)) or type(exc).__name__})", maybe_done=True
            ) from None
        self._answered = True
        status = response.status_code
        if status == 429 or status >= 500:
            retry_after = retry_after_from(response.headers)
            raise TransientError(f"HTTP {status}: {_message(response)}", retry_after, maybe_done=status >= 500)
        if status in (401, 403):
            raise FatalLLMError(
                self._redact(f"Batch API refused the key (HTTP {status}): {_message(response)}; check the API key")
            )
        if status in (404, 405) and url.endswith(("/files", "/batches")):
            raise FatalLLMError(f"{url} is not a Batch API (HTTP {status}); check --base-url, or run without --batch")
        if status >= 400:
            raise LLMError(self._redact(f"Batch API {method} {url} refused (HTTP {status}): {_message(response)}"))
        return response
