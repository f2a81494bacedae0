"""Token buckets as providers keep them: a minute's worth of capacity, refilled continuously.

A `Bucket` is a limit the user named (--tpm, --rpm): it starts full and every request takes its
cost. A `ServerBucket` is a limit the server reports in its `x-ratelimit-*` headers: each answer
resets the level to what the server said was left, less every booking the server may not have
counted yet: those made after that request, and those still unanswered when it was booked (over
several connections they can reach the server after it). The client cannot see when the server
counted, so no refill is assumed before the answer arrived: the level errs low, never high, which
costs a bounded number of tokens once and never a 429.
"""

from __future__ import annotations

from mapgpt_cli.llm.ratelimit_headers import LimitState

SECONDS_PER_MINUTE = 60.0


class Bucket:
    """`capacity` units, refilled at capacity per minute; starts full."""

    def __init__(self, capacity: float, now: float) -> None:
        self.capacity = float(capacity)
        self.level = float(capacity)
        self.updated = now

    @property
    def rate(self) -> float:
        """Units per second."""
        return self.capacity / SECONDS_PER_MINUTE

    def _refill(self, now: float) -> None:
        if now > self.updated:
            self.level = min(self.capacity, self.level + (now - self.updated) * self.rate)
            self.updated = now

    def wait_s(self, cost: float, now: float) -> float:
        """Seconds until `cost` fits (a cost above the capacity waits for a full bucket)."""
        self._refill(now)
        need = min(float(cost), self.capacity)
        return max(0.0, (need - self.level) / self.rate)

    def take(self, cost: float, now: float) -> None:
        self._refill(now)
        self.level -= float(cost)


class ServerBucket(Bucket):
    """A limit learned from the server's headers; `booked` counts every unit this client has sent."""

    def __init__(self, state: LimitState, now: float) -> None:
        super().__init__(state.limit, now)
        self.level = float(state.remaining)
        self.booked = 0.0

    def take(self, cost: float, now: float) -> None:
        super().take(cost, now)
        self.booked += float(cost)

    def observe(self, state: LimitState, *, booked_after: float, unanswered_before: float, now: float) -> None:
        """Adopt what the server reported for one request: `booked` was `booked_after` right after it, and
        `unanswered_before` units booked earlier were still in flight then."""
        self.capacity = float(state.limit)
        uncounted = max(0.0, self.booked - booked_after) + max(0.0, unanswered_before)
        self.level = min(self.capacity, float(state.remaining)) - uncounted
        self.updated = now
