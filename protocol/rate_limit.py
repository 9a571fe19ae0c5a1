"""Per-sender admission of received payloads: a token bucket for each neighbour.

    limits = SenderLimits(rate_per_s=1000.0, burst=2000, known={"uav1", "uav3"},
                          bytes_per_s=262_144.0, burst_bytes=131_072)
    if limits.admit("uav1", now, len(payload)):   # now: a monotonic clock (s), passed in
        queue(payload)
    else:
        count_it_and_drop()

A bucket holds up to ``burst`` tokens and refills at ``rate_per_s``. Each sender has two: one
token per payload, and one per byte, because decoding costs about its size (a 60 KB update
of 900 tracks takes milliseconds), so a count alone would let a few large payloads a step
hold the loop. A payload is admitted when both buckets have room, and then takes from both.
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

    def take(self, now: float, amount: float = 1.0) -> bool:
        """Take ``amount`` tokens at ``now``; False (and nothing taken) if there are fewer."""
        if not self.has(now, amount):
            return False
        self._tokens -= amount
        return True

    def has(self, now: float, amount: float) -> bool:
        """Refill up to ``now``; whether ``amount`` tokens are there."""
        if self._last is not None and now > self._last:
            self._tokens = min(self.burst, self._tokens + (now - self._last) * self.rate_per_s)
        if self._last is None or now > self._last:
            self._last = now  # a clock step back refills nothing
        return self._tokens >= amount


class SenderLimits:
    """A ``TokenBucket`` per known sender and one shared by all others (see the module doc)."""

    OTHERS = ""  # the shared bucket's name: no valid agent id is empty

    def __init__(self, rate_per_s: float, burst: int, known: Iterable[str] | None = (), *,
                 bytes_per_s: float = float("inf"), burst_bytes: int = 2**62,
                 max_senders: int = 256) -> None:
        self._rates = (rate_per_s, burst, bytes_per_s, burst_bytes)
        TokenBucket(rate_per_s, burst), TokenBucket(bytes_per_s, burst_bytes)  # checked here
        self._learn = known is None
        self._max_senders = max_senders
        self._buckets = {name: self._pair() for name in (*(known or ()), self.OTHERS)}

    def _pair(self) -> tuple[TokenBucket, TokenBucket]:
        rate, burst, byte_rate, byte_burst = self._rates
        return TokenBucket(rate, burst), TokenBucket(byte_rate, byte_burst)

    def admit(self, sender: str, now: float, size: int = 0) -> bool:
        """Whether a payload of ``size`` bytes from ``sender`` fits its budgets (and take it)."""
        pair = self._buckets.get(sender)
        if pair is None:
            if self._learn and len(self._buckets) <= self._max_senders:
                pair = self._buckets[sender] = self._pair()
            else:
                pair = self._buckets[self.OTHERS]
        count, volume = pair
        if not (count.has(now, 1.0) and volume.has(now, size)):
            return False
        return count.take(now) and volume.take(now, size)
