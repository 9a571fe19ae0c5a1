"""An entry waiting for its handover decision: a new track that began in an upstream's
overlap, whose attributes settle over its first frames (``HandoverEngine``), and which a
restarted agent's journal keeps so that its successor is decided as the entry it was."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import shapely

from handover.matching import Entry
from handover.road_network import RoadMap


@dataclass
class PendingEntry:
    """An entry whose attributes settle during its first ``entry_settle_s``."""

    local_id: int
    t: float
    s: float
    d: float
    y_rel: float
    segment: int  # the road s, d and y_rel are measured on (its zone's, once settled)
    upstreams: tuple[str, ...]
    x: float = 0.0  # where it started, ground m
    y: float = 0.0
    narrowed: bool = False  # its upstreams cut to where it came from (``narrow``)
    zone: str | None = None
    heading: float | None = None  # None while no motion estimate exists
    speed: float | None = None
    frames: int = 1  # the frames its lateral position is the mean of (``settle_lateral``)

    def narrow(self, roads: RoadMap, views: Mapping[str, shapely.Geometry], back_m: float
               ) -> None:
        """On a motion frame, wait only for the upstreams whose view (``views``) held the spot
        ``back_m`` behind where it started, along its heading: where it came from. A road's
        zones say as much through its edges; a heading sector does not, and two drones that
        first see a vehicle at once would each wait for the other."""
        self.narrowed = True
        if not roads.is_motion_frame(self.segment):
            return
        x = self.x - back_m * math.cos(self.heading)
        y = self.y - back_m * math.sin(self.heading)
        self.upstreams = tuple(u for u in self.upstreams if shapely.contains_xy(views[u], x, y))

    def freeze(self, direction: int, frame_heading: float = math.nan,
               frame_scale_m: float = 1.0) -> Entry:
        return Entry(
            self.local_id, self.t, self.s, self.y_rel, self.zone or "", self.heading,
            self.speed, direction, self.upstreams, self.segment, frame_heading, frame_scale_m,
        )

    def settle_lateral(self, d: float, y_rel: float, segment: int, roads: RoadMap) -> None:
        """One more settling frame's lateral position: on a road, the entry's is the mean of
        its frames there (one frame's is off by its box and its drone's compass jitter, a
        metre or two at a view's edge, more than a lane's half)."""
        if segment != self.segment or roads.is_motion_frame(segment):
            return
        n = self.frames
        self.d, self.y_rel = (self.d * n + d) / (n + 1), (self.y_rel * n + y_rel) / (n + 1)
        self.frames = n + 1

    def frozen(self, roads: RoadMap) -> Entry:
        """The entry as matching sees it, measured in its zone's road: before its zone
        settled it was measured on the nearest one."""
        if self.zone is not None:
            segment = roads.segment_index(self.zone)
            if segment != self.segment:
                (s,), (y_rel,) = roads.reframe([self.segment], [self.s], [self.y_rel], segment)
                self.s, self.y_rel, self.segment = float(s), float(y_rel), segment
                self.d = self.y_rel * roads.frame_of(self.zone).lateral_scale_m
        direction = roads.zones.direction_of(self.zone) if self.zone else 0
        if not roads.is_motion_frame(self.segment):
            return self.freeze(direction)
        frame = roads.frame(self.segment)
        return self.freeze(direction, float(frame.tangent_heading(self.s)),
                           frame.lateral_scale_m)
