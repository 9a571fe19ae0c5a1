"""One owner for what an engine does about pose error: its drone's own, and its neighbours'.

- **Its own** (``handover.road_calibration``): on a road-frame map, the drone's yaw and lateral
  error, read off its roads, taken out of every observation before anything else sees it.
- **Its upstreams'**: each upstream's view aligned with this one's, learnt from the vehicles
  both see, in the road frame on one road (``handover.alignment``) or in the ground plane on a
  map of several roads or motion frames (``handover.ground_alignment``).

A mode that does not align overlaps (``paper``, the baselines) gets none of it. A gap's far
side is not aligned (nothing is seen by both). Every estimate is a function of data time
only, so a fleet and its in-process reference correct alike.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import shapely

from handover.alignment import NO_FRAME, Offset
from handover.upstream_alignments import UpstreamAlignments
from handover.ground_alignment import GroundAlignments, OfferShift
from handover.messages import Offer
from handover.offers import UpstreamView
from handover.params import HandoverParams
from handover.pending_entry import PendingEntry
from handover.records import Observation
from handover.road_calibration import (RoadCalibration, Sample, recorrected,
                                       recorrected_entry)
from handover.topology import Edge, Swarm


# On a drone whose own correction moved (its pose is off), an entry whose upstream's
# alignment has had no estimate yet (a run's first seconds: too few vehicles seen by both)
# is decided at the next checkpoints instead, up to this long after it entered: until then
# its own offer may lie a lane off, and a neighbour's be nearer.
ALIGNMENT_WAIT_S = 6.0


class PoseCorrections:
    def __init__(self, swarm: Swarm, agent_id: str, params: HandoverParams,
                 upstream_edges: tuple[Edge, ...], entry_areas: list[shapely.Geometry],
                 upstreams: dict[str, UpstreamView], own_samples: Sequence[Sample] = (),
                 offsets: Mapping[str, Offset] | None = None) -> None:
        """``entry_areas``: where each of ``upstream_edges`` hands vehicles over, in order;
        ``upstreams``: the engine's copies of their buffers; ``own_samples`` and
        ``offsets``: what the own correction learnt from and the road-frame alignments in
        this drone's previous run (``take_own_samples``, ``offsets``)."""
        in_ground = GroundAlignments.applies(swarm.map)
        aligned = {e.source: a for e, a in zip(upstream_edges, entry_areas)
                   if e.kind != "gap"} if params.strategy.aligns_overlaps else {}
        self._roads = swarm.map
        self._upstreams = upstreams
        pivots = {u: (swarm.agents[u].pose.x, swarm.agents[u].pose.y)
                  for u in aligned if u in swarm.agents}
        self._alignments = UpstreamAlignments(swarm.map, {} if in_ground else aligned, offsets,
                                              pivots)
        self._ground = GroundAlignments(swarm.map, aligned if in_ground else {}, upstreams)
        pivot = (swarm.agents[agent_id].pose.x, swarm.agents[agent_id].pose.y)
        self._own = (RoadCalibration(swarm.map, pivot, params.heading_min_speed_mps, own_samples)
                     if params.strategy.aligns_overlaps and not in_ground else None)

    def own(self, observations: list[Observation], now: float) -> list[Observation]:
        """``observations`` with this drone's own error taken out; a correction that moved
        restarts the alignments, learnt on the old one."""
        if self._own is None:
            return observations
        corrected = self._own.correct(observations, now)
        if self._own.moved_at == now:
            before, after = self._own.moved_by
            self._alignments.restart(
                now, lambda xy: recorrected(self._roads, before, after, xy))
        return corrected

    def own_frame(self, segment: int) -> tuple[float, float] | None:
        """This drone's own correction on road ``segment`` now, as its offers carry it (yaw
        rad, lateral m; None: none, as with exact poses)."""
        if self._own is None or not self._own.correction.moves:
            return None
        correction = self._own.correction
        return correction.yaw, correction.lateral.get(segment, 0.0)

    def offsets(self) -> dict[str, Offset]:
        """The road-frame alignment of each upstream, where estimated (the ground-plane ones
        of a map are not kept: a restart learns them again)."""
        return self._alignments.offsets()

    def take_own_samples(self) -> list[Sample]:
        """What the own correction sampled since the last call (a journal keeps it, so that
        a restart does not estimate its pose again from its first frames alone)."""
        return [] if self._own is None else self._own.take_new_samples()

    def entry_heading(self, entry: PendingEntry) -> float | None:
        """An entry's heading, dropped where it contradicts its zone on a drone whose
        compass reads off (``RoadCalibration.entry_heading``)."""
        return entry.heading if self._own is None else self._own.entry_heading(entry)

    def offer(self, item: Offer) -> None:
        """An offer sample the engine took in. Past the time its taken vehicle's samples
        count until (``HandoverEngine._take``), whether samples still come depends on when
        the claim arrived: not learnt from."""
        if item.t > self._upstreams[item.sender].taken_at.get(item.gid, math.inf):
            return
        self._alignments.offer(item.sender, item.gid, item.t, item.zone, item.s, item.y_rel,
                               item.heading, item.published_after, item.speed,
                               item.own_frame or NO_FRAME)
        self._ground.offer(item)

    def observe(self, now: float, observations: list[Observation], xy, where) -> None:
        """This frame's (corrected) observations at ground ``xy``, located ``where``."""
        self._alignments.observe(now, observations, xy, where)
        self._ground.observe(now, observations, xy)

    def taken(self, upstream: str, gid: str, horizon: float) -> None:
        """``upstream``'s ``gid`` was taken at ``horizon``: its later samples are not learnt."""
        self._alignments.taken(upstream, gid, horizon)
        self._ground.taken(upstream, gid, horizon)

    def entry(self, pending: PendingEntry, horizon: float | None, now: float,
              upstream: str | None = None):
        """``pending`` as matching sees it (frozen in its road's frame), moved into the
        upstreams' frames as aligned at ``horizon`` (None: now, for a provisional guess);
        ``upstream``: a relief's flying upstream, whose alignment it takes."""
        entry = pending.frozen(self._roads)
        if self._own is not None and not self._roads.is_motion_frame(entry.segment):
            # Measured with the correction of its time, decided with the one of its horizon.
            before = self._own.correction_at(pending.t)
            after = self._own.correction_at(now if horizon is None else horizon)
            if before is not None and after is not None:
                entry = recorrected_entry(self._roads, before, after, entry)
        return self._alignments.correct(entry, horizon, now, upstream)

    def later_horizon(self, pending: PendingEntry, horizon: float, now: float,
                      upstream: str | None = None) -> float | None:
        """The next alignment checkpoint's horizon, where ``pending`` is better decided than
        at ``horizon`` (``ALIGNMENT_WAIT_S``); None: decide it now."""
        own = None if self._own is None else self._own.correction_at(horizon)
        if own is None or not own.moves:
            return None
        later = self._alignments.first_estimate_due(pending.frozen(self._roads), horizon, now,
                                                    upstream)
        return later if later is not None and later - pending.t <= ALIGNMENT_WAIT_S else None

    def shift(self, horizon: float | None) -> OfferShift:
        """The ground-plane shift of the upstreams' offers at ``horizon`` (None: now)."""
        return self._ground.shift_now() if horizon is None else self._ground.shift_for(horizon)
