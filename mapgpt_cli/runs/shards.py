"""Sharded runs: split the selected episodes into N disjoint, balanced parts for N processes or machines.

Part I of N takes every N-th episode of the selection starting at position I-1. The selection is
deterministic (split order, then --limit / --episodes), so every machine computes the same
parts, their sizes differ by at most one, and together they are the selection, each episode once.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypeVar

from mapgpt_cli.errors import ConfigError

T = TypeVar("T")
_SHARD_RE = re.compile(r"\s*(\d+)\s*/\s*(\d+)\s*")


@dataclass(frozen=True)
class Shard:
    """Part `index` (1-based) of `count`."""

    index: int
    count: int

    def __post_init__(self) -> None:
        if self.count < 1 or not 1 <= self.index <= self.count:
            raise ConfigError(f"--shard must be I/N with 1 <= I <= N, got {self.index}/{self.count}")

    def __str__(self) -> str:
        return f"{self.index}/{self.count}"

    def select(self, items: Sequence[T]) -> list[T]:
        """This shard's items: every count-th one, from position index-1."""
        return list(items[self.index - 1 :: self.count])


def parse_shard(text: str) -> Shard:
    """'2/8' -> Shard(2, 8); anything else is a one-line error."""
    match = _SHARD_RE.fullmatch(text)
    if match is None:
        raise ConfigError(f"--shard must look like I/N (e.g. 2/8), got {text!r}")
    return Shard(int(match.group(1)), int(match.group(2)))
