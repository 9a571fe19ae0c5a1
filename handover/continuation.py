"""Local track continuation: a local track that breaks passes its global ID to the new track
that starts where it should be, and takes the ID back if it returns somewhere else.

The tracker loses a vehicle for a moment (a missed detection, a tree, the frame edge) and
starts a new track on it; without continuation every such break would mint a new global ID.
A vehicle standing where it keeps being lost (a queue at the frame edge) is re-entered: a
track lost standing is remembered for ``reentry_window_s``, and a new track that would
otherwise get a new ID where it stood takes its ID instead.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely

from handover.params import HandoverParams
from handover.topology import Swarm

if TYPE_CHECKING:
    from handover.engine import Observation


@dataclass
class LocalTrack:
    """The engine's record of one local track."""

    local_id: int
    first_t: float
    last_t: float
    gid: str | None = None
    observation: Observation | None = None
    zone: str | None = None
    successor: int | None = None  # the later local track that continues this one


class Continuation:
    def __init__(self, swarm: Swarm, view: shapely.Geometry, params: HandoverParams) -> None:
        self._swarm = swarm
        self._view = view  # the drone's calibrated footprint
        self._edge = shapely.boundary(view)
        shapely.prepare(self._edge)
        self._params = params
        self._parked: dict[int, LocalTrack] = {}  # forgotten tracks lost standing, by local ID

    def leader_for(
        self, tracks: Iterable[LocalTrack], s: float, d: float, zone: str | None, now: float,
        entering: bool = False,
    ) -> LocalTrack | None:
        """The recently lost local track that a new one at ``(s, d)`` continues, if any.

        Only a track of the same zone, lost while its predicted position is still in view,
        close along the road and closer than a lane across it: a vehicle that drove out of the
        frame is never continued by another one driving in. ``entering``: the new track
        starts in an upstream overlap (the upstream's offers know better than a guess).
        """
        p = self._params
        if not p.continues_tracks or zone is None:
            return None
        best, best_key = None, (True, math.inf)
        for track in tracks:
            last = track.observation
            age = now - track.last_t
            if track.successor is not None or last is None or track.zone != zone:
                continue
            if not 0 < age <= p.continuation_window_s:
                continue
            # Drift can put a sighting at the frame edge just outside the calibrated view:
            # a prediction may lie out of view by no more than the sighting did.
            sighting_out_m = shapely.distance(self._view, shapely.Point(last.x, last.y))
            for x, y, along_limit in self._predictions(last, age, entering):
                if shapely.distance(self._view, shapely.Point(x, y)) > sighting_out_m:
                    continue
                (s_pred,), (d_pred,) = self._swarm.road.to_road(np.array([[x, y]]))
                along, across = abs(s - s_pred), abs(d - d_pred)
                if not last.heading_known:
                    # Seen once, no speed yet (a stub at the frame edge): it may have driven
                    # on at up to continuation_unknown_speed_mps in its zone's direction.
                    forward = self._swarm.zones.direction_of(zone) * (s - s_pred)
                    along = max(0.0, -forward)
                    if forward >= p.continuation_along_m + age * p.continuation_unknown_speed_mps:
                        continue
                # A stub's along is only a bound: a track whose motion is known predicts better.
                key = (not last.heading_known, along)
                if across < p.continuation_lateral_m and along < along_limit and key < best_key:
                    best, best_key = track, key
        return best

    def _predictions(
        self, last: Observation, age: float, entering: bool
    ) -> list[tuple[float, float, float]]:
        """Where a track last seen at ``last`` may be ``age`` later, each with the distance
        along the road it may be off by."""
        p = self._params
        moved = (last.x + last.speed * age * math.cos(last.heading),
                 last.y + last.speed * age * math.sin(last.heading),
                 p.continuation_along_m + p.continuation_along_s * last.speed)
        # A box cut by the frame edge grows and shrinks as the vehicle's visible part does,
        # so a car standing there seems to move: away from upstream overlaps it may also
        # stand where it was seen.
        edge_m = shapely.distance(self._edge, shapely.Point(last.x, last.y))
        if edge_m < p.continuation_edge_m and last.speed > 0 and not entering:
            return [moved, (last.x, last.y, p.continuation_edge_along_m)]
        return [moved]

    def flickered(
        self, tracks: Mapping[int, LocalTrack], successor: int, obs: Observation, now: float
    ) -> bool:
        """Whether a continued track seen again at ``obs`` is the same vehicle as the latest
        track down its chain of successors: seen within the continuation window, closer than
        a lane. Then one vehicle flickered between tracks, not two vehicles."""
        latest = tracks.get(successor)
        while latest is not None and latest.successor is not None:
            latest = tracks.get(latest.successor)
        if latest is None or latest.observation is None:
            return False
        last, p = latest.observation, self._params
        return (now - latest.last_t <= p.continuation_window_s
                and math.hypot(last.x - obs.x, last.y - obs.y) < p.continuation_lateral_m)

    def park(self, track: LocalTrack) -> None:
        """Remember a track the engine forgets, if it was lost standing with an ID."""
        last = track.observation
        if (self._params.reenters_tracks and track.gid is not None and track.successor is None
                and last is not None and last.speed <= self._params.reentry_max_speed_mps):
            self._parked[track.local_id] = track

    def prune(self, now: float) -> None:
        p = self._params
        # A new track waits for its entry decision at most max_gap_s + longest_wait_s (and
        # its joint window) after it starts; the window counts from its start.
        keep_s = p.reentry_window_s + p.max_gap_s + p.longest_wait_s + p.joint_window_s
        for local_id in [i for i, t in self._parked.items() if now - t.last_t > keep_s]:
            del self._parked[local_id]

    def reentered(
        self, tracks: Mapping[int, LocalTrack], local_id: int, t_start: float, s: float,
        d: float, zone: str | None,
    ) -> LocalTrack | None:
        """The track lost standing where new track ``local_id``, started at ``t_start`` at
        ``(s, d)``, now stands, if any: the nearest along the road. It must be lost before
        ``t_start`` and its ID held by no track seen since, which would be the vehicle."""
        p = self._params
        if not p.reenters_tracks or zone is None:
            return None
        live = {t.gid for t in tracks.values() if t.last_t >= t_start and t.local_id != local_id}
        best, best_along = None, p.reentry_along_m
        for track in [*self._parked.values(), *tracks.values()]:
            last = track.observation
            if (last is None or track.gid is None or track.gid in live
                    or track.successor is not None or track.zone != zone
                    or not 0 < t_start - track.last_t <= p.reentry_window_s
                    or last.speed > p.reentry_max_speed_mps):
                continue
            (s_last,), (d_last,) = self._swarm.road.to_road(np.array([[last.x, last.y]]))
            along = abs(s - s_last)
            if abs(d - d_last) < p.continuation_lateral_m and along < best_along:
                best, best_along = track, along
        return best
