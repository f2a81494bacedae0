"""What a provider says about its rate limits: `x-ratelimit-*` headers and the body of a 429.

OpenAI (and servers that copy it) send on every answer `x-ratelimit-{limit,remaining,reset}-
{requests,tokens}`: the per-minute limit, what is left of it, and when it is whole again, as a
duration like `6m0s`, `1s` or `120ms`. A 429 is either a rate limit (wait and send again) or a
quota (`insufficient_quota`: no credit left, waiting does not help).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

DIMENSIONS = ("requests", "tokens")
QUOTA_CODES = ("insufficient_quota",)
_UNIT_SECONDS = {"ms": 0.001, "s": 1.0, "m": 60.0, "h": 3600.0, "d": 86400.0}
_DURATION = re.compile(r"(\d+(?:\.\d+)?)(ms|s|m|h|d)")


def parse_duration(value: str | None) -> float | None:
    """Seconds of a reset duration (`6m0s`, `1.5s`, `120ms`, `1h2m`, or plain seconds); None if unreadable."""
    if value is None:
        return None
    text = value.strip().lower()
    if not text:
        return None
    try:
        seconds = float(text)
    except ValueError:
        pass
    else:
        return seconds if seconds >= 0 else None
    position, total = 0, 0.0
    for match in _DURATION.finditer(text):
        if match.start() != position:
            return None
        total += float(match.group(1)) * _UNIT_SECONDS[match.group(2)]
        position = match.end()
    return total if position == len(text) and position > 0 else None


def _whole(value: str | None) -> int | None:
    if value is None:
        return None
    try:
        number = float(value.strip())
    except ValueError:
        return None
    return int(number) if number >= 0 else None


@dataclass(frozen=True)
class LimitState:
    """One limit as the server reported it: the per-minute limit, what is left, seconds until it is whole."""

    limit: int
    remaining: int
    reset_s: float | None


@dataclass(frozen=True)
class LimitHeaders:
    """The request and token limits an answer reported (None where it said nothing)."""

    requests: LimitState | None = None
    tokens: LimitState | None = None

    def exhausted(self) -> str | None:
        """The dimension with nothing left ("tokens" before "requests"), if any."""
        for name in ("tokens", "requests"):
            state = getattr(self, name)
            if state is not None and state.remaining <= 0:
                return name
        return None


def limit_headers(headers: Mapping[str, str]) -> LimitHeaders | None:
    """The `x-ratelimit-*` headers of an answer; None when it carries neither limit."""
    states: dict[str, LimitState] = {}
    for name in DIMENSIONS:
        limit = _whole(headers.get(f"x-ratelimit-limit-{name}"))
        remaining = _whole(headers.get(f"x-ratelimit-remaining-{name}"))
        if limit is None or remaining is None or limit <= 0:
            continue
        reset = parse_duration(headers.get(f"x-ratelimit-reset-{name}"))
        states[name] = LimitState(limit, min(remaining, limit), reset)
    if not states:
        return None
    return LimitHeaders(**states)


def is_quota_error(body: Any) -> bool:
    """True when a 429 body says the account is out of quota (code or type `insufficient_quota`)."""
    error = body.get("error") if isinstance(body, Mapping) else None
    if not isinstance(error, Mapping):
        return False
    return any(str(error.get(field) or "") in QUOTA_CODES for field in ("code", "type"))


def describe_limit(headers: LimitHeaders | None) -> str:
    """The limit a 429 names, e.g. "the tokens-per-minute limit (60,000)"; "the rate limit" when unknown."""
    name = headers.exhausted() if headers is not None else None
    if headers is None or name is None:
        return "the rate limit"
    state = getattr(headers, name)
    return f"the {name}-per-minute limit ({state.limit:,})"


def format_seconds(seconds: float) -> str:
    """A wait for people: `45 s`, `12 min`, `5.0 h`."""
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
