"""Agreement between drones that see a vehicle at once (``skyrelay`` mode).

Where several views meet (a junction, a grid of drones), a vehicle stands in more than one
upstream overlap at a time, but its entry asked only the upstreams of the spot where its
track began. Two neighbours may then give it two IDs, and every later handover of it counts
as wrong on some edge. So, while a track with an ID stands in the overlap of an upstream its
ID did not come from (nor was asked for, if it was minted), it is checked against that
upstream's offers once every ``agreement_interval_s``: the checks of a window are matched
jointly to the upstream's offers, as entries are (the same gates and costs), and decided
once the upstream's watermark passed their horizon, so the outcome is a function of data
time only.

A matched offer with another ID wins by one rule every drone computes from data alone:
the earliest first sighting in an overlap (``Offer.t_first``; for an ID this agent minted,
its track's first sighting), ties by drone order. The losing ID is replaced on every local
track of this agent that holds it, and its offers downstream are published again under the
winning one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import shapely

from handover.topology import Edge


@dataclass(frozen=True)
class IdOrigin:
    """Where this agent's copy of an ID came from: the first sighting it counts from, the
    upstream it was taken from (never checked against again), and for an ID minted after
    asking upstreams, those and the decision's horizon: their offers visible by then were
    weighed once, and only those that came later count."""

    first_t: float
    source: str | None = None
    asked: tuple[str, ...] = ()
    horizon: float = -math.inf

    def weighed(self, upstream: str, offer) -> bool:
        """Whether the decision that minted this ID already weighed ``offer`` of
        ``upstream`` (an ``InboundOffer``)."""
        return upstream in self.asked and bool(offer.samples_until(self.horizon))


@dataclass
class Check:
    """One local track checked against one upstream's offers in one window; ``entry`` is
    the engine's record of the track's state then (an entry's)."""

    local_id: int
    gid: str
    upstream: str
    entry: Any


def wins(offer_first_t: float, upstream: str, origin: IdOrigin, me: str) -> bool:
    """Whether an upstream's ID, first sighted at ``offer_first_t``, replaces this agent's
    (``origin``): the earliest first sighting wins, ties by drone order."""
    return (offer_first_t, upstream) < (origin.first_t, me)


class AgreementChecks:
    """The pending checks of one agent, grouped by (horizon, window, upstream)."""

    def __init__(self, edges: tuple[Edge, ...], interval_s: float, time_gate_s: float,
                 margin_m: float) -> None:
        """``edges``: this agent's upstream edges; ``margin_m``: how far outside an overlap
        its upstream still offers a vehicle (``offer_margin_m``)."""
        self._edges = edges
        # Where the upstream offers the vehicle: both views see it there.
        self._areas = [e.polygon.buffer(margin_m) for e in edges]
        for area in self._areas:
            shapely.prepare(area)
        self._interval_s = interval_s
        self._time_gate_s = time_gate_s
        self._pending: dict[tuple[float, int, str], list[Check]] = {}
        self._scheduled: set[tuple[int, str, int]] = set()  # (local_id, upstream, window)

    @property
    def enabled(self) -> bool:
        return self._interval_s > 0

    def due(self, local_id: int, x: float, y: float, zone: str | None, origin: IdOrigin,
            now: float) -> list[str]:
        """The upstreams a track at ``(x, y)`` in ``zone`` is to be checked against now: it
        stands in their overlap, its ID did not come from them, and it has no check against
        them yet in ``now``'s window."""
        window = math.floor(now / self._interval_s)
        return [e.source for e, area in zip(self._edges, self._areas)
                if zone in e.zones and e.source != origin.source
                and (local_id, e.source, window) not in self._scheduled
                and shapely.contains_xy(area, x, y)]

    def schedule(self, check: Check, now: float) -> None:
        window = math.floor(now / self._interval_s)
        self._scheduled.add((check.local_id, check.upstream, window))
        horizon = (window + 1) * self._interval_s + self._time_gate_s
        self._pending.setdefault((horizon, window, check.upstream), []).append(check)

    def ready(self, complete_until, now: float, force: bool, longest_wait_s: float
              ) -> list[tuple[float, str, list[Check]]]:
        """The groups that may be decided now, in horizon order, taken out of the pending
        ones: their upstream is complete up to their horizon (``complete_until(upstream,
        horizon)``), or ``longest_wait_s`` passed, or ``force``. An upstream's later
        groups wait behind its first that may not (horizon order per upstream)."""
        out, blocked = [], set()
        for key in sorted(self._pending):
            horizon, window, upstream = key
            if upstream in blocked:
                continue
            if not (force or now >= horizon + longest_wait_s
                    or complete_until(upstream, horizon)):
                blocked.add(upstream)
                continue
            checks = self._pending.pop(key)
            self._scheduled -= {(c.local_id, upstream, window) for c in checks}
            out.append((horizon, upstream, checks))
        return out
