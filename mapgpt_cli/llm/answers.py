"""Reading one Chat Completions answer: a usable body, or the error it is (fatal, transient, a refused parameter).

The 429 branch stays with the client (it feeds the rate limiter); everything else a status and a
body can say is decided here, from the answer alone and whether the server has answered before.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import httpx

from mapgpt_cli.errors import FatalLLMError, LLMError
from mapgpt_cli.http_headers import retry_after_from
from mapgpt_cli.llm.endpoint import API_KEY_ENV
from mapgpt_cli.llm.params import refused_parameter
from mapgpt_cli.llm.retry_policy import TransientError
from mapgpt_cli.llm.wire import one_line


class ParameterRefused(Exception):
    """The server refused one of the request's parameters (or its images)."""

    def __init__(self, parameter: str, shown: str) -> None:
        super().__init__(shown)
        self.parameter = parameter
        self.shown = shown


def _not_chat_completions(endpoint: str, redact: Callable[[str], str], what: str) -> LLMError:
    return FatalLLMError(
        redact(f"{endpoint} is not a Chat Completions API ({what}); check the base URL (it usually ends in /v1)")
    )


def read_answer(
    response: httpx.Response,
    body: dict[str, Any],
    *,
    message: str | None,
    param: str | None,
    endpoint: str,
    answered: bool,
    redact: Callable[[str], str],
) -> dict[str, Any]:
    """The parsed body of a usable (non-429) answer; raises TransientError, ParameterRefused or LLMError otherwise.

    `message` and `param` are the answer's error body read by wire.error_message; `answered`, whether
    the server has given a usable answer before (an HTML page is then a gateway's, not a wrong URL).
    """
    status = response.status_code
    shown = one_line(redact(message)) if message else None
    if status >= 400 and status not in (401, 403):
        # Whatever the status: llama.cpp's server refuses json_schema with a 500.
        refused = refused_parameter(message or response.text, param, body)
        if refused is not None:
            raise ParameterRefused(refused, f"HTTP {status}: {shown or one_line(redact(response.text))}")
    if status >= 500:
        raise TransientError(
            f"{status} server error{': ' + shown if shown else ''}", retry_after_from(response.headers)
        )
    if status in (404, 405) and message is None:
        raise _not_chat_completions(endpoint, redact, f"HTTP {status} on POST")
    if 300 <= status < 400:
        raise _not_chat_completions(
            endpoint, redact, f"HTTP {status} redirect to {response.headers.get('location', '?')}"
        )
    if status in (401, 403, 404):
        # A refused key or an unknown model fails every request alike.
        hint = f"check the API key (${API_KEY_ENV} or --api-key-env)" if status != 404 else "check --llm and --base-url"
        raise FatalLLMError(
            redact(
                f"model server refused the request (HTTP {status}): {shown or one_line(response.text) or 'no message'}; {hint}"
            )
        )
    if status >= 400:
        raise LLMError(
            redact(
                f"model server refused the request (HTTP {status}): {shown or one_line(response.text) or 'no message'}"
            )
        )
    content_type = response.headers.get("content-type", "").lower()
    try:
        raw = response.json()
    except ValueError:
        if "html" in content_type:
            if answered:
                # It has answered as an API before: a proxy or gateway page in between is transient.
                raise TransientError("an HTML page instead of a Chat Completions body") from None
            raise _not_chat_completions(endpoint, redact, "it answered with an HTML page") from None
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
