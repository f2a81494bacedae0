"""The first-answer gate: one request at a time until the server has answered once, then no gate at all.

A refusal every request would meet (a wrong URL, an exhausted quota, a parameter the server does
not take) is then met by one request, and adapted to or reported once, instead of once per request
in flight. The Chat Completions client holds its requests at the gate until one gets a usable
answer; the rate limiter opens only one slot until any answer comes back. Both use this one gate.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager


class FirstAnswerGate:
    """Closed until `open()`; while closed, `turn()` lets one caller through at a time."""

    def __init__(self) -> None:
        self.answered = False
        # asyncio locks belong to one loop; a gate reused by a later asyncio.run gets a fresh lock.
        self._lock: tuple[asyncio.AbstractEventLoop, asyncio.Lock] | None = None

    def open(self) -> None:
        """The server has answered: every later request goes straight through."""
        self.answered = True

    def slots(self, limit: int) -> int:
        """How many requests may be in flight: one while the gate is closed, else `limit`."""
        return limit if self.answered else 1

    @asynccontextmanager
    async def turn(self) -> AsyncIterator[bool]:
        """Wait for this caller's turn; yields True when it goes alone (still nothing answered)."""
        if self.answered:
            yield False
            return
        loop = asyncio.get_running_loop()
        if self._lock is None or self._lock[0] is not loop:
            self._lock = (loop, asyncio.Lock())
        async with self._lock[1]:
            # the request ahead may have been answered while this one waited
            yield not self.answered
