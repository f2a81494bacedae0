"""Token buckets as providers keep them: a minute's worth of capacity, refilled continuously.

A `Bucket` is a limit the user named (--tpm, --rpm): it starts full and every request takes its
cost. A `ServerBucket` is a limit the server reports in its `x-ratelimit-*` headers: each answer
resets the level to what the server said was left, less every booking the server may not have
counted yet: those made after that request, and those still unanswered when it was booked (over
several connections they can reach the server after it). The client cannot see when the server
counted, so no refill is assumed before the answer arrived: the level errs low, never high, which
costs a bounded number of tokens once and never a 429. A `LearnedPace` is a limit the server
never states: it sends only 429s, and the pace is learnt from when it refused.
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


# A server that sends no headers states no limit: the pace below is learnt from its 429s.
PACE_MARGIN = 0.05  # pace this far below the rate the server was measured to accept
PACE_DECREASE = 0.9  # each later congestion event slows the pace at least this much...
PACE_FLOOR = 0.5  # ...and at most this much, however little the window accepted
PACE_INCREASE = 0.03  # probe up by this share of the pace, and by that much more each time...
PACE_INCREASE_EVERY_S = 10.0  # ...after this long without a 429 while the pace held requests back
PACE_WINDOW_S = 300.0  # measure over refusals this recent (a limit may change), the longest such window
PACE_RESOLUTION_S = 1e-6


class LearnedPace:
    """A token rate learnt from a server's 429s alone, for servers that send no `x-ratelimit-*` headers.

    At any two refusals the server's bucket was (all but) empty, so the tokens it accepted in
    between, over the time between, is its rate, whatever the bucket's size, within one request's
    cost over that time; the longest recent window is the most exact. The pace starts at the first
    window that accepted anything, is measured again (and slowed) at every later congestion event,
    and probes up slowly while no 429 comes. Until then it holds nothing back.
    """

    def __init__(self) -> None:
        self.bucket: Bucket | None = None  # a minute's worth at the pace, once there is one
        self.events = 0
        self._refusals: list[tuple[int, float]] = []  # congestion events: booking number, when it was sent
        self._booked: dict[int, float] = {}  # booking number -> tokens, since the oldest of those
        self._changed_at = 0.0
        self._held = False
        self._probes = 0  # increases since the pace was last measured

    @property
    def rate(self) -> float | None:
        """Tokens per second it paces at, or None while it has learnt nothing."""
        return self.bucket.rate if self.bucket is not None else None

    def wait_s(self, cost: float, now: float) -> float:
        """Seconds until `cost` fits the pace (0 while there is none)."""
        if self.bucket is None:
            return 0.0
        wait = self.bucket.wait_s(cost, now)
        if wait < PACE_RESOLUTION_S:
            return 0.0  # a rounding error of the refill, not worth a turn of the event loop
        self._held = True
        return wait

    def take(self, number: int, cost: float, now: float) -> None:
        """Book booking `number` of `cost` tokens, sent now."""
        if self._refusals:
            self._booked[number] = float(cost)
        if self.bucket is None:
            return
        if now - self._changed_at >= PACE_INCREASE_EVERY_S:
            if self._held:
                # Probe up only while the pace is what holds the run back, not while it is idle,
                # and faster the longer no 429 came: a short window may have measured it low.
                self._probes += 1
                self._set_rate(self.bucket.rate * (1.0 + PACE_INCREASE * self._probes), now, keep_level=True)
            self._changed_at, self._held = now, False
        self.bucket.take(cost, now)

    def refused(self, number: int) -> None:
        """Booking `number` was answered 429: the server did not accept its tokens."""
        self._booked.pop(number, None)

    def congested(self, number: int, sent_at: float, now: float) -> None:
        """Booking `number`, sent at `sent_at`, drew the first 429 of a congestion event."""
        self.events += 1
        recent = [r for r in self._refusals if r[1] >= sent_at - PACE_WINDOW_S and r[1] < sent_at]
        first = recent[0] if recent else (self._refusals[-1] if self._refusals else None)
        self._refusals = [*recent, (number, sent_at)] if recent else [(number, sent_at)]
        if first is None:
            return
        accepted = sum(cost for n, cost in self._booked.items() if first[0] < n < number)
        oldest = self._refusals[0][0]
        self._booked = {n: cost for n, cost in self._booked.items() if n > oldest}
        if accepted <= 0:
            return
        measured = accepted / (sent_at - first[1]) * (1.0 - PACE_MARGIN)
        if self.bucket is not None:
            rate = self.bucket.rate
            measured = min(rate * PACE_DECREASE, max(measured, rate * PACE_FLOOR))
        self._probes = 0
        self._set_rate(measured, now, keep_level=False)

    def _set_rate(self, rate: float, now: float, *, keep_level: bool) -> None:
        level = 0.0
        if self.bucket is not None and keep_level:
            self.bucket.take(0.0, now)  # refilled to now
            level = self.bucket.level
        # After a refusal the server's bucket is empty: so is this one, and it refills at the pace.
        self.bucket = Bucket(rate * SECONDS_PER_MINUTE, now)
        self.bucket.level = min(level, self.bucket.capacity)
        self._changed_at, self._held = now, False
