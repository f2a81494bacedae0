"""A real OpenAI Batch API server on 127.0.0.1: files (upload, content) and batches (create, retrieve, list, cancel).

Each line of a batch's input file is answered by a Chat Completions responder (the scripted
first-move responder unless given another), wrapped in a chat.completion body with estimated
usage. A batch stays in_progress for `complete_after_s`, then completes; a seeded plan fails
chosen lines (into the error file), chosen batches expire half done, and every call is counted
(`creates` shows whether a client ever started a batch twice). `http_faults` scripts HTTP-level
failures of the first calls: a status (answered instead of acting), "lost:<status>" (acted on,
then answered with that status, as when a reply is lost) or None (normal).

Run standalone: `python -m mapgpt_cli.testing.batch_server --port 8001 --complete-after 2`.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qs, urlsplit

from mapgpt_cli.llm.batch_files import CHAT_ENDPOINT
from mapgpt_cli.testing.batch_input import multipart_fields, validate_input
from mapgpt_cli.testing.http_server import Exchange, LoopbackServer, serve_until_interrupted
from mapgpt_cli.testing.responders import Responder, ScriptedHTTPError, estimate_usage, first_move_responder


@dataclass(frozen=True)
class LineFaultPlan:
    """Which lines fail: a seeded `rate` of custom ids fail their first `fail_attempts` tries with `status`."""

    rate: float = 0.0
    seed: int = 0
    fail_attempts: int = 1
    status: int = 500

    def fails(self, custom_id: str, attempt: int) -> bool:
        """Whether the attempt-th try (0-based) of this custom id fails; the same whatever the order."""
        if self.rate <= 0 or attempt >= self.fail_attempts:
            return False
        digest = hashlib.sha256(f"{self.seed}:{custom_id}".encode()).digest()
        return int.from_bytes(digest[:8], "big") / 2**64 < self.rate


@dataclass
class _Batch:
    body: dict[str, Any]
    lines: list[dict[str, Any]]
    started: float  # time.monotonic() of the create
    index: int  # 0-based order of creation
    cancel_requested: bool = False


class _Refusal(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


class BatchAPIServer(LoopbackServer):
    """`with BatchAPIServer(responder) as srv:` serves the Batch API at `srv.base_url`."""

    thread_name = "batch-api-server"

    def __init__(
        self,
        responder: Responder | None = None,
        *,
        complete_after_s: float = 0.0,
        line_faults: LineFaultPlan | None = None,
        expire_batches: tuple[int, ...] = (),
        http_faults: tuple[int | str | None, ...] = (),
        api_key: str | None = None,
        port: int = 0,
    ) -> None:
        super().__init__(port=port)
        self.responder: Responder = responder or first_move_responder
        self.complete_after_s = float(complete_after_s)
        self.line_faults = line_faults or LineFaultPlan()
        self.expire_batches = frozenset(expire_batches)  # creation indexes of batches that expire half done
        # The batches' state; not the base class's lock, which guards the request log.
        self._state = threading.Lock()
        self._files: dict[str, tuple[str, bytes]] = {}  # id -> (purpose, content)
        self._batches: dict[str, _Batch] = {}  # insertion order = creation order
        self.calls: Counter[str] = (
            Counter()
        )  # answered API calls by kind: create, upload, retrieve, list, cancel, content
        self.line_attempts: Counter[str] = Counter()  # custom_id -> times the line was answered
        self.http_faults = tuple(http_faults)
        self.api_key = api_key  # when set, every call must carry `Authorization: Bearer <api_key>`
        self.authorizations: list[str] = []  # the Authorization header of every call, as received
        self._requests_seen = 0
        self._next_id = 0

    @property
    def base_url(self) -> str:
        return f"{self.origin}/v1"

    @property
    def creates(self) -> int:
        with self._state:
            return self.calls["create"]

    def batches(self) -> list[dict[str, Any]]:
        """Every batch object, oldest first, as a retrieve would show it now."""
        with self._state:
            return [self._advance(b) for b in self._batches.values()]

    def batch_lines(self, batch_id: str) -> list[dict[str, Any]]:
        """The parsed input lines of a batch."""
        with self._state:
            return list(self._batches[batch_id].lines)

    # -- request handling
    def respond(self, exchange: Exchange) -> None:
        try:
            with self._state:
                fault = self.http_faults[self._requests_seen] if self._requests_seen < len(self.http_faults) else None
                self._requests_seen += 1
                authorization = exchange.headers.get("authorization", "")
                self.authorizations.append(authorization)
            if self.api_key is not None and authorization != f"Bearer {self.api_key}":
                raise _Refusal(401, "Incorrect API key provided.")
            if isinstance(fault, int):
                raise _Refusal(fault, f"scripted HTTP {fault}")
            content_type = exchange.headers.get("content-type", "")
            status, body = self._route(exchange.method, exchange.path, content_type, exchange.raw_body)
            if isinstance(fault, str) and fault.startswith("lost:"):
                raise _Refusal(int(fault.split(":", 1)[1]), "scripted: the request was done but its answer lost")
        except _Refusal as exc:
            exchange.send_error(exc.status, exc.message)
            return
        if isinstance(body, bytes):
            exchange.send_bytes(status, body, "application/octet-stream")
        else:
            exchange.send_json(status, body)

    def _route(self, method: str, target: str, content_type: str, payload: bytes) -> tuple[int, Any]:
        parts = urlsplit(target)
        path = parts.path.rstrip("/")
        segments = path.split("/")[1:]  # ["v1", "batches", id, ...]
        if segments[:1] != ["v1"] or len(segments) < 2:
            raise _Refusal(404, f"unknown path {path}")
        with self._state:
            if method == "POST" and segments[1:] == ["files"]:
                return 200, self._upload(content_type, payload)
            if method == "GET" and len(segments) == 4 and segments[1] == "files" and segments[3] == "content":
                self.calls["content"] += 1
                return 200, self._file(segments[2])[1]
            if method == "POST" and segments[1:] == ["batches"]:
                return 200, self._create(payload)
            if method == "GET" and segments[1:] == ["batches"]:
                self.calls["list"] += 1
                return 200, self._list(parse_qs(parts.query))
            if method == "GET" and len(segments) == 3 and segments[1] == "batches":
                self.calls["retrieve"] += 1
                return 200, self._advance(self._batch(segments[2]))
            if method == "POST" and len(segments) == 4 and segments[1] == "batches" and segments[3] == "cancel":
                self.calls["cancel"] += 1
                return 200, self._cancel(self._batch(segments[2]))
        raise _Refusal(404, f"unknown path {method} {path}")

    def _new_id(self, prefix: str) -> str:
        self._next_id += 1
        return f"{prefix}-scripted-{self._next_id:06d}"

    def _file(self, file_id: str) -> tuple[str, bytes]:
        if file_id not in self._files:
            raise _Refusal(404, f"No such File object: {file_id}")
        return self._files[file_id]

    def _batch(self, batch_id: str) -> _Batch:
        if batch_id not in self._batches:
            raise _Refusal(404, f"No such Batch object: {batch_id}")
        return self._batches[batch_id]

    def _upload(self, content_type: str, payload: bytes) -> dict[str, Any]:
        try:
            fields = multipart_fields(content_type, payload)
        except ValueError as exc:
            raise _Refusal(400, str(exc)) from None
        if "file" not in fields or "purpose" not in fields:
            raise _Refusal(400, "a file upload needs the fields 'file' and 'purpose'")
        purpose = fields["purpose"][1].decode()
        file_id = self._new_id("file")
        self._files[file_id] = (purpose, fields["file"][1])
        self.calls["upload"] += 1
        return {
            "id": file_id,
            "object": "file",
            "bytes": len(fields["file"][1]),
            "created_at": int(time.time()),
            "filename": fields["file"][0] or "upload",
            "purpose": purpose,
        }

    def _create(self, payload: bytes) -> dict[str, Any]:
        try:
            request = json.loads(payload or b"null")
        except json.JSONDecodeError:
            raise _Refusal(400, "We could not parse the JSON body of your request.") from None
        if not isinstance(request, dict):
            raise _Refusal(400, "The request body must be a JSON object.")
        if request.get("endpoint") != CHAT_ENDPOINT:
            raise _Refusal(400, f"endpoint must be {CHAT_ENDPOINT}")
        if request.get("completion_window") != "24h":
            raise _Refusal(400, "completion_window must be 24h")
        purpose, content = self._file(str(request.get("input_file_id")))
        if purpose != "batch":
            raise _Refusal(400, "the input file must be uploaded with purpose 'batch'")
        lines, errors = validate_input(content)
        self.calls["create"] += 1
        batch_id = self._new_id("batch")
        now = int(time.time())
        body: dict[str, Any] = {
            "id": batch_id,
            "object": "batch",
            "endpoint": CHAT_ENDPOINT,
            "errors": {"object": "list", "data": errors} if errors else None,
            "input_file_id": request["input_file_id"],
            "completion_window": "24h",
            "status": "failed" if errors else "in_progress",
            "output_file_id": None,
            "error_file_id": None,
            "created_at": now,
            "in_progress_at": None if errors else now,
            "expires_at": now + 24 * 3600,
            "request_counts": {"total": len(lines), "completed": 0, "failed": 0},
            "metadata": dict(request.get("metadata") or {}),
        }
        self._batches[batch_id] = _Batch(body, lines, time.monotonic(), len(self._batches))
        return dict(body)

    def _list(self, query: dict[str, list[str]]) -> dict[str, Any]:
        limit = max(1, min(100, int((query.get("limit") or ["20"])[0])))
        newest_first = list(reversed(self._batches.values()))
        after = query["after"][0] if query.get("after") else None
        if after is not None:
            ids = [b.body["id"] for b in newest_first]
            newest_first = newest_first[ids.index(after) + 1 :] if after in ids else []
        page = [self._advance(b) for b in newest_first[:limit]]
        return {
            "object": "list",
            "data": page,
            "first_id": page[0]["id"] if page else None,
            "last_id": page[-1]["id"] if page else None,
            "has_more": len(newest_first) > limit,
        }

    def _cancel(self, batch: _Batch) -> dict[str, Any]:
        if batch.body["status"] in ("validating", "in_progress"):
            batch.cancel_requested = True
            batch.body["status"] = "cancelling"
            batch.body["cancelling_at"] = int(time.time())
        return dict(batch.body)

    def _advance(self, batch: _Batch) -> dict[str, Any]:
        """The batch as it stands now: a due batch is answered (or expired, or cancelled) on first sight."""
        status = batch.body["status"]
        if status == "cancelling":
            self._finish(batch, "cancelled", answered=0)
        elif status == "in_progress" and time.monotonic() - batch.started >= self.complete_after_s:
            if batch.index in self.expire_batches:
                self._finish(batch, "expired", answered=len(batch.lines) // 2)
            else:
                self._finish(batch, "completed", answered=len(batch.lines))
        return dict(batch.body)

    def _finish(self, batch: _Batch, status: str, *, answered: int) -> None:
        outputs: list[str] = []
        errors: list[str] = []
        unanswered_code = {"expired": "batch_expired", "cancelled": "batch_cancelled"}.get(status, "")
        for number, line in enumerate(batch.lines):
            custom_id = line["custom_id"]
            if number >= answered:
                error = {
                    "code": unanswered_code,
                    "message": f"This request could not be executed before the batch was {status}.",
                }
                errors.append(
                    json.dumps({"id": f"batch_req_{number}", "custom_id": custom_id, "response": None, "error": error})
                )
                continue
            status_code, body = self._answer(line)
            record = {
                "id": f"batch_req_{number}",
                "custom_id": custom_id,
                "response": {"status_code": status_code, "request_id": f"req_{number}", "body": body},
                "error": None,
            }
            (outputs if status_code == 200 else errors).append(json.dumps(record))
        now = int(time.time())
        for name, lines in (("output_file_id", outputs), ("error_file_id", errors)):
            if lines:
                file_id = self._new_id("file")
                self._files[file_id] = ("batch_output", ("\n".join(lines) + "\n").encode())
                batch.body[name] = file_id
        batch.body["status"] = status
        batch.body[f"{status}_at"] = now
        batch.body["request_counts"] = {"total": len(batch.lines), "completed": len(outputs), "failed": len(errors)}

    def _answer(self, line: dict[str, Any]) -> tuple[int, dict[str, Any]]:
        custom_id = line["custom_id"]
        attempt = self.line_attempts[custom_id]
        self.line_attempts[custom_id] += 1
        body = line["body"]
        if self.line_faults.fails(custom_id, attempt):
            status = self.line_faults.status
            return status, {
                "error": {"message": f"The server had an error (scripted {status}).", "type": "server_error"}
            }
        try:
            reply = self.responder(body)
        except ScriptedHTTPError as exc:
            return exc.status, {"error": {"message": exc.message, "type": "invalid_request_error", "param": exc.param}}
        except Exception as exc:  # a responder bug shows up as a failed line the test can see
            return 500, {"error": {"message": f"responder failed: {type(exc).__name__}: {exc}", "type": "server_error"}}
        prompt_tokens, completion_tokens = estimate_usage(body, reply)
        return 200, {
            "id": f"chatcmpl-batch-{hashlib.sha256(custom_id.encode()).hexdigest()[:12]}",
            "object": "chat.completion",
            "created": int(time.time()),
            "model": str(body.get("model", "scripted")),
            "choices": [{"index": 0, "message": {"role": "assistant", "content": reply}, "finish_reason": "stop"}],
            "usage": {
                "prompt_tokens": prompt_tokens,
                "completion_tokens": completion_tokens,
                "total_tokens": prompt_tokens + completion_tokens,
            },
        }


def main(argv: list[str] | None = None) -> int:
    """Serve the Batch API with the first-move responder until interrupted."""
    parser = argparse.ArgumentParser(prog="python -m mapgpt_cli.testing.batch_server", description=__doc__)
    parser.add_argument("--port", type=int, default=8001, help="port on 127.0.0.1 (0 picks a free one)")
    parser.add_argument("--complete-after", type=float, default=0.0, help="seconds a batch stays in_progress")
    parser.add_argument("--line-fault-rate", type=float, default=0.0, help="share of requests whose first try fails")
    args = parser.parse_args(argv)
    server = BatchAPIServer(
        complete_after_s=args.complete_after, line_faults=LineFaultPlan(rate=args.line_fault_rate), port=args.port
    )
    return serve_until_interrupted(server, "the Batch API")


if __name__ == "__main__":
    sys.exit(main())
