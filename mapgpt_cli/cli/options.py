"""Flags that several commands share, so they are spelled and documented once."""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

import typer

from mapgpt_cli.config import ClientConfig, Dataset

DataDirOption: Any = typer.Option(
    None, "--data-dir", help="Data folder (default: $MAPGPT_DATA, else the per-user data folder)."
)
DatasetOption: Any = typer.Option(Dataset.R2R.value, "--dataset", help="r2r, reverie (original release) or reverie-v2.")
FormatOption: Any = typer.Option("table", "--format", help="table, json, csv or markdown.")
QuietOption: Any = typer.Option(False, "--quiet", help="No progress bar.")
SplitOption: Any = typer.Option(
    "demo", "--split", help="train, val_seen, val_unseen, test, 72scenes (R2R), val_unseen_500 (REVERIE), demo."
)

# The Chat Completions client's flags, one per ClientConfig field (`mapgpt run`, `mapgpt views caption`).
_CLIENT_OPTIONS: dict[str, tuple[Any, Any]] = {
    "base_url": (
        str | None,
        typer.Option(
            None,
            "--base-url",
            help="OpenAI-compatible server, e.g. http://127.0.0.1:8000/v1 (default: $OPENAI_BASE_URL, else OpenAI).",
        ),
    ),
    "api_key_env": (
        str,
        typer.Option("OPENAI_API_KEY", "--api-key-env", help="Environment variable that holds the API key."),
    ),
    "cache_mode": (
        str,
        typer.Option("read-write", "--cache", help="Response cache: read-write, read-only (misses fail) or off."),
    ),
    "cache_dir": (
        Path | None,
        typer.Option(None, "--cache-dir", help="Folder of the response cache (default: the user cache folder)."),
    ),
    "prices_file": (
        Path | None,
        typer.Option(None, "--prices", help="JSON price table overriding the built-in one."),
    ),
    "rpm": (
        int | None,
        typer.Option(
            None, "--rpm", help="Requests per minute to stay under (besides the server's x-ratelimit headers)."
        ),
    ),
    "tpm": (
        int | None,
        typer.Option(None, "--tpm", help="Tokens per minute to stay under (besides the server's x-ratelimit headers)."),
    ),
    "rate_limit_wait_s": (
        float,
        typer.Option(
            3600.0,
            "--rate-limit-wait",
            help="Seconds the run may spend waiting out 429s in all before it stops (resumable).",
        ),
    ),
    "timeout_s": (
        float,
        typer.Option(
            600.0,
            "--timeout",
            help="Seconds to wait for one answer once connected (then it is retried); CPU servers and reasoning "
            "models can take minutes.",
        ),
    ),
    "connect_timeout_s": (
        float,
        typer.Option(10.0, "--connect-timeout", help="Seconds to wait for the server to accept a connection."),
    ),
    "max_attempts": (
        int,
        typer.Option(6, "--max-attempts", help="Tries per request on 429, 5xx, timeouts and dropped connections."),
    ),
    "system_message": (
        str,
        typer.Option(
            "system",
            "--system-message",
            help="system (as the paper's agent sends it) or as-user: folded into the first user message, for "
            "servers whose chat template has no system role.",
        ),
    ),
    "max_retry_time_s": (
        float,
        typer.Option(
            300.0,
            "--max-retry-time",
            help="Seconds one request may spend retrying before it counts as failed.",
        ),
    ),
}
CLIENT_FLAGS = tuple(_CLIENT_OPTIONS)

F = TypeVar("F", bound=Callable[..., Any])


def client_options(command: F) -> F:
    """Give a Typer command the client's flags (before `quiet`); it receives them as one `client: ClientConfig`."""
    signature = inspect.signature(command, eval_str=True)
    own = [p for p in signature.parameters.values() if p.name != "client"]
    added = [
        inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=option, annotation=kind)
        for name, (kind, option) in _CLIENT_OPTIONS.items()
    ]
    at = next((i for i, p in enumerate(own) if p.name == "quiet"), len(own))
    # Keyword-only parameters may follow the others in any order Typer lists them in.
    parameters = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in own]
    parameters[at:at] = added

    @functools.wraps(command)
    def with_client(*args: Any, **kwargs: Any) -> Any:
        flags = {name: kwargs.pop(name) for name in CLIENT_FLAGS}
        client = ClientConfig(**{name: value for name, value in flags.items() if value is not None})
        return command(*args, client=client, **kwargs)

    with_client.__signature__ = signature.replace(parameters=parameters)  # type: ignore[attr-defined]
    with_client.__annotations__ = {p.name: p.annotation for p in parameters}
    return cast(F, with_client)
