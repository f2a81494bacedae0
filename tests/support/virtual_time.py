"""An asyncio event loop on a virtual clock: timers fire in order at once, and time jumps to them.

Whenever nothing is ready to run, the loop advances its clock to the next timer instead of
waiting, so `asyncio.sleep(60)` takes no real time and every wait is measured exactly. Pass
`loop.time` as a component's clock. For logic only: real sockets would see their timeouts fire.
"""

from __future__ import annotations

import asyncio
import selectors
from collections.abc import Coroutine
from typing import Any, TypeVar

T = TypeVar("T")


class _JumpingSelector(selectors.DefaultSelector):  # type: ignore[misc,valid-type]
    def __init__(self, loop: VirtualTimeLoop) -> None:
        super().__init__()
        self._owner = loop

    def select(self, timeout: float | None = None) -> list[Any]:
        events = super().select(0)
        if events or timeout is None or timeout <= 0:
            if not events and timeout is None:
                raise RuntimeError("virtual time: every task waits and no timer is set (a deadlock)")
            return events
        self._owner.now += timeout
        return []


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """`loop.time()` is virtual; it starts at 1000 s."""

    def __init__(self) -> None:
        self.now = 1000.0
        super().__init__(_JumpingSelector(self))

    def time(self) -> float:
        return self.now


def run_virtual(coro_fn: Any) -> Any:
    """Run `coro_fn(loop)` (an async function given the loop) to completion on a fresh virtual-time loop."""
    loop = VirtualTimeLoop()
    try:
        coro: Coroutine[Any, Any, Any] = coro_fn(loop)
        return loop.run_until_complete(coro)
    finally:
        loop.close()
