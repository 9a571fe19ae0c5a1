"""Per-sender admission of received payloads: a token bucket for each neighbour.

    limits = SenderLimits(rate_per_s=1000.0, burst=2000, known={"uav1", "uav3"})
    if limits.admit("uav1", now):      # now: a monotonic clock (s), passed in
        queue(payload)
    else:
        count_it_and_drop()

A bucket holds up to ``burst`` tokens and refills at ``rate_per_s``; each payload takes one.
Known senders (the neighbours) get a bucket each, so a flooding neighbour spends only its own;
every other sender name shares one bucket, so names made up by a peer cannot grow the table.
With ``known=None`` (a monitor, which listens to any agent) the first ``max_senders`` names seen
get their own bucket and later ones share. Not thread-safe: the caller holds its lock.
"""

from __future__ import annotations

from collections.abc import Iterable


class TokenBucket:
    """``burst`` tokens, refilled at ``rate_per_s`` per second of ``now`` (s)."""

    def __init__(self, rate_per_s: float, burst: int) -> None:
        if not rate_per_s > 0 or burst < 1:
            raise ValueError(f"token bucket needs rate_per_s > 0 and burst >= 1, got "
                             f"{rate_per_s!r}, {burst!r}")
        self.rate_per_s = float(rate_per_s)
        self.burst = float(burst)
        self._tokens = float(burst)
        self._last: float | None = None

    def take(self, now: float) -> bool:
        """Take one token at ``now``; False (and nothing taken) when the bucket is empty."""
        if self._last is not None and now > self._last:
            self._tokens = min(self.burst, self._tokens + (now - self._last) * self.rate_per_s)
        if self._last is None or now > self._last:
            self._last = now  # a clock step back refills nothing
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True


class SenderLimits:
    """A ``TokenBucket`` per known sender and one shared by all others (see the module doc)."""

    OTHERS = ""  # the shared bucket's name: no valid agent id is empty

    def __init__(self, rate_per_s: float, burst: int, known: Iterable[str] | None = (),
                 max_senders: int = 256) -> None:
        self._rate_per_s, self._burst = rate_per_s, burst
        self._learn = known is None
        self._max_senders = max_senders
        self._buckets = {name: TokenBucket(rate_per_s, burst)
                         for name in (*(known or ()), self.OTHERS)}

    def admit(self, sender: str, now: float) -> bool:
        bucket = self._buckets.get(sender)
        if bucket is None:
            if self._learn and len(self._buckets) <= self._max_senders:
                bucket = self._buckets[sender] = TokenBucket(self._rate_per_s, self._burst)
            else:
                bucket = self._buckets[self.OTHERS]
        return bucket.take(now)
