"""A neighbour's clock offset, NTP-style, and messages moved onto this agent's clock.

Without GPS time, each agent stamps its data with its own clock, and neighbours' clocks differ
by up to a few hundred milliseconds. A probe asks the neighbour's clock: sent at ``t1`` (ours),
answered at ``t2`` (theirs), back at ``t3`` (ours). If the way there and back take equally
long, ``t2 - (t1 + t3) / 2`` is their clock minus ours; the error is at most half the round
trip, so the estimate keeps the sample with the smallest round trip among the last
``window`` (a probe delayed by a busy peer or a queue is worth less).

    estimator = OffsetEstimator()
    estimator.add(t1, t2, t3)
    offer = to_local_time(offer, estimator.offset_s)   # the neighbour's times, on our clock
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace

from handover.messages import ResyncFloor, WireMessage
from protocol.registry import MESSAGES, MessageRegistry

DEFAULT_WINDOW = 16  # probes kept: a minute of them at one probe every few seconds


class OffsetEstimator:
    """Min-round-trip estimate of a neighbour's clock minus ours (s), from the last probes."""

    def __init__(self, window: int = DEFAULT_WINDOW) -> None:
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"offset window must be a positive integer, got {window!r}")
        self._samples: deque[tuple[float, float]] = deque(maxlen=window)  # (rtt, offset)
        self.rejected = 0

    def add(self, t_sent: float, t_peer: float, t_back: float) -> None:
        """One probe: sent at ``t_sent`` and back at ``t_back`` (ours), answered at ``t_peer``
        (theirs). A probe that is not finite or comes back before it left is counted and
        dropped."""
        rtt = t_back - t_sent
        if not (math.isfinite(t_sent) and math.isfinite(t_peer) and math.isfinite(t_back)
                and rtt >= 0):
            self.rejected += 1
            return
        self._samples.append((rtt, t_peer - 0.5 * (t_sent + t_back)))

    @property
    def samples(self) -> int:
        return len(self._samples)

    @property
    def offset_s(self) -> float:
        """Their clock minus ours (s); 0 before the first probe."""
        return min(self._samples)[1] if self._samples else 0.0

    @property
    def error_bound_s(self) -> float:
        """Half the best round trip (s): the estimate is off by at most this; inf before any."""
        return 0.5 * min(self._samples)[0] if self._samples else math.inf


def to_local_time(msg: WireMessage | ResyncFloor, offset_s: float,
                  registry: MessageRegistry = MESSAGES) -> WireMessage | ResyncFloor:
    """``msg`` (stamped on a clock ``offset_s`` ahead of ours) with its data times (its row's
    ``data_times``: a time, an optional one, or a time per receiver) on our clock."""
    if offset_s == 0.0:
        return msg
    kind = registry.kind_of(msg)
    if kind is None:
        raise ValueError(f"not a wire message: {msg!r}")
    return replace(msg, **{name: _shifted(getattr(msg, name), offset_s)
                           for name in kind.data_times})


def _shifted(value: float | dict[str, float] | None, offset_s: float):
    if value is None:
        return None
    if isinstance(value, dict):
        return {key: t - offset_s for key, t in value.items()}
    return value - offset_s
