"""Agreement between drones that see a vehicle at once (``skyrelay`` mode).

Where several views meet (a junction, a grid of drones), a vehicle stands in more than one
upstream overlap at a time, but its entry was decided against the offers of the moment it
began. Two neighbours may then give it two IDs, and every later handover of it counts as
wrong on some edge. So, while a track with an ID stands in the overlap of an upstream its ID
did not come from, it is checked against that upstream's offers once every
``agreement_interval_s``: the checks of a window are matched jointly to the upstream's
offers, as entries are (the same gates and costs), and decided once the upstream's
watermark passed their horizon, so the outcome is a function of data time only. An ID this
agent minted after asking an upstream is checked there too, against the offers that came
too late for that decision only; one minted while an upstream it asked was not heard (gone,
or given up on) is also checked once, as its entry was, when that upstream is heard again
(``minted``): wherever the vehicle drove meanwhile.

A matched offer with another ID wins by one rule every drone computes from data alone: the
earliest first sighting in an overlap (``Offer.t_first``; for this agent's own ID, the
``t_first`` of its own offer of it to that upstream where two neighbours feed each other,
so that both compare the same two numbers, else its first sighting here), ties by drone
order; never an ID another track here shows at the same time. The engine then gives the
winning ID to every local track that held the losing one, and publishes their offers
downstream again under it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import shapely

from handover.messages import Rename
from handover.offers import InboundOffer
from handover.params import HandoverParams
from handover.topology import Edge


@dataclass(frozen=True)
class IdOrigin:
    """Where this agent's copy of an ID came from: the first sighting it counts from, the
    upstream it was taken from (never checked against again), and for an ID minted after
    asking upstreams, those it had heard up to the decision's horizon (not one gone, or
    given up on: what they offer later came too late for it) and that horizon."""

    first_t: float
    source: str | None = None
    asked: tuple[str, ...] = ()
    horizon: float = -math.inf

    def weighed(self, upstream: str, offer: InboundOffer) -> bool:
        """Whether the decision that minted this ID already weighed ``offer``."""
        return upstream in self.asked and bool(offer.samples_until(self.horizon))


@dataclass
class Check:
    """One local track checked against one upstream's offers in one window; ``entry`` is
    the engine's record of the track's state then, as of an entry's."""

    local_id: int
    gid: str
    upstream: str
    entry: Any


class AgreementChecks:
    """One agent's checks and the origins of the IDs it holds."""

    def __init__(self, agent_id: str, edges: tuple[Edge, ...], params: HandoverParams
                 ) -> None:
        """``edges``: the agent's upstream edges; only a mode that ``agrees`` checks."""
        self._me = agent_id
        self._edges = edges
        # Where an upstream offers a vehicle: both views see it there.
        self._areas = [e.polygon.buffer(params.offer_margin_m) for e in edges]
        for area in self._areas:
            shapely.prepare(area)
        self._interval_s = params.agreement_interval_s if params.strategy.agrees else 0.0
        self._time_gate_s = params.time_gate_s
        self._pending: dict[tuple[float, int, str], list[Check]] = {}
        self._scheduled: set[tuple[int, str, int]] = set()  # (local_id, upstream, window)
        self._origins: dict[str, IdOrigin] = {}
        self._renames: list[Rename] = []  # received since the engine's last step
        # Per upstream, by horizon: checks of IDs minted while that upstream was not heard.
        self._late: dict[str, dict[float, list[Check]]] = {}
        self._late_for_s = params.ttl_max_s  # no offer lives longer: nothing late comes after

    def record(self, gid: str, origin: IdOrigin) -> None:
        """Where ``gid`` came from, the first time this agent gives it to a track."""
        self._origins.setdefault(gid, origin)

    def minted(self, gid: str, entry: Any, horizon: float, heard: Callable[[str], bool]
               ) -> None:
        """``gid`` was minted (or re-entered) for ``entry`` (a ``PendingEntry``) at
        ``horizon``. Weighed are the upstreams it asked that were ``heard`` up to then; one
        gone or given up on (a restart, a cut link) is checked once it is heard up to that
        horizon (``ready_late``), with the entry as it was: its late offers may still name
        the vehicle, wherever it drove meanwhile."""
        weighed = tuple(u for u in entry.upstreams if heard(u))
        self.record(gid, IdOrigin(entry.t, None, weighed, horizon))
        for upstream in entry.upstreams if self._interval_s > 0 else ():
            if upstream not in weighed:
                check = Check(entry.local_id, gid, upstream, replace(entry, upstreams=(upstream,)))
                self._late.setdefault(upstream, {}).setdefault(horizon, []).append(check)

    def ready_late(self, heard_until: Callable[[str, float], bool], now: float
                   ) -> list[tuple[float, str, list[Check]]]:
        """The late checks whose upstream is now heard up to their horizon, taken out in
        horizon order; those older than any offer lives are dropped. An upstream heard up to
        a horizon is heard up to every earlier one: each scan stops at its first unheard."""
        out = []
        for upstream, by_horizon in self._late.items():
            for horizon in sorted(by_horizon):
                if heard_until(upstream, horizon):
                    out.append((horizon, upstream, by_horizon.pop(horizon)))
                elif now > horizon + self._late_for_s:
                    del by_horizon[horizon]
                else:
                    break
        return sorted(out, key=lambda group: group[:2])

    def inside(self, xy: np.ndarray) -> list[list[bool]]:
        """Per ground point ``(N, 2)``, whether it lies in each upstream edge's overlap (one
        call per edge for the whole frame, not one per vehicle)."""
        if self._interval_s <= 0 or not self._areas or not len(xy):
            return [[]] * len(xy)
        return np.stack([shapely.contains_xy(a, xy[:, 0], xy[:, 1]) for a in self._areas],
                        axis=1).tolist()

    def due(self, local_id: int, gid: str | None, inside: list[bool], zone: str | None,
            now: float) -> list[str]:
        """The upstreams a track of ``gid`` in ``zone``, inside the overlaps ``inside`` says
        (``inside``'s row for it), is checked against now: it stands in their overlap, its ID
        did not come from them, and it has no check against them yet in ``now``'s window."""
        if self._interval_s <= 0 or gid is None:
            return []
        window, source = math.floor(now / self._interval_s), self._origins[gid].source
        return [e.source for e, within in zip(self._edges, inside)
                if within and zone in e.zones and e.source != source
                and (local_id, e.source, window) not in self._scheduled]

    def schedule(self, check: Check, now: float) -> None:
        window = math.floor(now / self._interval_s)
        self._scheduled.add((check.local_id, check.upstream, window))
        horizon = (window + 1) * self._interval_s + self._time_gate_s
        self._pending.setdefault((horizon, window, check.upstream), []).append(check)

    def ready(self, complete_until: Callable[[str, float], bool], now: float, force: bool,
              longest_wait_s: float) -> list[tuple[float, str, list[Check]]]:
        """The groups that may be decided now, in horizon order, taken out of the pending
        ones: their upstream is complete up to their horizon, or ``longest_wait_s`` passed,
        or ``force``. An upstream's later groups wait behind its first that may not."""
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

    def wins(self, check: Check, offer: InboundOffer,
             shown_since: Callable[[str, float], bool] = lambda gid, t: False,
             offered_back: float | None = None) -> bool:
        """Whether the matched ``offer`` replaces the ID ``check``'s track holds: it is
        another, no track here shows it since the check's time (``shown_since``: that
        track's vehicle, not this one), the minting decision did not weigh it, and it was
        sighted first (ties: the upstream earlier in drone order); if so, it is recorded as
        taken.

        ``offered_back``: when this agent first offered the check's ID to the upstream, if
        it did (two neighbours that feed each other). Then that is the ID's first sighting
        here, as the upstream counts it for its own check: both compare the same two offers'
        ``t_first``, so they agree which ID stays. Its origin's first sighting would not do:
        a vehicle standing in the overlap from the start had a track here long before it
        had a zone and an offer, and each drone kept its own ID for 30 s (UAVDT M0209)."""
        origin = self._origins[check.gid]
        first_t = origin.first_t if offered_back is None else offered_back
        if (offer.gid == check.gid or shown_since(offer.gid, check.entry.t)
                or origin.weighed(check.upstream, offer)
                or (offer.t_first, check.upstream) >= (first_t, self._me)):
            return False
        self._origins[offer.gid] = IdOrigin(offer.t_first, check.upstream)
        return True

    def received(self, rename: Rename) -> None:
        if rename.receiver == self._me:
            self._renames.append(rename)

    def take_renames(self, held: Callable[[], Collection[str]]) -> list[Rename]:
        """The renames received since the last call that this agent follows: of an ID it
        took from their sender, to one no track here holds or is parked with (``held``; it
        saw them as two vehicles). Each new ID is recorded as come from that sender."""
        renames, self._renames = self._renames, []
        followed: list[Rename] = []
        held_now = held() if renames else ()
        for r in renames:
            origin = self._origins.get(r.old_gid)
            if origin is not None and origin.source == r.sender and r.new_gid not in held_now:
                self._origins.setdefault(r.new_gid, IdOrigin(origin.first_t, r.sender))
                followed.append(r)
        return followed

    def prune(self, held: Callable[[], Collection[str]], tracks: int) -> None:
        """Forget the origins of IDs no track holds any more, once they outnumber the
        ``tracks`` held (bounded state; ``held`` lists the IDs still held)."""
        if len(self._origins) > 2 * tracks + 1000:
            still = set(held())
            self._origins = {g: o for g, o in self._origins.items() if g in still}
