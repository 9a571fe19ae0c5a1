"""The per-agent handover engine: ``step(observations, inbox, now) -> outbox``.

One engine runs per drone. It owns the outgoing buffers of the agent's downstream edges and a
copy of each upstream buffer. It has no I/O, no clock and no randomness: the same inputs in the
same order give the same outputs, so the same object runs in the agent process, in the
in-process simulator and in unit tests.

Determinism under network delay rests on three rules:
- offers carry samples taken in data time, published once the vehicle's ID is known;
- an entry is decided only once every upstream's watermark has passed its horizon (entry
  window end + ``first_horizon_s``, skyrelay mode, or ``time_gate_s``) and every numbered
  offer up to that watermark has arrived (or lies under a resync's ``ResyncFloor``), or the
  upstream is gone, or ``max_hold_s + max_wait_s`` has passed (the network's bound,
  ``max_wait_s``, past the longest an upstream's watermark waits for a vehicle's ID,
  ``max_hold_s``);
- entry groups (a joint window, first or second stage) are decided in order of their
  horizon, against samples up to that horizon; an entry with no candidate at the first
  stage waits for a second, speed-dependent horizon (a slow vehicle, a misaligned overlap).
Minted IDs come from the local track ID (``uav2-17``), not a counter: no decision order shows
in them. A local track that breaks and restarts where the old one should be keeps the old ID,
and so does one where an ID was lost standing or journaled before a restart
(``handover/identity.py``, which keeps the engine's record of its local tracks).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np
import shapely

from handover.agreement import AgreementChecks, Check, IdOrigin
from handover.alignment import Offset
from handover.identity import IdentityPolicy, LastSeen
from handover.matching import CandidatePool, Match, assign
from handover.messages import (MAX_SPEED_MPS, Claim, InboxItem, Offer, PeerState, Rename,
                               ResyncFloor, Watermark, WireMessage)
from handover.offers import OfferSample, UpstreamView
from handover.outgoing import OutgoingBuffers, OutgoingState
from handover.params import HandoverParams
from handover.entry_queue import EntryQueue
from handover.pending_entry import PendingEntry
from handover.pose_corrections import PoseCorrections
from handover.provisional import ProvisionalIds
from handover.records import Assignment, Observation
from handover.relief import edge_in_use, flying_upstream, relief_and_gap_upstreams
from handover.road_calibration import Sample
from handover.topology import Swarm
from handover.track_updates import TrackUpdates
from handover.wait_order import WaitOrder

MAX_UNDRAINED_ASSIGNMENTS = 100_000


class HandoverEngine:
    def __init__(
        self, agent_id: str, swarm: Swarm, params: HandoverParams, epoch: int = 0,
        restored: OutgoingState | None = None, journaled: tuple[LastSeen, ...] = (),
        own_samples: Sequence[Sample] = (), offsets: Mapping[str, Offset] | None = None,
    ) -> None:
        """``epoch``: this agent's start number (a restart's minted IDs cannot collide with
        earlier ones); ``restored``: its outgoing state at the end of the previous run;
        ``journaled``: its tracks' last sightings then (``last_seen``), to take back;
        ``own_samples``, ``offsets``: what its own pose correction had learnt from then
        (``take_own_samples``) and its upstreams' alignments then (``offsets``)."""
        if agent_id not in swarm.agents:
            raise ValueError(f"agent {agent_id!r} is not in swarm {swarm.name!r}")
        self.agent_id = agent_id
        self.params = params
        self._swarm = swarm
        self._id_prefix = agent_id if epoch == 0 else f"{agent_id}.{epoch}"
        self._upstream_edges = swarm.upstream_edges(agent_id)
        self._downstream_edges = swarm.downstream_edges(agent_id)
        self._waits = WaitOrder(swarm, agent_id)  # who mints where views meet both ways
        self._entry_areas = [e.entrance.buffer(params.entry_margin_m) for e in self._upstream_edges]
        self._view = swarm.footprint(agent_id)
        self.upstreams = {e.source: UpstreamView(e.source, agent_id, params.max_offers_per_upstream,
                                                 params.max_samples_per_offer, swarm.map)
                          for e in self._upstream_edges}
        self._gap_params = relief_and_gap_upstreams(swarm, self._upstream_edges, self.upstreams,
                                                    params)
        self._poses = PoseCorrections(swarm, agent_id, params, self._upstream_edges,
                                      self._entry_areas, self.upstreams, own_samples, offsets)
        self._identity = IdentityPolicy(swarm, self._view, params, journaled)
        self._queue = EntryQueue(params)  # entries waiting for their decision
        self._settling: dict[int, PendingEntry] = {}  # entries still within entry_settle_s
        self._unguessed: dict[int, PendingEntry] = {}  # entries with no provisional ID yet
        # Per entry, the upstreams its watermark never waits towards for its ID (``_pend``).
        self._entered_from: dict[int, tuple[str, ...]] = {}
        self._upstream_views = {e.source: swarm.footprint(e.source) for e in self._upstream_edges}
        shapely.prepare([*self._entry_areas, self._view, *self._upstream_views.values()])
        self._outgoing = OutgoingBuffers(agent_id, self._downstream_edges, params, restored,
                                         swarm.map)
        self._agreement = AgreementChecks(agent_id, self._upstream_edges, params)
        self._track_updates = TrackUpdates(agent_id, params.track_update_interval_s)
        self._assignments: deque[Assignment] = deque(maxlen=MAX_UNDRAINED_ASSIGNMENTS)
        self._provisional = ProvisionalIds(agent_id, params)
        self.claims_unknown = 0  # claims for gids this agent never offered
        self.taken_back = 0  # new tracks that were journaled ones (``journaled``)

    # -- public API -------------------------------------------------------------------------

    def step(self, observations: list[Observation], inbox: list[InboxItem], now: float
             ) -> list[WireMessage]:
        """Consume the inbox, observe the current tracks at ``now``, return what to publish."""
        for item in inbox:
            self._receive(item)
        outbox: list[WireMessage] = []
        for r in self._agreement.take_renames(self._identity.gids):  # an upstream's agreement
            outbox += self._rename(r.old_gid, r.new_gid, now, r.sender, 0.0)
        self._observe(self._poses.own(observations, now), now)  # its own error out first
        outbox += self._decide_ready(now, force=False)
        outbox += self._decide_checks(now, force=False)
        outbox += self._publish(now)
        self._prune(now)
        return outbox

    def flush(self, now: float) -> list[WireMessage]:
        """Decide every pending entry now (end of a run), and publish what is left."""
        outbox: list[WireMessage] = self._decide_ready(now, force=True)
        outbox += self._decide_checks(now, force=True)
        return outbox + self._publish(now)

    def take_assignments(self) -> list[Assignment]:
        """The assignments made since the last call (oldest first)."""
        taken = list(self._assignments)
        self._assignments.clear()
        return taken

    def take_retired(self) -> list[tuple[str, str]]:
        """``(downstream, gid)`` of the offers claimed or expired since the last call."""
        return self._outgoing.take_retired()

    def offsets(self) -> dict[str, Offset]:
        """Each upstream's latest road-frame alignment, where estimated (for the journal)."""
        return self._poses.offsets()

    def take_own_samples(self) -> list[Sample]:
        """``(t, local id, x, y, heading)`` as measured, sampled by the own pose correction
        since the last call: what the agent's journal keeps for a restart."""
        return self._poses.take_own_samples()

    def last_seen(self) -> list[LastSeen]:
        """The last sighting of every track with an ID or an entry waiting for its decision:
        what a restart takes back."""
        return self._identity.last_seen(self._queue.waiting())

    def gid_of(self, local_id: int) -> str | None:
        track = self._identity.tracks.get(local_id)
        return track.gid if track else None

    def shown_gid(self, local_id: int) -> tuple[str | None, bool]:
        """The ID a track shows now, and whether it is provisional (its entry waits)."""
        gid = self.gid_of(local_id)
        if gid is not None:
            return gid, False
        provisional = self._provisional.shown(local_id)
        return provisional, provisional is not None

    # -- inbox ------------------------------------------------------------------------------

    def _receive(self, item: InboxItem) -> None:
        # The upstream's view the item is of (if any), and whether it is addressed to me.
        view = self.upstreams.get(item.agent if isinstance(item, PeerState) else item.sender)
        mine = getattr(item, "receiver", self.agent_id) == self.agent_id
        if isinstance(item, Offer) and view is not None and mine:
            view.ingest_offer(item)
            self._poses.offer(item)
        elif isinstance(item, Watermark) and view is not None:
            view.ingest_watermark(item)
        elif isinstance(item, ResyncFloor) and view is not None and mine:
            view.ingest_floor(item.seq)
        elif isinstance(item, PeerState) and view is not None:
            view.alive = item.alive
        elif isinstance(item, Claim):
            if not mine or not self._outgoing.claim(item.sender, item.gid, item.t):
                self.claims_unknown += 1
        elif isinstance(item, Rename):
            self._agreement.received(item)

    # -- observation ------------------------------------------------------------------------

    def _observe(self, observations: list[Observation], now: float) -> None:
        if not observations:
            return
        xy = np.array([[o.x, o.y] for o in observations], dtype=float)
        heading = np.array([o.heading for o in observations], dtype=float)
        trusted = np.array([self._heading_trusted(o) for o in observations], dtype=bool)
        where = self._swarm.map.locate(xy, heading, trusted)
        self._poses.observe(now, observations, xy, where)
        ids = self._swarm.zones.ids
        zones = [ids[z] if z >= 0 else None for z in where.zone.tolist()]
        inside = self._outgoing.inside(xy)
        # Python floats and lists up front: indexing numpy arrays per vehicle is slow.
        in_areas = np.stack(inside, axis=1).tolist() if inside else [[]] * len(observations)
        in_overlaps = self._agreement.inside(xy)
        y_rel, segments = where.y_rel.tolist(), where.segment.tolist()
        started: list[int] = []
        for i, (obs, s, d) in enumerate(zip(observations, where.s.tolist(), where.d.tolist())):
            zone = zones[i]
            if obs.local_id not in self._identity.tracks:
                self._start_track(obs, s, d, y_rel[i], segments[i], zone, now)
                started.append(obs.local_id)
            # A continued track seen again takes its ID back from its successor.
            if (successor := self._identity.seen(obs, zone, now)) is not None:
                self._set_gid(successor, self._mint(successor), now, now, None, 0.0)
            self._settle_entry(obs, zone, now, (d, y_rel[i], segments[i]))
            self._schedule_checks(obs, s, d, y_rel[i], segments[i], zone, in_overlaps[i], now)
            # An offer needs the vehicle's motion, and one no vehicle could have is a glitch.
            if obs.heading_known and obs.speed <= MAX_SPEED_MPS:
                track = self._identity.tracks[obs.local_id]
                sample = OfferSample(now, s, y_rel[i], obs.speed, obs.heading,
                                     own_frame=self._poses.own_frame(segments[i]))
                self._outgoing.sample(track.local_id, track.gid, zone, sample, in_areas[i],
                                      track.first_t, segments[i],
                                      self._entered_from.get(obs.local_id, ())
                                      + self._waits.earlier_feeders(zone))
        self._guess([self._settling[i] for i in started if i in self._settling], now)

    def _guess(self, started: list[PendingEntry], now: float) -> None:
        """Provisional IDs of the entries begun this frame, and of those still waiting for a
        first candidate (``provisional_wait_s``), from copies (decisions see none)."""
        pending = [p for p in self._unguessed.values() if self.gid_of(p.local_id) is None
                   ] + started
        if not pending:
            return
        expecting = [now - p.t < self.params.provisional_wait_s for p in pending]
        entries = [self._poses.entry(replace(p), None, now, self._flying(p)) for p in pending]
        views = [self.upstreams[u] for u in sorted({u for p in pending for u in p.upstreams})]
        left = self._provisional.guess(entries, CandidatePool.of_views(views), now,
                                       self._swarm.map, self._mint, self._poses.shift(None),
                                       expecting)
        self._unguessed = {p.local_id: p for p in pending if p.local_id in left}

    def _flying(self, pending: PendingEntry) -> str | None:
        return flying_upstream(pending.upstreams, self._swarm.reliefs, self.upstreams)

    def _heading_trusted(self, obs: Observation) -> bool:
        return (obs.heading_known
                and self.params.heading_min_speed_mps <= obs.speed <= MAX_SPEED_MPS)

    def _start_track(self, obs: Observation, s: float, d: float, y_rel: float, segment: int,
                     zone: str | None, now: float) -> None:
        upstreams = tuple(
            edge.source
            for edge, area in zip(self._upstream_edges, self._entry_areas)
            if (zone is None or zone in edge.zones) and shapely.contains_xy(area, obs.x, obs.y)
            and edge_in_use(edge, self.upstreams, self._swarm.reliefs)
        )
        continued = self._identity.start(obs.local_id, s, d, zone, now, bool(upstreams),
                                         (obs.x, obs.y))
        if continued is not None:
            # Its leader's upstreams: towards them its watermark does not wait for it either.
            if continued.leader in self._entered_from:
                self._entered_from[obs.local_id] = self._entered_from[continued.leader]
            if continued.gid is not None:  # else it takes the ID when its leader gets one,
                self._set_gid(obs.local_id, continued.gid, now, now, None, 0.0)
            else:  # and shows the leader's provisional one until then
                self._provisional.follow(obs.local_id, continued.leader)
            return
        back = self._identity.take_back(s, d, zone, now)  # after a restart only
        self.taken_back += back is not None
        if back is not None and back.gid is not None:
            self._set_gid(obs.local_id, back.gid, now, now, None, 0.0)
        elif back is not None:  # decided as the entry it was before the restart
            self._pend(replace(back.entry, local_id=obs.local_id))
        elif not upstreams:
            gid = (self._identity.reentered(obs.local_id, now, s, d, zone, (obs.x, obs.y))
                   or self._mint(obs.local_id))
            self._set_gid(obs.local_id, gid, now, now, None, 0.0)
        else:
            entry = PendingEntry(obs.local_id, now, s, d, y_rel, segment, upstreams, x=obs.x,
                                 y=obs.y)
            self._settling[obs.local_id] = entry
            self._pend(entry)

    def _pend(self, entry: PendingEntry) -> None:
        """Queue an entry for its first decision; towards the upstreams it asked, its
        watermark does not wait for its ID, but for those it mints before (``WaitOrder``)."""
        self._entered_from[entry.local_id] = self._waits.never_waited_for(entry.upstreams,
                                                                          entry.zone)
        self._queue.first(entry)

    def _settle_entry(self, obs: Observation, zone: str | None, now: float,
                      lateral: tuple[float, float, int]) -> None:
        """Zone, heading and lateral position (``d``, ``y_rel`` on a road segment) of a new
        track firm up over its first frames (data time only)."""
        entry = self._settling.get(obs.local_id)
        if entry is None or now - entry.t > self.params.entry_settle_s:
            self._settling.pop(obs.local_id, None)
            return
        if now > entry.t and self.params.strategy.settles_lateral:
            entry.settle_lateral(*lateral, self._swarm.map)
        entry.zone = zone or entry.zone
        if obs.heading_known:
            entry.speed = obs.speed
            entry.heading = obs.heading if self._heading_trusted(obs) else None
            entry.heading = self._poses.entry_heading(entry)
        if entry.heading is not None and not entry.narrowed:
            self._narrow(entry)

    def _narrow(self, entry: PendingEntry) -> None:
        entry.narrow(self._swarm.map, self._upstream_views, self.params.entry_backtrack_m)
        self._entered_from[entry.local_id] = self._waits.never_waited_for(entry.upstreams,
                                                                          entry.zone)

    def _schedule_checks(self, obs: Observation, s: float, d: float, y_rel: float,
                         segment: int, zone: str | None, in_overlaps: list[bool],
                         now: float) -> None:
        gid = self._identity.tracks[obs.local_id].gid
        for upstream in self._agreement.due(obs.local_id, gid, in_overlaps, zone, now):
            known = obs.heading_known
            entry = PendingEntry(
                obs.local_id, now, s, d, y_rel, segment, (upstream,), obs.x, obs.y, True, zone,
                obs.heading if self._heading_trusted(obs) else None, obs.speed if known else None)
            self._agreement.schedule(Check(obs.local_id, gid, upstream, entry), now)

    # -- decisions --------------------------------------------------------------------------

    def _decide_ready(self, now: float, force: bool) -> list[WireMessage]:
        """Decide the entry groups the upstreams allow, in horizon order (``EntryQueue``)."""
        outbox: list[WireMessage] = []
        for key, entries, views in self._queue.ready(self.upstreams, now, force):
            outbox += self._decide(entries, views, key, now, force)
        return outbox

    def _decide(
        self, pending: list[PendingEntry], views: list[UpstreamView],
        key: tuple[float, int, int], now: float, force: bool,
    ) -> list[WireMessage]:
        """Assign a group jointly. An entry left without a candidate waits for a later,
        speed-dependent horizon if it has one (a slow vehicle across a misaligned overlap),
        otherwise it gets a new ID."""
        horizon, window, stage = key
        if stage == 1 and not force:  # an upstream's first alignment estimate may be due
            pending = self._queue.hold(pending, window, lambda p: self._poses.later_horizon(
                p, horizon, now, self._flying(p)))
        entries = [self._poses.entry(p, horizon, now, self._flying(p)) for p in pending]
        candidates = CandidatePool.of_views(views)
        window_end = (window + 1) * self.params.joint_window_s
        claims: list[WireMessage] = []
        by_id = {p.local_id: p for p in pending}
        for match in assign(entries, candidates, self.params, horizon, self._swarm.map,
                            self._gap_params, self._poses.shift(horizon)):
            entry = by_id[match.entry.local_id]
            later = window_end + self.params.time_gate_for(entry.speed)
            if (match.candidate is None and stage == 1 and later > horizon and not force
                    and not self._waits.mints_first(entry.upstreams, entry.zone)):
                self._queue.second(entry, later, window)
            else:
                claims += self._apply(match, entry, now, horizon)
        return claims

    def _decide_checks(self, now: float, force: bool) -> list[WireMessage]:
        """Decide the agreement checks whose upstream allows (``handover/agreement.py``)."""
        claims: list[WireMessage] = []
        for horizon, upstream, checks in self._agreement.ready(
                lambda u, h: self.upstreams[u].complete_until(h), now, force,
                self.params.longest_wait_s) + self._agreement.ready_late(
                lambda u, h: self.upstreams[u].heard_until(h), now):
            checks = [c for c in checks if self.gid_of(c.local_id) == c.gid]
            entries = [self._poses.entry(c.entry, horizon, now) for c in checks]
            by_id = {c.local_id: c for c in checks}
            pool = CandidatePool.of_views([self.upstreams[upstream]])
            for match in assign(entries, pool, self.params, horizon, self._swarm.map,
                                self._gap_params, self._poses.shift(horizon)):
                check = by_id[match.entry.local_id]
                if not match.candidate or not self._agreement.wins(
                        check, match.candidate.offer, self._identity.shown_since,
                        self._outgoing.first_offered(check.gid, upstream)):
                    continue
                gid = match.candidate.offer.gid
                self._take(upstream, gid, check.entry.t, now, horizon)
                claims += self._rename(check.gid, gid, now, upstream, match.cost)
                claims.append(Claim(self.agent_id, upstream, gid, check.entry.t, check.local_id))
        return claims

    def _rename(self, old: str, new: str, now: float, upstream: str, cost: float
                ) -> list[WireMessage]:
        """Every track of ``old`` takes ``new`` (from ``upstream``) and offers it again, and
        each downstream neighbour hears of it (it may hold ``old`` from here; the upstream
        too, where two neighbours feed each other)."""
        holders = [t for t in self._identity.tracks.values() if t.gid == old]
        for track in holders:
            self._set_gid(track.local_id, new, track.first_t, now, upstream, cost)
            self._outgoing.republish(track.local_id)
        targets = sorted({e.target for e in self._downstream_edges}) if holders else []
        return [Rename(self.agent_id, target, now, old, new) for target in targets]

    def _apply(self, match: Match, pending: PendingEntry, now: float, horizon: float
               ) -> list[WireMessage]:
        """Give the entry its candidate's ID, or a new one."""
        entry = match.entry
        if match.candidate is None:
            gid = (self._identity.reentered(entry.local_id, entry.t, entry.s, pending.d,
                                            entry.zone, (pending.x, pending.y))
                   or self._mint(entry.local_id))
            self._agreement.minted(gid, pending, horizon,
                                   lambda u: self.upstreams[u].heard_until(horizon))
            self._set_gid(entry.local_id, gid, entry.t, now, None, 0.0)
            return []
        gid, upstream = match.candidate.offer.gid, match.candidate.upstream
        self._agreement.record(gid, IdOrigin(match.candidate.offer.t_first, upstream))
        self._take(upstream, gid, entry.t, now, horizon)
        self._set_gid(entry.local_id, gid, entry.t, now, upstream, match.cost)
        return [Claim(self.agent_id, upstream, gid, entry.t, entry.local_id)]

    def _take(self, upstream: str, gid: str, entry_t: float, now: float, horizon: float) -> None:
        """Its samples count for the alignments up to the horizon or the end of what its
        upstream refreshes after the claim (``claimed_samples_s``), whichever is later."""
        until = max(horizon, entry_t + self.params.claimed_samples_s)
        self.upstreams[upstream].take(gid, now, until)
        self._poses.taken(upstream, gid, until)

    def _mint(self, local_id: int) -> str:
        return f"{self._id_prefix}-{local_id}"

    def _set_gid(
        self, local_id: int, gid: str, t_entry: float, now: float, upstream: str | None, cost: float
    ) -> None:
        self._agreement.record(gid, IdOrigin(t_entry))
        for follower in self._identity.took_id(local_id, gid):
            self._set_gid(follower, gid, t_entry, now, None, 0.0)
        self._outgoing.set_gid(local_id, gid)
        provisional, since = self._provisional.decided(local_id, gid, t_entry, now)
        self._assignments.append(Assignment(local_id, gid, t_entry, now, upstream, cost,
                                            provisional, since))

    # -- publication ------------------------------------------------------------------------

    def _publish(self, now: float) -> list[WireMessage]:
        return (self._outgoing.publish(now)
                + self._track_updates.due(now, self._identity.tracks.values(), self.shown_gid)
                + self._provisional.take_corrections())

    # -- bounded state ----------------------------------------------------------------------

    def _prune(self, now: float) -> None:
        for local_id in self._identity.forget(now):
            self._provisional.forget(local_id)
            self._unguessed.pop(local_id, None)
            self._settling.pop(local_id, None)
            self._entered_from.pop(local_id, None)
        self._agreement.prune(self._identity.gids, len(self._identity.tracks))
        self._outgoing.prune(now, self._identity.tracks)
        keep_s = self.params.ttl_max_s + self.params.time_gate_s + self.params.longest_wait_s
        for view in self.upstreams.values():
            view.prune(now, keep_s)
