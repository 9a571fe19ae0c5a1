"""Both ends of an edge buffer: what an agent offers downstream, its copy of what upstream offered.

An offer is a vehicle's global ID plus samples of its state while it was in the overlap. The
upstream agent samples in data time (the first sighting, then every ``refresh_interval_s``),
and publishes the samples once the vehicle's global ID is known, so what the downstream agent
receives does not depend on when anything was decided.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from handover.messages import Offer, Watermark
from handover.offer_table import OfferTable

if TYPE_CHECKING:  # the road map's module imports none of this one's users
    from handover.road_network import RoadMap


@dataclass(frozen=True)
class OfferSample:
    """The offered vehicle's state at time ``t`` (road frame, m/s, radians); received, it
    counts only for horizons after ``published_after`` (``Offer.published_after``). Taken,
    ``own_frame`` is the taker's own pose correction then (``Offer.own_yaw`` and
    ``own_lateral``; None: none)."""

    t: float
    s: float
    y_rel: float
    speed: float
    heading: float
    published_after: float = -math.inf
    own_frame: tuple[float, float] | None = None


@dataclass
class OutgoingOffer:
    """One local track of this agent inside the overlap of one downstream edge."""

    target: str
    zone: str
    t_first: float
    samples: deque[OfferSample]
    gid: str | None = None
    sent: int = 0  # samples already published
    claimed: bool = False
    refresh_until: float = math.inf  # once claimed: refreshed no later than this (data s)
    hold_until: float = math.inf  # while its ID is unknown, it holds the watermark till then

    @property
    def last_t(self) -> float:
        return self.samples[-1].t

    def unsent(self) -> list[OfferSample]:
        return list(self.samples)[self.sent :]


@dataclass
class InboundOffer:
    """This agent's copy of one upstream offer: the samples received so far, sorted by time."""

    gid: str
    zone: str
    t_first: float
    samples: list[OfferSample] = field(default_factory=list)

    def add(self, sample: OfferSample, max_samples: int) -> tuple[bool, int]:
        """Keep ``sample`` unless it is a duplicate; the oldest beyond ``max_samples`` go.
        Returns whether ``sample`` stayed, and how many of the samples held before went."""
        if any(existing.t == sample.t for existing in self.samples):
            return False, 0  # a duplicate delivery
        self.samples.append(sample)
        self.samples.sort(key=lambda item: item.t)
        excess = max(0, len(self.samples) - max_samples)
        kept = sample.t >= self.samples[excess].t
        del self.samples[:excess]
        return kept, excess - (not kept)

    def samples_until(self, horizon: float) -> list[OfferSample]:
        return [item for item in self.samples
                if item.t <= horizon and item.published_after < horizon]


class UpstreamView:
    """What this agent knows of one upstream neighbour: its offers, watermark and liveliness.

    Sequence numbers make the watermark safe under reordering: the upstream is complete up to
    its watermark once every offer it numbered up to then has arrived, or is known never to
    come (a resync's floor: claimed or expired before this view began, as after a restart).
    The numbers only account for completeness; a repeated sample is dropped by its time
    (``InboundOffer.add``), so an offer under a floor is still taken whenever it comes.
    """

    def __init__(self, name: str, me: str, max_offers: int, max_samples: int,
                 roads: RoadMap | None = None) -> None:
        """``roads``: to carry a sample into its offer's zone's frame where the upstream sent
        it under another zone (one ID offered by two of its local tracks, one continuing
        the other after a turn: each offers in its own zone's frame)."""
        self.name = name
        self._roads = roads
        self._me = me
        self._max_offers = max_offers
        self._max_samples = max_samples
        self.offers: dict[str, InboundOffer] = {}  # insertion order is arrival of first sample
        self.table = OfferTable()  # the same offers as columns
        self._oldest_last_t = math.inf  # a lower bound on the offers' last sample times
        self._oldest_claim = math.inf  # a lower bound on the times in _claimed
        self._claimed: dict[str, float] = {}  # gids this agent took, with the time it took them
        # ... and until when their samples count for the alignments (``claimed_samples_s``)
        self.taken_at: dict[str, float] = {}
        self._contiguous_seq = 0
        self._seen_above: set[int] = set()
        self.watermark_t = -math.inf
        self._watermark_seq = 0
        self.alive: bool | None = None  # None until liveliness says otherwise
        self.offers_lost = 0  # sequence numbers given up on

    def ingest_offer(self, offer: Offer) -> None:
        if offer.seq > self._contiguous_seq:
            if offer.seq in self._seen_above:
                return  # duplicate
            self._seen_above.add(offer.seq)
            self._advance()
        if offer.gid in self._claimed:
            return  # a late refresh of a vehicle already taken
        entry = self.offers.get(offer.gid)
        if entry is None:
            if len(self.offers) >= self._max_offers:
                self._drop(next(iter(self.offers)))  # bounded: the oldest goes
            entry = self.offers[offer.gid] = InboundOffer(offer.gid, offer.zone, offer.t_first)
            self.table.add_offer(entry)
        after = -math.inf if offer.published_after is None else offer.published_after
        s, y_rel = offer.s, offer.y_rel
        if self._roads is not None and offer.zone != entry.zone:
            s, y_rel = self._roads.in_zone_frame(entry.zone, self._roads.segment_index(
                offer.zone), s, y_rel)
        sample = OfferSample(offer.t, s, y_rel, offer.speed, offer.heading, after)
        kept, dropped = entry.add(sample, self._max_samples)
        if dropped:
            self.table.drop_samples_before(offer.gid, entry.samples[0].t, dropped)
        if kept:
            self.table.add_sample(offer.gid, sample)
            self._oldest_last_t = min(self._oldest_last_t, entry.samples[-1].t)

    def _drop(self, gid: str) -> None:
        del self.offers[gid]
        self.table.remove(gid)

    def ingest_watermark(self, watermark: Watermark) -> None:
        t = watermark.t_for(self._me)
        if t >= self.watermark_t:
            self.watermark_t = t
            self._watermark_seq = max(self._watermark_seq, watermark.last_seq.get(self._me, 0))

    def ingest_floor(self, seq: int) -> None:
        """The upstream's resync answer held every offer it numbered up to ``seq`` that it
        still had: stop waiting for the others (they are not lost, they were not coming)."""
        if seq > self._contiguous_seq:
            self._contiguous_seq = seq
            self._seen_above = {s for s in self._seen_above if s > seq}
            self._advance()

    def _advance(self) -> None:
        while self._contiguous_seq + 1 in self._seen_above:
            self._contiguous_seq += 1
            self._seen_above.discard(self._contiguous_seq)

    def complete_until(self, horizon: float) -> bool:
        """True once every offer with a first sighting up to ``horizon`` is known to be here,
        or the upstream is gone (nothing more will come)."""
        return self.alive is False or self.heard_until(horizon)

    def heard_until(self, horizon: float) -> bool:
        """Whether every offer with a first sighting up to ``horizon`` did come."""
        return self.watermark_t >= horizon and self._contiguous_seq >= self._watermark_seq

    def give_up_missing(self) -> None:
        """Stop waiting for numbered offers that never came (lost on the network)."""
        if self._contiguous_seq < self._watermark_seq:
            missing = self._watermark_seq - self._contiguous_seq
            arrived = sum(1 for s in self._seen_above if s <= self._watermark_seq)
            self.offers_lost += missing - arrived
            self._seen_above = {s for s in self._seen_above if s > self._watermark_seq}
            self._contiguous_seq = self._watermark_seq

    def take(self, gid: str, now: float, counted_until: float = math.inf) -> None:
        """This agent took ``gid`` at ``now``; its samples count for the alignments until
        ``counted_until`` (data s)."""
        if gid in self.offers:
            self._drop(gid)
        self._claimed[gid] = now
        self.taken_at[gid] = min(counted_until, self.taken_at.get(gid, math.inf))
        self._oldest_claim = min(self._oldest_claim, now)

    def prune(self, now: float, keep_s: float) -> None:
        """Forget offers and claims no entry can use any more (bounded state). The lower
        bounds spare the scans while nothing can be that old: most steps prune nothing."""
        if now - self._oldest_last_t > keep_s:
            for gid in [g for g, o in self.offers.items() if now - o.samples[-1].t > keep_s]:
                self._drop(gid)
            self._oldest_last_t = min((o.samples[-1].t for o in self.offers.values()),
                                      default=math.inf)
        if now - self._oldest_claim > keep_s:
            for gid in [g for g, t in self._claimed.items() if now - t > keep_s]:
                del self._claimed[gid]
                self.taken_at.pop(gid, None)
            self._oldest_claim = min(self._claimed.values(), default=math.inf)
