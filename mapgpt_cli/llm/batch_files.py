"""The JSONL files of the Batch API: input lines out, result lines (output and error files) back in.

A line's custom_id is the response-cache key of its request, so the same request has the same
id in every process; a batch's request set is named by the digest of its sorted ids.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from mapgpt_cli.errors import LLMError
from mapgpt_cli.llm.wire import is_format_complaint, one_line

CHAT_ENDPOINT = "/v1/chat/completions"
NOT_JSON: Any = object()  # what jsonl_items gives for a line that does not parse


def jsonl_items(content: bytes) -> Iterator[tuple[int, Any]]:
    """(1-based line number, parsed value or NOT_JSON) of each non-blank line of a JSONL file."""
    for number, text in enumerate(content.decode("utf-8", errors="replace").splitlines(), start=1):
        if not text.strip():
            continue
        try:
            yield number, json.loads(text)
        except json.JSONDecodeError:
            yield number, NOT_JSON


def input_line(custom_id: str, body: Mapping[str, Any]) -> bytes:
    """One line of a batch input file: a POST of `body` to Chat Completions."""
    line = {"custom_id": custom_id, "method": "POST", "url": CHAT_ENDPOINT, "body": dict(body)}
    return (json.dumps(line, ensure_ascii=False, separators=(",", ":")) + "\n").encode("utf-8")


def input_custom_ids(content: bytes) -> list[str]:
    """The custom ids of an input file, in order."""
    ids = []
    for _, item in jsonl_items(content):
        if isinstance(item, dict) and isinstance(item.get("custom_id"), str):
            ids.append(item["custom_id"])
    return ids


@dataclass(frozen=True)
class BatchResultLine:
    """One line of a batch's output or error file."""

    custom_id: str
    status_code: int | None  # None when the request never got an HTTP answer (expired, cancelled)
    body: Mapping[str, Any] | None  # the Chat Completions body (or error body) the request got
    error: str | None  # the line's error message, when it failed


def parse_result_lines(content: bytes, source: str) -> list[BatchResultLine]:
    """The lines of an output or error file; a line without a custom_id is an error naming the file."""
    results: list[BatchResultLine] = []
    for number, item in jsonl_items(content):
        if item is NOT_JSON:
            raise LLMError(f"Batch API file {source} line {number} is not JSON")
        if not isinstance(item, dict) or not isinstance(item.get("custom_id"), str):
            raise LLMError(f"Batch API file {source} line {number} has no custom_id")
        response = item.get("response") if isinstance(item.get("response"), dict) else None
        status = response.get("status_code") if response else None
        body = response.get("body") if response and isinstance(response.get("body"), dict) else None
        error = None
        if isinstance(item.get("error"), dict):
            err = item["error"]
            error = f"{err.get('code') or 'error'}: {err.get('message') or ''}".strip()
        elif body is not None and isinstance(body.get("error"), dict):
            error = str(body["error"].get("message") or "error")
        if error is None and (not isinstance(status, int) or status >= 400):
            error = f"HTTP {status}" if status is not None else "no response"
        results.append(
            BatchResultLine(
                custom_id=item["custom_id"],
                status_code=status if isinstance(status, int) else None,
                body=body,
                error=one_line(error) if error else None,
            )
        )
    return results


def usable_completion(body: Any) -> bool:
    if not isinstance(body, dict) or not isinstance(body.get("choices"), list) or not body["choices"]:
        return False
    first = body["choices"][0]
    return isinstance(first, dict) and isinstance(first.get("message"), dict)


def format_complaint(line: BatchResultLine) -> bool:
    """Whether a failed line is the server refusing the response_format asked for (as the direct client judges it)."""
    if line.status_code not in (400, 422) or line.body is None:
        return False
    error = line.body.get("error")
    param = str(error.get("param")) if isinstance(error, dict) and error.get("param") else None
    return is_format_complaint(line.error, param)


def chunk_digest(custom_ids: Sequence[str]) -> str:
    """The identity of one batch's request set: the same requests give the same digest in any process."""
    return hashlib.sha256("\n".join(sorted(custom_ids)).encode()).hexdigest()
