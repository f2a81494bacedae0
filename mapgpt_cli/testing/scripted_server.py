"""A real OpenAI Chat Completions server on 127.0.0.1 for tests, benchmarks and offline recording.

`responder(request_json) -> str` writes each reply; the server wraps it in a chat.completion
body with estimated `usage`, records every request (timestamps, in-flight maximum), can add a
fixed latency, can refuse response formats with 400, and injects faults from a seeded plan:
429 with Retry-After, 500/502/503, dropped connections, timeouts, truncated or non-JSON bodies,
missing or empty `choices`, an HTML page. With `limits` (testing/limits.ProviderLimits) it
enforces a provider's rate limits: a token bucket, `x-ratelimit-*` headers, 429s with
Retry-After, an exhausted quota.

Run standalone: `python -m mapgpt_cli.testing.scripted_server --port 8000 --latency 0.1 [--tpm 60000]`.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
import time
from collections.abc import Callable
from email.utils import formatdate
from types import TracebackType
from typing import Any

from mapgpt_cli.testing.faults import FaultPlan
from mapgpt_cli.testing.http_server import Exchange, LoopbackServer, serve_until_interrupted
from mapgpt_cli.testing.limits import ProviderLimits
from mapgpt_cli.testing.responders import (
    Responder,
    ScriptedHTTPError,
    estimate_usage,
    first_move_responder,
    stop_and_ground_responder,
)
from mapgpt_cli.testing.server_profiles import ServerProfile
from mapgpt_cli.testing.token_usage import TokenUsage

# (request body, reply) -> the completion's `usage` object; see testing/token_usage.TokenUsage.
UsageCounter = Callable[[dict[str, Any], str], dict[str, Any]]

CHAT_PATH = "/v1/chat/completions"
MODELS_PATH = "/v1/models"


class ScriptedChatServer(LoopbackServer):
    """`with ScriptedChatServer(responder) as srv:` serves Chat Completions at `srv.base_url`."""

    thread_name = "scripted-chat-server"

    def __init__(
        self,
        responder: Responder | None = None,
        *,
        latency_s: float = 0.0,
        faults: FaultPlan | None = None,
        port: int = 0,
        include_usage: bool = True,
        usage: UsageCounter | None = None,
        profile: ServerProfile | None = None,
        fail_on_responder_errors: bool = True,
        limits: ProviderLimits | None = None,
    ) -> None:
        if latency_s < 0:
            raise ValueError("latency_s cannot be negative")
        super().__init__(port=port)
        self.responder: Responder = responder or first_move_responder
        self.latency_s = float(latency_s)
        self.faults = faults or FaultPlan()
        self.include_usage = include_usage
        self.usage = usage  # None: estimate usage from text length
        self.profile = profile or ServerProfile()  # what it refuses, as a real server would
        # A responder that raises (a failed assert in a test's responder, say) answers 500, which a
        # client retries away; recorded here, they fail the `with` block that ran the server.
        self.responder_errors: list[str] = []
        self.fail_on_responder_errors = fail_on_responder_errors
        self.limits = limits

    @property
    def base_url(self) -> str:
        return f"{self.origin}/v1"

    def respond(self, exchange: Exchange) -> None:
        if exchange.method != "POST" or exchange.route != CHAT_PATH:
            self._answer_other(exchange)
            return
        try:
            parsed = json.loads(exchange.raw_body or b"null")
        except (json.JSONDecodeError, UnicodeDecodeError):
            exchange.send_error(400, "We could not parse the JSON body of your request.")
            return
        if not isinstance(parsed, dict):
            exchange.send_error(400, "The request body must be a JSON object.")
            return
        exchange.body = body = parsed
        limit_headers: dict[str, str] = {}
        if self.limits is not None:
            # Booked on arrival, as a provider does, before the model spends any time on it.
            admission = self.limits.admit(body)
            if not admission.admitted:
                exchange.fault = "quota" if admission.quota else "rate_limit"
                code = "insufficient_quota" if admission.quota else "rate_limit_exceeded"
                exchange.send_error(
                    429,
                    admission.message,
                    headers=admission.headers,
                    code=code,
                    error_type=code if admission.quota else None,
                )
                return
            limit_headers = admission.headers
        if self.latency_s:
            self.stopping.wait(self.latency_s)
        fault = self.faults.fault_for(exchange.index)
        if fault is not None:
            exchange.fault = fault
            self._inject(exchange, fault, body)
            return
        self._answer(exchange, body, limit_headers)

    def _answer(self, exchange: Exchange, body: dict[str, Any], headers: dict[str, str] | None = None) -> None:
        refusal = self.profile.refusal(body)
        if refusal is not None:
            status, message, param, code = refusal
            exchange.send_error(status, message, param=param, code=code)
            return
        fmt = body.get("response_format")
        fmt_type = fmt.get("type") if isinstance(fmt, dict) else None
        if (fmt_type == "json_schema" and self.faults.reject_json_schema) or (
            fmt_type == "json_object" and self.faults.reject_json_object
        ):
            exchange.send_error(
                400,
                f"Invalid parameter: 'response_format' of type '{fmt_type}' is not supported with this model.",
                param="response_format",
            )
            return
        try:
            reply = self.responder(body)
        except ScriptedHTTPError as exc:
            exchange.send_error(exc.status, exc.message, param=exc.param, headers=exc.headers)
            return
        except Exception as exc:  # a responder bug shows up as a 500 the test can see
            with self._lock:
                self.responder_errors.append(f"{type(exc).__name__}: {exc}")
            exchange.send_error(500, f"responder failed: {type(exc).__name__}: {exc}")
            return
        exchange.send_json(200, self._completion(exchange, body=body, reply=reply), headers=headers)

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        super().__exit__(exc_type, exc, tb)
        if exc_type is None and self.responder_errors and self.fail_on_responder_errors:
            raise AssertionError(
                f"the scripted responder raised {len(self.responder_errors)} times (answered as 500s): "
                + "; ".join(self.responder_errors[:3])
            )

    def _completion(self, exchange: Exchange | None, *, body: dict[str, Any], reply: str) -> dict[str, Any]:
        read = dict(self.profile.read_by_model(body))
        if self.usage is not None:
            usage = self.usage(read, reply)
        else:
            prompt_tokens, completion_tokens = estimate_usage(read, reply)
            usage = {
                "prompt_tokens": prompt_tokens,
                "completion_tokens": completion_tokens,
                "total_tokens": prompt_tokens + completion_tokens,
            }
        thinking = self.profile.reasoning_usage(int(usage["completion_tokens"]), body)
        if thinking:
            usage = {**usage, **thinking}
            usage["total_tokens"] = usage["prompt_tokens"] + usage["completion_tokens"]
        if exchange is not None:
            cached = (usage.get("prompt_tokens_details") or {}).get("cached_tokens", 0)
            exchange.usage = (usage["prompt_tokens"], usage["completion_tokens"], cached)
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

    def _inject(self, exchange: Exchange, fault: str, body: dict[str, Any]) -> None:
        if fault == "429":
            exchange.send_error(
                429,
                "Rate limit reached for requests (scripted).",
                headers=self._retry_after_header(),
                code="rate_limit_exceeded",
            )
        elif fault in ("500", "502", "503"):
            headers = self._retry_after_header() if fault == "503" else {}
            exchange.send_error(int(fault), f"The server had an error (scripted {fault}).", headers=headers)
        elif fault == "drop":
            exchange.hang_up()
        elif fault == "timeout":
            self.stopping.wait(self.faults.timeout_sleep_s)
            exchange.hang_up()
        elif fault == "truncated":
            full = json.dumps(self._completion(None, body=body, reply=self.responder(body))).encode()
            exchange.send_bytes(200, full[: len(full) // 2], "application/json")
        elif fault == "not_json":
            exchange.send_bytes(200, b"upstream said: everything is fine", "application/json")
        elif fault == "no_choices":
            exchange.send_json(200, {"id": "chatcmpl-scripted", "object": "chat.completion"})
        elif fault == "empty_choices":
            exchange.send_json(200, {"id": "chatcmpl-scripted", "object": "chat.completion", "choices": []})
        elif fault == "html":
            exchange.send_bytes(200, b"<!doctype html><html><body>Welcome</body></html>", "text/html; charset=utf-8")

    def _answer_other(self, exchange: Exchange) -> None:
        if exchange.method == "GET" and exchange.route == MODELS_PATH:
            exchange.send_json(200, {"object": "list", "data": [{"id": "scripted", "object": "model"}]})
            return
        exchange.send_bytes(404, b"<html><body><h1>404 Not Found</h1></body></html>", "text/html; charset=utf-8")


PROFILES = {
    "openai": ServerProfile(),
    "reasoning": ServerProfile(reasoning_model=True),
    "llama-cpp-python": ServerProfile(json_schema_500=True),
    "llama-cpp-python-gemma": ServerProfile(json_schema_500=True, drops_system=True),
    "llama-server-text": ServerProfile(images_500=True),
}


def main(argv: list[str] | None = None) -> int:
    """Serve the built-in first-move responder until interrupted."""
    parser = argparse.ArgumentParser(
        prog="python -m mapgpt_cli.testing.scripted_server",
        description="A loopback Chat Completions server that answers with the first non-stop action option.",
    )
    parser.add_argument("--port", type=int, default=8000, help="port on 127.0.0.1 (0 picks a free one)")
    parser.add_argument("--latency", type=float, default=0.0, help="seconds to wait before each answer")
    parser.add_argument("--fault-rate", type=float, default=0.0, help="share of requests that get a transient fault")
    parser.add_argument("--seed", type=int, default=0, help="seed of the fault draw")
    parser.add_argument(
        "--profile",
        choices=tuple(PROFILES),
        default="openai",
        help="refuse what that server refuses: reasoning (max_tokens, temperature 0), llama-cpp-python "
        "(json_schema with a 500), llama-cpp-python-gemma (that, and the system message dropped unseen), "
        "llama-server-text (images with a 500)",
    )
    parser.add_argument(
        "--real-tokens",
        action="store_true",
        help="report usage counted with the model's real tokenizer, cached prompt tokens included",
    )
    parser.add_argument("--tpm", type=int, default=None, help="enforce a tokens-per-minute limit as OpenAI does")
    parser.add_argument("--rpm", type=int, default=None, help="enforce a requests-per-minute limit as OpenAI does")
    parser.add_argument(
        "--no-limit-headers",
        action="store_true",
        help="with --tpm/--rpm: 429s carry only Retry-After, no x-ratelimit-*",
    )
    parser.add_argument("--quota-exhausted", action="store_true", help="answer every request 429 insufficient_quota")
    parser.add_argument(
        "--stop-and-ground",
        action="store_true",
        help="stop as soon as stopping is offered, and answer --grounding requests (REVERIE) by the instruction's words",
    )
    args = parser.parse_args(argv)
    if args.latency < 0 or not 0.0 <= args.fault_rate <= 1.0:
        parser.error("--latency must be >= 0 and --fault-rate within [0, 1]")
    if (args.tpm is not None and args.tpm <= 0) or (args.rpm is not None and args.rpm <= 0):
        parser.error("--tpm and --rpm must be positive")
    limits = None
    if args.tpm or args.rpm or args.quota_exhausted:
        limits = ProviderLimits(
            tpm=args.tpm, rpm=args.rpm, headers=not args.no_limit_headers, quota_exhausted=args.quota_exhausted
        )
    server = ScriptedChatServer(
        stop_and_ground_responder if args.stop_and_ground else None,
        latency_s=args.latency,
        port=args.port,
        faults=FaultPlan(rate=args.fault_rate, seed=args.seed),
        usage=TokenUsage() if args.real_tokens else None,
        profile=PROFILES[args.profile],
        limits=limits,
    )
    return serve_until_interrupted(server, "Chat Completions")


if __name__ == "__main__":
    sys.exit(main())
