"""A real OpenAI Chat Completions server on 127.0.0.1 for tests, benchmarks and offline recording.

`responder(request_json) -> str` writes each reply; the server wraps it in a chat.completion
body with estimated `usage`, records every request (timestamps, in-flight maximum), can add a
fixed latency, can refuse response formats with 400, and injects faults from a seeded plan:
429 with Retry-After, 500/502/503, dropped connections, timeouts, truncated or non-JSON bodies,
missing or empty `choices`, an HTML page.

Run standalone: `python -m mapgpt_cli.llm.scripted_server --port 8000 --latency 0.1`.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import re
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from email.utils import formatdate
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from types import TracebackType
from typing import Any

from mapgpt_cli.llm.messages import message_text

LOOPBACK = "127.0.0.1"
CHAT_PATH = "/v1/chat/completions"
MODELS_PATH = "/v1/models"
# Faults a client should survive by retrying.
TRANSIENT_FAULTS = (
    "429",
    "500",
    "502",
    "503",
    "drop",
    "timeout",
    "truncated",
    "not_json",
    "no_choices",
    "empty_choices",
)
FAULT_KINDS = TRANSIENT_FAULTS + ("html",)  # "html": a 200 web page, i.e. not a Chat Completions API
CHARS_PER_TOKEN = 4
TOKENS_PER_MESSAGE = 4
TOKENS_PER_IMAGE = 85

Responder = Callable[[dict[str, Any]], str]
# (request body, reply) -> the completion's `usage` object; see llm/scripted_usage.TokenUsage.
UsageCounter = Callable[[dict[str, Any], str], dict[str, Any]]


class ScriptedHTTPError(Exception):
    """Raise from a responder to answer with an OpenAI-style error body."""

    def __init__(
        self, status: int, message: str, *, param: str | None = None, headers: Mapping[str, str] | None = None
    ) -> None:
        super().__init__(message)
        self.status = status
        self.message = message
        self.param = param
        self.headers = dict(headers or {})


@dataclass(frozen=True)
class FaultPlan:
    """Which requests fail and how: `script` names the first requests' faults, then `rate` of the rest."""

    rate: float = 0.0  # share of requests (after the script) that get a fault drawn from `kinds`
    kinds: tuple[str, ...] = TRANSIENT_FAULTS
    seed: int = 0
    script: tuple[str | None, ...] = ()  # fault of request 0, 1, ...; None = answer normally
    retry_after_s: float | None = 0.0  # Retry-After on 429/503; None = no header
    retry_after_as_date: bool = False  # send Retry-After as an HTTP date instead of seconds
    timeout_sleep_s: float = 5.0  # how long a "timeout" request hangs before the connection closes
    reject_json_schema: bool = False  # answer 400 to response_format json_schema
    reject_json_object: bool = False  # answer 400 to response_format json_object

    def __post_init__(self) -> None:
        unknown = [k for k in (*self.kinds, *(s for s in self.script if s is not None)) if k not in FAULT_KINDS]
        if unknown:
            raise ValueError(f"unknown fault kinds {unknown}; known: {FAULT_KINDS}")
        if not 0.0 <= self.rate <= 1.0:
            raise ValueError("fault rate must be within [0, 1]")
        if self.rate > 0 and not self.kinds:
            raise ValueError("a positive fault rate needs at least one fault kind")

    def fault_for(self, index: int) -> str | None:
        """The fault of the index-th request (0-based), the same for the same seed whatever the arrival order."""
        if index < len(self.script):
            return self.script[index]
        if self.rate <= 0:
            return None
        rng = random.Random(f"{self.seed}:{index}")
        return rng.choice(self.kinds) if rng.random() < self.rate else None


@dataclass(frozen=True)
class RecordedRequest:
    index: int
    method: str
    path: str
    headers: dict[str, str]  # lower-case names
    body: dict[str, Any] | None
    received_at: float  # time.monotonic() of this process
    finished_at: float
    status: int | None  # None when the connection was dropped or hung up
    fault: str | None
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cached_tokens: int = 0

    @property
    def response_format(self) -> str:
        """The response_format type the client asked for ("text" when absent)."""
        fmt = (self.body or {}).get("response_format")
        return str(fmt.get("type", "text")) if isinstance(fmt, dict) else "text"


def estimate_usage(request_json: Mapping[str, Any], reply: str) -> tuple[int, int]:
    """(prompt_tokens, completion_tokens) estimated from text length, a flat count per image."""
    prompt = 0
    for message in request_json.get("messages", []) or []:
        if not isinstance(message, dict):
            continue
        prompt += TOKENS_PER_MESSAGE + math.ceil(len(message_text(message.get("content"))) / CHARS_PER_TOKEN)
        content = message.get("content")
        if isinstance(content, list):
            prompt += TOKENS_PER_IMAGE * sum(1 for p in content if isinstance(p, dict) and p.get("type") == "image_url")
    return prompt, max(1, math.ceil(len(reply) / CHARS_PER_TOKEN))


_OPTIONS_HEADER = re.compile(r"action options", re.IGNORECASE)
_OPTION_LINE = re.compile(r"^\s*\(?([A-Z])[.)]\s*(.*?)\s*$")


def parse_action_options(text: str) -> list[tuple[str, str]]:
    """The "<letter>. <text>" lines that follow an "Action options" line, in order."""
    lines = text.splitlines()
    # The phrase may also occur in prose (a task description); the list follows the header line.
    for start in (i for i, line in enumerate(lines) if _OPTIONS_HEADER.search(line)):
        options: list[tuple[str, str]] = []
        for line in lines[start + 1 :]:
            match = _OPTION_LINE.match(line)
            if match:
                options.append((match.group(1), match.group(2)))
            elif options or line.strip():
                break
        if options:
            return options
    return []


def _fill_schema(schema: Mapping[str, Any], action: str, thought: str) -> dict[str, Any]:
    reply: dict[str, Any] = {}
    for name, prop in (schema.get("properties") or {}).items():
        kind = prop.get("type") if isinstance(prop, dict) else None
        lowered = name.lower()
        if "action" in lowered:
            reply[name] = action
        elif kind in ("number", "integer"):
            reply[name] = 0
        elif kind == "boolean":
            reply[name] = False
        elif "plan" in lowered:
            reply[name] = "Explore the nearest unvisited place."
        else:
            reply[name] = thought
    return reply


def first_move_responder(request_json: dict[str, Any]) -> str:
    """Pick the first non-stop action option of the prompt (stop when it is the only one)."""
    messages = [m for m in request_json.get("messages", []) if isinstance(m, dict)]
    user_texts = [message_text(m.get("content")) for m in reversed(messages) if m.get("role") == "user"]
    other_texts = [message_text(m.get("content")) for m in reversed(messages) if m.get("role") != "user"]
    options: list[tuple[str, str]] = []
    for text in user_texts + other_texts:  # the last user message first
        options = parse_action_options(text)
        if options:
            break
    moves = [o for o in options if not o[1].lower().startswith("stop")]
    chosen = moves[0] if moves else (options[0] if options else None)
    action = chosen[0] if chosen else "stop"
    thought = f"Scripted reply: option {action} is the first way forward." if moves else "Scripted reply: stopping."
    fmt = request_json.get("response_format")
    fmt_type = fmt.get("type") if isinstance(fmt, dict) else None
    if fmt_type == "json_schema":
        wrapper = fmt.get("json_schema") or {}
        schema = wrapper.get("schema", wrapper) if isinstance(wrapper, dict) else {}
        return json.dumps(_fill_schema(schema, action, thought))
    if fmt_type == "json_object":
        return json.dumps(
            {"thought": thought, "new_planning": "Explore the nearest unvisited place.", "action": action}
        )
    return f"Thought: {thought}\nNew Planning: Explore the nearest unvisited place.\nAction: {action}"


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"  # keep-alive, like a real API server
    # Headers and body go out in two writes; with Nagle the body would wait ~40 ms for the
    # client's delayed ACK and every request would look that slow.
    disable_nagle_algorithm = True
    server: _HTTPServer

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - stdlib signature
        return  # tests read the recorded requests instead of stderr noise

    def do_POST(self) -> None:  # noqa: N802 - stdlib name
        self.server.owner._handle(self)

    def do_GET(self) -> None:  # noqa: N802
        self.server.owner._handle(self)


class _HTTPServer(ThreadingHTTPServer):
    daemon_threads = True
    request_queue_size = 256  # many clients connect at once in concurrency tests
    owner: ScriptedChatServer


class ScriptedChatServer:
    """`with ScriptedChatServer(responder) as srv:` serves Chat Completions at `srv.base_url`."""

    def __init__(
        self,
        responder: Responder | None = None,
        *,
        latency_s: float = 0.0,
        faults: FaultPlan | None = None,
        port: int = 0,
        include_usage: bool = True,
        usage: UsageCounter | None = None,
    ) -> None:
        if latency_s < 0:
            raise ValueError("latency_s cannot be negative")
        self.responder: Responder = responder or first_move_responder
        self.latency_s = float(latency_s)
        self.faults = faults or FaultPlan()
        self.include_usage = include_usage
        self.usage = usage  # None: estimate usage from text length
        self._port = port
        self._lock = threading.Lock()
        self._idle = threading.Condition(self._lock)
        self._stopping = threading.Event()
        self._records: list[RecordedRequest] = []
        self._count = 0
        self._in_flight = 0
        self._max_in_flight = 0
        self._httpd: _HTTPServer | None = None
        self._thread: threading.Thread | None = None

    # -- lifecycle
    def start(self) -> ScriptedChatServer:
        httpd = _HTTPServer((LOOPBACK, self._port), _Handler)
        httpd.owner = self
        self._httpd = httpd
        self._stopping.clear()
        self._thread = threading.Thread(
            target=httpd.serve_forever, kwargs={"poll_interval": 0.05}, name="scripted-chat-server", daemon=True
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving; handlers still sleeping (latency, timeout faults) wake up and finish first."""
        self._stopping.set()
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()
            self._httpd = None
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        with self._idle:
            self._idle.wait_for(lambda: self._in_flight == 0, timeout=5)

    def __enter__(self) -> ScriptedChatServer:
        return self.start()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    @property
    def port(self) -> int:
        if self._httpd is None:
            raise RuntimeError("the server is not running")
        return int(self._httpd.server_address[1])

    @property
    def base_url(self) -> str:
        return f"http://{LOOPBACK}:{self.port}/v1"

    # -- what tests assert on
    @property
    def requests(self) -> list[RecordedRequest]:
        """Finished requests in the order they finished."""
        with self._lock:
            return list(self._records)

    @property
    def request_count(self) -> int:
        """Requests received so far (finished or not)."""
        with self._lock:
            return self._count

    @property
    def max_in_flight(self) -> int:
        with self._lock:
            return self._max_in_flight

    def received_times(self) -> list[float]:
        """Arrival times (time.monotonic) of finished requests, sorted."""
        return sorted(r.received_at for r in self.requests)

    # -- request handling (runs in the handler thread)
    def _handle(self, handler: _Handler) -> None:
        received = time.monotonic()
        with self._lock:
            index = self._count
            self._count += 1
            self._in_flight += 1
            self._max_in_flight = max(self._max_in_flight, self._in_flight)
        outcome: dict[str, Any] = {
            "index": index,
            "received_at": received,
            "headers": {k.lower(): v for k, v in handler.headers.items()},
            "body": None,
            "status": None,
            "fault": None,
            "usage": (0, 0, 0),
            "recorded": False,
        }
        try:
            length = int(handler.headers.get("Content-Length") or 0)
            raw_body = handler.rfile.read(length) if length else b""
            if handler.command != "POST" or handler.path.split("?")[0] != CHAT_PATH:
                self._answer_other(handler, outcome)
                return
            try:
                parsed = json.loads(raw_body or b"null")
            except (json.JSONDecodeError, UnicodeDecodeError):
                self._send_error(handler, outcome, 400, "We could not parse the JSON body of your request.")
                return
            if not isinstance(parsed, dict):
                self._send_error(handler, outcome, 400, "The request body must be a JSON object.")
                return
            outcome["body"] = body = parsed
            if self.latency_s:
                self._stopping.wait(self.latency_s)
            fault = self.faults.fault_for(index)
            if fault is not None:
                outcome["fault"] = fault
                self._inject(handler, outcome, fault, body)
                return
            self._answer(handler, outcome, body)
        except (TimeoutError, BrokenPipeError, ConnectionResetError):
            handler.close_connection = True  # the client went away; nothing to answer
        finally:
            self._record(handler, outcome)

    def _record(self, handler: _Handler, outcome: dict[str, Any]) -> None:
        # Called just before the answer is written, so a client that has its reply always
        # finds its request recorded.
        if outcome["recorded"]:
            return
        outcome["recorded"] = True
        with self._idle:
            self._in_flight -= 1
            self._idle.notify_all()
            self._records.append(
                RecordedRequest(
                    index=outcome["index"],
                    method=handler.command,
                    path=handler.path,
                    headers=outcome["headers"],
                    body=outcome["body"],
                    received_at=outcome["received_at"],
                    finished_at=time.monotonic(),
                    status=outcome["status"],
                    fault=outcome["fault"],
                    prompt_tokens=outcome["usage"][0],
                    completion_tokens=outcome["usage"][1],
                    cached_tokens=outcome["usage"][2],
                )
            )

    def _answer(self, handler: _Handler, outcome: dict[str, Any], body: dict[str, Any]) -> None:
        fmt = body.get("response_format")
        fmt_type = fmt.get("type") if isinstance(fmt, dict) else None
        if (fmt_type == "json_schema" and self.faults.reject_json_schema) or (
            fmt_type == "json_object" and self.faults.reject_json_object
        ):
            self._send_error(
                handler,
                outcome,
                400,
                f"Invalid parameter: 'response_format' of type '{fmt_type}' is not supported with this model.",
                param="response_format",
            )
            return
        try:
            reply = self.responder(body)
        except ScriptedHTTPError as exc:
            self._send_error(handler, outcome, exc.status, exc.message, param=exc.param, headers=exc.headers)
            return
        except Exception as exc:  # a responder bug shows up as a 500 the test can see
            self._send_error(handler, outcome, 500, f"responder failed: {type(exc).__name__}: {exc}")
            return
        self._send_json(handler, outcome, 200, self._completion(outcome, body=body, reply=reply))

    def _completion(self, outcome: dict[str, Any], *, body: dict[str, Any], reply: str) -> dict[str, Any]:
        if self.usage is not None:
            usage = self.usage(body, reply)
        else:
            prompt_tokens, completion_tokens = estimate_usage(body, reply)
            usage = {
                "prompt_tokens": prompt_tokens,
                "completion_tokens": completion_tokens,
                "total_tokens": prompt_tokens + completion_tokens,
            }
        cached = (usage.get("prompt_tokens_details") or {}).get("cached_tokens", 0)
        outcome["usage"] = (usage["prompt_tokens"], usage["completion_tokens"], cached)
        completion: dict[str, Any] = {
            "id": f"chatcmpl-scripted-{random.getrandbits(48):012x}",
            "object": "chat.completion",
            "created": int(time.time()),
            "model": str(body.get("model", "scripted")),
            "choices": [{"index": 0, "message": {"role": "assistant", "content": reply}, "finish_reason": "stop"}],
        }
        if self.include_usage:
            completion["usage"] = usage
        return completion

    def _retry_after_header(self) -> dict[str, str]:
        seconds = self.faults.retry_after_s
        if seconds is None:
            return {}
        if self.faults.retry_after_as_date:
            return {"Retry-After": formatdate(math.ceil(time.time() + seconds), usegmt=True)}
        return {"Retry-After": f"{seconds:g}"}

    def _inject(self, handler: _Handler, outcome: dict[str, Any], fault: str, body: dict[str, Any]) -> None:
        if fault == "429":
            self._send_error(
                handler,
                outcome,
                429,
                "Rate limit reached for requests (scripted).",
                headers=self._retry_after_header(),
                code="rate_limit_exceeded",
            )
        elif fault in ("500", "502", "503"):
            headers = self._retry_after_header() if fault == "503" else {}
            self._send_error(
                handler, outcome, int(fault), f"The server had an error (scripted {fault}).", headers=headers
            )
        elif fault == "drop":
            self._hang_up(handler, outcome)
        elif fault == "timeout":
            self._stopping.wait(self.faults.timeout_sleep_s)
            self._hang_up(handler, outcome)
        elif fault == "truncated":
            full = json.dumps(self._completion({}, body=body, reply=self.responder(body))).encode()
            self._send_bytes(handler, outcome, 200, full[: len(full) // 2], "application/json")
        elif fault == "not_json":
            self._send_bytes(handler, outcome, 200, b"upstream said: everything is fine", "application/json")
        elif fault == "no_choices":
            self._send_json(handler, outcome, 200, {"id": "chatcmpl-scripted", "object": "chat.completion"})
        elif fault == "empty_choices":
            self._send_json(
                handler, outcome, 200, {"id": "chatcmpl-scripted", "object": "chat.completion", "choices": []}
            )
        elif fault == "html":
            self._send_bytes(
                handler, outcome, 200, b"<!doctype html><html><body>Welcome</body></html>", "text/html; charset=utf-8"
            )

    def _answer_other(self, handler: _Handler, outcome: dict[str, Any]) -> None:
        if handler.command == "GET" and handler.path.split("?")[0] == MODELS_PATH:
            self._send_json(handler, outcome, 200, {"object": "list", "data": [{"id": "scripted", "object": "model"}]})
            return
        self._send_bytes(
            handler, outcome, 404, b"<html><body><h1>404 Not Found</h1></body></html>", "text/html; charset=utf-8"
        )

    def _hang_up(self, handler: _Handler, outcome: dict[str, Any]) -> None:
        self._record(handler, outcome)
        handler.close_connection = True
        try:
            handler.connection.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass

    def _send_error(
        self,
        handler: _Handler,
        outcome: dict[str, Any],
        status: int,
        message: str,
        *,
        param: str | None = None,
        headers: Mapping[str, str] | None = None,
        code: str | None = None,
    ) -> None:
        error_type = "invalid_request_error" if status < 500 else "server_error"
        body = {"error": {"message": message, "type": error_type, "param": param, "code": code}}
        self._send_json(handler, outcome, status, body, headers=headers)

    def _send_json(
        self,
        handler: _Handler,
        outcome: dict[str, Any],
        status: int,
        body: Any,
        headers: Mapping[str, str] | None = None,
    ) -> None:
        self._send_bytes(handler, outcome, status, json.dumps(body).encode(), "application/json", headers)

    def _send_bytes(
        self,
        handler: _Handler,
        outcome: dict[str, Any],
        status: int,
        payload: bytes,
        content_type: str,
        headers: Mapping[str, str] | None = None,
    ) -> None:
        outcome["status"] = status
        self._record(handler, outcome)
        handler.send_response(status)
        handler.send_header("Content-Type", content_type)
        handler.send_header("Content-Length", str(len(payload)))
        for name, value in (headers or {}).items():
            handler.send_header(name, value)
        handler.end_headers()
        handler.wfile.write(payload)
        handler.wfile.flush()


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """Serve the built-in first-move responder until interrupted."""
    parser = argparse.ArgumentParser(
        prog="python -m mapgpt_cli.llm.scripted_server",
        description="A loopback Chat Completions server that answers with the first non-stop action option.",
    )
    parser.add_argument("--port", type=int, default=8000, help="port on 127.0.0.1 (0 picks a free one)")
    parser.add_argument("--latency", type=float, default=0.0, help="seconds to wait before each answer")
    parser.add_argument("--fault-rate", type=float, default=0.0, help="share of requests that get a transient fault")
    parser.add_argument("--seed", type=int, default=0, help="seed of the fault draw")
    parser.add_argument(
        "--real-tokens",
        action="store_true",
        help="report usage counted with the model's real tokenizer, cached prompt tokens included",
    )
    args = parser.parse_args(argv)
    if args.latency < 0 or not 0.0 <= args.fault_rate <= 1.0:
        parser.error("--latency must be >= 0 and --fault-rate within [0, 1]")
    usage = None
    if args.real_tokens:
        from mapgpt_cli.llm.scripted_usage import TokenUsage

        usage = TokenUsage()
    server = ScriptedChatServer(
        latency_s=args.latency, port=args.port, faults=FaultPlan(rate=args.fault_rate, seed=args.seed), usage=usage
    )
    try:
        server.start()
    except OSError as exc:
        print(f"error: cannot listen on {LOOPBACK}:{args.port}: {exc.strerror}", file=sys.stderr)
        return 1
    print(f"serving Chat Completions on {server.base_url} (Ctrl-C to stop)", flush=True)
    # Started in the background SIGINT may be ignored; stop cleanly on SIGINT and SIGTERM alike.
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _interrupt)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
