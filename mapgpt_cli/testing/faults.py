"""Fault plans: which requests of a scripted server fail, and how, from a seed."""

from __future__ import annotations

import random
from dataclasses import dataclass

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
