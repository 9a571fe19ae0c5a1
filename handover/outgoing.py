"""This agent's side of its downstream edges: the vehicles it offers, and its watermark."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Container, Mapping
from dataclasses import dataclass, field, replace

import numpy as np
import shapely

from handover.messages import Offer, Watermark, WireMessage
from handover.offers import OfferSample, OutgoingOffer
from handover.params import HandoverParams
from handover.road_network import RoadMap
from handover.topology import Edge


@dataclass(frozen=True)
class OutgoingState:
    """What the outgoing side must survive a restart with: the last sequence number used per
    downstream neighbour (a neighbour never takes a new offer for a duplicate), and every
    sample of the offers still pending (published, neither claimed nor expired)."""

    last_seq: Mapping[str, int] = field(default_factory=dict)
    offers: tuple[Offer, ...] = ()


class OutgoingBuffers:
    """One buffer per downstream edge, keyed by local track: the upstream agent owns its offers.

    Offers restored from a previous run (``OutgoingState``) are keyed by their global ID
    instead, as their local tracks are gone; they expire and are claimed like the others.
    Every offer that stops being pending (claimed, or expired) is reported once by
    ``take_retired``, which is all the agent's journal needs to know."""

    def __init__(self, agent_id: str, edges: tuple[Edge, ...], params: HandoverParams,
                 restored: OutgoingState | None = None, roads: RoadMap | None = None) -> None:
        """``roads``: to carry a sample taken on another road into its offer's zone's frame
        (a vehicle that turned in the overlap); without them every sample is taken as is."""
        self._agent = agent_id
        self._roads = roads
        self._edges = edges
        self._params = params
        # Calibrated overlaps are approximate: offer a little before the polygon.
        self._areas = [e.polygon.buffer(params.offer_margin_m) for e in edges]
        for area in self._areas:
            shapely.prepare(area)
        # (local_id, target), or (gid, target) for a restored offer
        self._offers: dict[tuple[int | str, str], OutgoingOffer] = {}
        self._by_gid: dict[tuple[str, str], tuple[int | str, str]] = {}  # (target, gid)
        restored = restored or OutgoingState()
        self._next_seq = {edge.target: restored.last_seq.get(edge.target, 0) for edge in edges}
        self._announced: dict[str, float] = {}  # the last watermark published, per target
        self._retired: list[tuple[str, str]] = []  # (target, gid) no longer pending
        for offer in restored.offers:
            self._restore(offer)

    def _restore(self, offer: Offer) -> None:
        if offer.receiver not in self._next_seq:  # an edge the swarm file no longer has
            self._retired.append((offer.receiver, offer.gid))
            return
        sample = OfferSample(offer.t, offer.s, offer.y_rel, offer.speed, offer.heading,
                             own_frame=offer.own_frame)
        key = (offer.gid, offer.receiver)
        known = self._offers.get(key)
        if known is None:
            samples = deque([sample], maxlen=self._params.max_samples_per_offer)
            self._offers[key] = OutgoingOffer(offer.receiver, offer.zone, offer.t_first, samples,
                                              offer.gid, sent=1)
            self._by_gid[offer.receiver, offer.gid] = key
        else:
            known.samples.append(sample)
            known.sent = len(known.samples)

    def inside(self, xy: np.ndarray) -> list[np.ndarray]:
        """Per edge, which ground points ``(N, 2)`` lie in its offer area."""
        return [shapely.contains_xy(area, xy[:, 0], xy[:, 1]) for area in self._areas]

    def sample(self, local_id: int, gid: str | None, zone: str | None, sample: OfferSample,
               inside: list[bool], first_seen: float, segment: int = 0,
               entered_from: tuple[str, ...] = ()) -> None:
        """Record the track's state for each downstream overlap it is in (``inside``, per edge):
        the first sighting, then one sample per ``refresh_interval_s``, or per
        ``refresh_distance_m`` driven if sooner (``skyrelay`` mode).
        ``first_seen``: when this agent first saw the track (data s), which bounds how long
        it may hold the watermark back without its ID; ``segment``: the road the sample's
        ``s`` and ``y_rel`` are measured on; ``entered_from``: the upstreams the track's ID
        may come from. Towards those it never holds the watermark: where two neighbours feed
        each other (a grid), each would otherwise wait for the other's ID of a vehicle both
        first saw at once."""
        p = self._params
        for edge, in_area in zip(self._edges, inside):
            key = (local_id, edge.target)
            offer = self._offers.get(key)
            if offer is None:
                if zone in edge.zones and in_area:
                    samples = deque([sample], maxlen=p.max_samples_per_offer)
                    hold = -math.inf if edge.target in entered_from else first_seen + p.max_hold_s
                    self._offers[key] = OutgoingOffer(edge.target, zone, sample.t, samples, gid,
                                                      hold_until=hold)
                    if gid is not None:
                        self._by_gid[edge.target, gid] = key
                continue
            elapsed = sample.t - offer.last_t
            due = (elapsed >= p.refresh_interval_s
                   or 0.0 < elapsed and sample.speed * elapsed >= p.refresh_distance_m)
            if p.refreshes and due and in_area and sample.t <= offer.refresh_until:
                offer.samples.append(self._in_frame_of(offer.zone, sample, segment))

    def _in_frame_of(self, zone: str, sample: OfferSample, segment: int) -> OfferSample:
        """``sample`` (measured on road ``segment``) in the frame of ``zone``'s road."""
        if self._roads is None or self._roads.segment_index(zone) == segment:
            return sample
        s, y_rel = self._roads.in_zone_frame(zone, segment, sample.s, sample.y_rel)
        return replace(sample, s=s, y_rel=y_rel)

    def set_gid(self, local_id: int, gid: str) -> None:
        for edge in self._edges:
            key = (local_id, edge.target)
            if key in self._offers:
                offer = self._offers[key]
                # A track whose ID changed (a continued track came back) offers under the new
                # one: what went out under the old one is pending no more (the journal).
                if offer.gid not in (None, gid) and offer.sent and not offer.claimed:
                    self._retired.append((edge.target, offer.gid))
                self._unindex(edge.target, offer.gid, key)
                offer.gid = gid
                self._by_gid[edge.target, gid] = key

    def _unindex(self, target: str, gid: str | None, key: tuple[int | str, str]) -> None:
        """Forget that ``gid`` names offer ``key`` to ``target``, where it still does: two
        tracks may have offered one ID (a continued track, a rename), and a claim must find
        the live one, never one dropped or renamed since."""
        if gid is not None and self._by_gid.get((target, gid)) == key:
            del self._by_gid[target, gid]

    def first_offered(self, gid: str, target: str) -> float | None:
        """When this agent first offered ``gid`` to ``target`` (the earliest ``t_first`` of
        its offers there under that ID: what ``target`` holds as the offer's), or None."""
        return min((o.t_first for o in self._offers.values()
                    if o.target == target and o.gid == gid), default=None)

    def republish(self, local_id: int) -> None:
        """The track's ID changed (``handover/agreement.py``): publish its offers again
        under it, and refresh them even where a downstream took the old one."""
        for edge in self._edges:
            offer = self._offers.get((local_id, edge.target))
            if offer is not None:
                offer.sent, offer.claimed, offer.refresh_until = 0, False, math.inf

    def claim(self, claimant: str, gid: str, entry_t: float) -> bool:
        """``claimant`` took ``gid`` for its entry at ``entry_t``: refresh it only until
        ``claimed_samples_s`` past that (idempotent). False if never offered."""
        key = self._by_gid.get((claimant, gid))
        if key is None:
            return False
        offer = self._offers[key]
        if not offer.claimed:
            offer.claimed = True
            offer.refresh_until = entry_t + self._params.claimed_samples_s
            self._retired.append((claimant, gid))
        return True

    def take_retired(self) -> list[tuple[str, str]]:
        """``(target, gid)`` of every offer claimed or expired since the last call."""
        retired, self._retired = self._retired, []
        return retired

    def publish(self, now: float) -> list[WireMessage]:
        """Every unsent sample of a vehicle whose ID is known, then the watermark.

        The watermark stays just below the first sighting of any vehicle still waiting for
        its ID, so a downstream agent never decides without that vehicle's offer; but only
        until ``max_hold_s`` after this agent first saw the vehicle (a function of its own
        data, so the same whatever the network does): then it goes on, and the vehicle's
        samples, once its ID is known, carry the watermark they came after
        (``Offer.published_after``).
        """
        outbox: list[WireMessage] = []
        held_back = {edge.target: math.inf for edge in self._edges}
        for offer in self._offers.values():
            if offer.gid is None:
                if now <= offer.hold_until:
                    held_back[offer.target] = min(held_back[offer.target], offer.t_first)
                continue
            for s in offer.unsent():
                self._next_seq[offer.target] += 1
                own_yaw, own_lateral = s.own_frame or (None, None)
                outbox.append(Offer(self._agent, offer.target, self._next_seq[offer.target],
                                    offer.gid, offer.zone, offer.t_first, s.t, s.s, s.y_rel,
                                    s.speed, s.heading, self._announced.get(offer.target),
                                    own_yaw, own_lateral))
            offer.sent = len(offer.samples)
        if self._edges:
            per_target = {target: now if math.isinf(t) else min(now, math.nextafter(t, -math.inf))
                          for target, t in held_back.items()}
            self._announced = per_target
            outbox.append(Watermark(self._agent, min(per_target.values()),
                                    dict(self._next_seq), per_target))
        return outbox

    def prune(self, now: float, live_tracks: Container[int]) -> None:
        """Drop expired offers, and claimed ones whose track is gone (bounded state)."""
        forget = self._params.track_forget_s
        for key, offer in list(self._offers.items()):
            expired = now - offer.last_t > self._params.ttl_s(offer.samples[-1].speed) + forget
            if offer.gid is not None and (expired or offer.claimed and key[0] not in live_tracks):
                del self._offers[key]
                self._unindex(offer.target, offer.gid, key)
                if not offer.claimed:
                    self._retired.append((offer.target, offer.gid))
