"""Token buckets as providers keep them: a minute's worth of capacity, refilled continuously.

A `Bucket` is a limit the user named (--tpm, --rpm): it starts full and every request takes its
cost. A `ServerBucket` is a limit the server reports in its `x-ratelimit-*` headers: each answer
resets the level to what the server said was left when it admitted that request, refilled since,
less what this client has booked after it (requests the server had not yet counted).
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

    def observe(self, state: LimitState, *, sent_at: float, booked_after: float, now: float) -> None:
        """Adopt what the server reported for the request booked at `sent_at` (bookings then reached `booked_after`)."""
        self.capacity = float(state.limit)
        # The server counted its remainder when it admitted that request; since then it has refilled,
        # and the requests booked after it (in flight, or not yet counted) will still be charged.
        refilled = min(self.capacity, state.remaining + max(0.0, now - sent_at) * self.rate)
        self.level = refilled - max(0.0, self.booked - booked_after)
        self.updated = now
