"""A reusable loopback HTTP server for tests: a thread on 127.0.0.1, a log of every request.

Subclasses answer in `respond(exchange)` with the exchange's `send_json` / `send_error` /
`send_bytes` / `hang_up`; the base records each request (timestamps, status, the most requests
in flight at once) just before its answer goes out, so a client holding its reply always finds
its request recorded. The scripted Chat Completions server is built on it.
"""

from __future__ import annotations

import json
import signal
import socket
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from types import TracebackType
from typing import Any, TypeVar

LOOPBACK = "127.0.0.1"
_Server = TypeVar("_Server", bound="LoopbackServer")


@dataclass(frozen=True)
class RecordedRequest:
    """One finished request as the server saw it."""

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


@dataclass(eq=False)
class Exchange:
    """One request being answered: what came in, and the calls that send the answer."""

    server: LoopbackServer
    handler: _Handler
    index: int  # arrival order, from 0
    received_at: float  # time.monotonic() of this process
    raw_body: bytes = b""
    body: dict[str, Any] | None = None  # the parsed JSON object, once a subclass has read it
    status: int | None = None
    fault: str | None = None
    usage: tuple[int, int, int] = (0, 0, 0)  # (prompt_tokens, completion_tokens, cached_tokens) for the log
    recorded: bool = False

    @property
    def method(self) -> str:
        return self.handler.command

    @property
    def path(self) -> str:
        return self.handler.path

    @property
    def route(self) -> str:
        """The path without its query string."""
        return self.path.split("?")[0]

    @property
    def headers(self) -> dict[str, str]:
        """The request headers, names in lower case."""
        return {k.lower(): v for k, v in self.handler.headers.items()}

    def log_entry(self, finished_at: float) -> RecordedRequest:
        """The exchange as the request log keeps it."""
        prompt_tokens, completion_tokens, cached_tokens = self.usage
        return RecordedRequest(
            self.index,
            self.method,
            self.path,
            self.headers,
            self.body,
            self.received_at,
            finished_at,
            self.status,
            self.fault,
            prompt_tokens,
            completion_tokens,
            cached_tokens,
        )

    def send_bytes(
        self, status: int, payload: bytes, content_type: str, headers: Mapping[str, str] | None = None
    ) -> None:
        self.status = status
        self.server._record(self)
        handler = self.handler
        handler.send_response(status)
        handler.send_header("Content-Type", content_type)
        handler.send_header("Content-Length", str(len(payload)))
        for name, value in (headers or {}).items():
            handler.send_header(name, value)
        handler.end_headers()
        handler.wfile.write(payload)
        handler.wfile.flush()

    def send_json(self, status: int, body: Any, headers: Mapping[str, str] | None = None) -> None:
        self.send_bytes(status, json.dumps(body).encode(), "application/json", headers)

    def send_error(
        self,
        status: int,
        message: str,
        *,
        param: str | None = None,
        headers: Mapping[str, str] | None = None,
        code: str | None = None,
        error_type: str | None = None,
    ) -> None:
        """An OpenAI-style error body: {"error": {"message", "type", "param", "code"}}."""
        if error_type is None:
            error_type = "invalid_request_error" if status < 500 else "server_error"
        body = {"error": {"message": message, "type": error_type, "param": param, "code": code}}
        self.send_json(status, body, headers=headers)

    def hang_up(self) -> None:
        """Close the connection without an answer."""
        self.server._record(self)
        self.handler.close_connection = True
        try:
            self.handler.connection.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass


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
    owner: LoopbackServer

    def handle_error(self, request: Any, client_address: Any) -> None:
        # A client that hangs up mid-request (a run stopping, a killed process) is the normal end
        # of a connection here, not a server fault worth a traceback on the shared stderr.
        if isinstance(sys.exc_info()[1], ConnectionError):
            return
        super().handle_error(request, client_address)


class LoopbackServer:
    """`with Sub(...) as srv:` serves on 127.0.0.1 at `srv.port` until the block ends."""

    thread_name = "loopback-server"

    def __init__(self, *, port: int = 0) -> None:
        self._port = port
        self._lock = threading.Lock()
        self._idle = threading.Condition(self._lock)
        self.stopping = threading.Event()  # set on stop: sleeping handlers (latency, hangs) wake up
        self._records: list[RecordedRequest] = []
        self._count = 0
        self._in_flight = 0
        self._max_in_flight = 0
        self._httpd: _HTTPServer | None = None
        self._thread: threading.Thread | None = None

    def respond(self, exchange: Exchange) -> None:
        """Answer one request (in its handler thread); the body is in `exchange.raw_body`."""
        raise NotImplementedError

    # -- lifecycle
    def start(self: _Server) -> _Server:
        httpd = _HTTPServer((LOOPBACK, self._port), _Handler)
        httpd.owner = self
        self._httpd = httpd
        self.stopping.clear()
        self._thread = threading.Thread(
            target=httpd.serve_forever, kwargs={"poll_interval": 0.05}, name=self.thread_name, daemon=True
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving; handlers still sleeping (latency, timeout faults) wake up and finish first."""
        self.stopping.set()
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()
            self._httpd = None
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        with self._idle:
            self._idle.wait_for(lambda: self._in_flight == 0, timeout=5)

    def __enter__(self: _Server) -> _Server:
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
    def origin(self) -> str:
        """`http://127.0.0.1:<port>`, without a path."""
        return f"http://{LOOPBACK}:{self.port}"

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

    def wait_idle(self, timeout_s: float) -> bool:
        """Wait until no request is being answered (True), or `timeout_s` passes (False)."""
        with self._idle:
            return self._idle.wait_for(lambda: self._in_flight == 0, timeout=timeout_s)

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
        exchange = Exchange(self, handler, index, received)
        try:
            length = int(handler.headers.get("Content-Length") or 0)
            exchange.raw_body = handler.rfile.read(length) if length else b""
            self.respond(exchange)
        except (TimeoutError, BrokenPipeError, ConnectionResetError):
            handler.close_connection = True  # the client went away; nothing to answer
        finally:
            self._record(exchange)

    def _record(self, exchange: Exchange) -> None:
        if exchange.recorded:
            return
        exchange.recorded = True
        with self._idle:
            self._in_flight -= 1
            self._idle.notify_all()
            self._records.append(exchange.log_entry(time.monotonic()))


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def serve_until_interrupted(server: LoopbackServer, what: str) -> int:
    """Start `server`, say where it listens, serve until SIGINT or SIGTERM; the exit status for main()."""
    try:
        server.start()
    except OSError as exc:
        print(f"error: cannot listen on {LOOPBACK}:{server._port}: {exc.strerror}", file=sys.stderr)
        return 1
    url = getattr(server, "base_url", f"http://{LOOPBACK}:{server.port}")  # the API root where a server has one
    print(f"serving {what} on {url} (Ctrl-C to stop)", flush=True)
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
