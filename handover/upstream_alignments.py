"""Each upstream neighbour's alignment with this drone (``handover.alignment``), and the
engine's uses of them: its observations in each entry area, the offers it receives, its
entries moved into their upstream's frame. The geometry lives here: which road an overlap
lies on, how a drone's own correction moves positions there (``FrameShift``), for this
drone's own moves and, from the frames its offers carry, for an upstream's."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import replace
from functools import partial
from typing import TYPE_CHECKING

import numpy as np
import shapely

from handover.alignment import DEADBAND_M, NO_FRAME, EdgeAlignment, Frame, FrameShift, Offset
from handover.matching import Entry
from handover.road_calibration import PoseCorrection, recorrected
from handover.road_network import Location, RoadMap

if TYPE_CHECKING:  # the engine imports this module
    from handover.records import Observation

SHIFT_SPAN_M = 10.0  # a frame's move is measured over an overlap's length (``FrameShift``)
REFRAMES_KEPT = 256  # upstreams' frame moves remembered, all upstreams together (bounded)


class UpstreamAlignments:
    """One ``EdgeAlignment`` per upstream edge of an agent, and the engine's three uses of
    them: its observations in each overlap, the offers it receives, its entries' correction."""

    def __init__(self, roads: RoadMap, areas: dict[str, shapely.Geometry],
                 restored: Mapping[str, Offset] | None = None,
                 pivots: Mapping[str, tuple[float, float]] | None = None) -> None:
        """``restored``: each upstream's estimate in this drone's previous run; ``pivots``:
        the ground point each upstream's own yaw correction turns about (its station),
        without which its own corrections are not followed."""
        self._roads = roads
        self._areas = areas  # upstream -> the ground area where its vehicles enter
        self._area_roads = {u: self._road_at(area.centroid) for u, area in areas.items()}
        self._reframes: dict[tuple[str, Frame, Frame], FrameShift] = {}
        pivots = pivots or {}
        self.edges = {upstream: EdgeAlignment(
            (restored or {}).get(upstream),
            partial(self._reframe, upstream, pivots[upstream]) if upstream in pivots else None)
            for upstream in areas}

    def offsets(self) -> dict[str, Offset]:
        """Each upstream's latest estimate, where one exists (what a journal keeps)."""
        return {u: e.offset for u, e in self.edges.items() if e.offset is not None}

    def _road(self, zone: str | None) -> int | None:
        """The zone's road, None off the roads or on a motion frame."""
        if not zone:
            return None
        segment = self._roads.segment_index(zone)
        return None if self._roads.is_motion_frame(segment) else segment

    def observe(self, now: float, observations: list[Observation], xy: np.ndarray,
                where: Location) -> None:
        """This agent's observations in each entry area, as measured."""
        for upstream, area in self._areas.items():
            rows = np.flatnonzero(shapely.contains_xy(area, xy[:, 0], xy[:, 1])).tolist()
            self.edges[upstream].observe(now, [
                (int(where.segment[r]), observations[r].heading, float(where.s[r]),
                 float(where.d[r])) for r in rows if observations[r].heading_known])

    def taken(self, upstream: str, gid: str, horizon: float) -> None:
        if (edge := self.edges.get(upstream)) is not None:
            edge.taken(gid, horizon)

    def restart(self, t: float, recorrect: Callable[[np.ndarray], np.ndarray]) -> None:
        """This drone corrected its own pose at data time ``t``: its pairs from before are in
        another frame, which ``recorrect`` (ground points, old frame to new) maps."""
        for upstream, edge in self.edges.items():
            edge.restart(t, self._shift(upstream, recorrect))

    def _reframe(self, upstream: str, pivot: tuple[float, float], a: Frame, b: Frame
                 ) -> FrameShift:
        """How ``upstream``'s positions in its entry area move when its own correction goes
        from ``a`` to ``b`` (the lateral offset is on the area's road)."""
        key = (upstream, a, b)
        if key not in self._reframes:
            if len(self._reframes) >= REFRAMES_KEPT:
                self._reframes.clear()
            road = self._area_roads[upstream]
            before, after = (PoseCorrection(yaw, pivot, {road: lateral} if lateral else {})
                             for yaw, lateral in (a, b))
            self._reframes[key] = self._shift(
                upstream, lambda xy: recorrected(self._roads, before, after, xy))
        return self._reframes[key]

    def _road_at(self, point: shapely.Point) -> int:
        centre = np.array(point.coords[0]).reshape(1, 2)
        return int(self._roads.locate(centre, np.zeros(1), np.zeros(1, dtype=bool))
                   .segment[0])

    def _shift(self, upstream: str, recorrect: Callable[[np.ndarray], np.ndarray]
               ) -> FrameShift:
        """How ``recorrect`` moves road positions in ``upstream``'s entry area: at its
        centre and ``SHIFT_SPAN_M`` either way along its road."""
        centre = np.array(self._areas[upstream].centroid.coords[0]).reshape(1, 2)
        frame = self._roads.frame(self._area_roads[upstream])
        s_c, d_c = (float(v[0]) for v in frame.to_road(centre))
        s = np.array([s_c - SHIFT_SPAN_M, s_c, s_c + SHIFT_SPAN_M])
        s_new, d_new = frame.to_road(recorrect(frame.to_ground(s, d_c)))
        dd = d_new - d_c
        return FrameShift(float(np.mean(s_new - s)), float(dd[1]),
                          float((dd[2] - dd[0]) / (2.0 * SHIFT_SPAN_M)), s_c)

    def offer(self, upstream: str, gid: str, t: float, zone: str, s: float, y_rel: float,
              heading: float, published_after: float | None, speed: float = 0.0,
              frame: Frame = NO_FRAME) -> None:
        edge = self.edges.get(upstream)
        if edge is not None and (segment := self._road(zone)) is not None:
            after = -math.inf if published_after is None else published_after
            edge.offer(gid, t, segment, heading, s,
                       y_rel * self._roads.frame(segment).lateral_scale_m, after, speed,
                       frame)

    def _edge_of(self, entry: Entry, upstream: str | None) -> EdgeAlignment | None:
        """The alignment that moves ``entry`` (``correct``), None where none does."""
        if upstream is None and len(entry.upstreams) == 1:
            upstream = entry.upstreams[0]
        edge = self.edges.get(upstream) if upstream is not None else None
        # An entry of no zone (an offset put it on the side of the other direction) is
        # measured on its nearest road: corrected there.
        segment = self._road(entry.zone) if entry.zone else entry.segment
        if edge is None or segment != entry.segment or self._roads.is_motion_frame(segment):
            return None
        return edge

    def first_estimate_due(self, entry: Entry, horizon: float, now: float,
                           upstream: str | None = None) -> float | None:
        """When ``entry``'s alignment (``correct``) may first have an estimate, while it has
        had none by ``horizon`` (``EdgeAlignment.first_estimate_due``); else None."""
        edge = self._edge_of(entry, upstream)
        return None if edge is None else edge.first_estimate_due(horizon, now)

    def correct(self, entry: Entry, horizon: float | None, now: float,
                upstream: str | None = None) -> Entry:
        """``entry``, decided at ``horizon``, in its one upstream's frame (or ``upstream``'s,
        of several that are one place: a station and its relief); as it is when it may come
        from several (a grid's corner), no estimate exists or this mode does not align.
        ``horizon`` None: a look (a provisional ID) with the last estimate made, which
        computes nothing a decision later sees."""
        edge = self._edge_of(entry, upstream)
        if edge is None:
            return entry
        offset = edge.offset if horizon is None else edge.estimate_for(horizon, now)
        if offset is None:
            return entry
        segment = entry.segment
        ds, dd = offset.ds, offset.dd(entry.s)
        ds, dd = (ds if abs(ds) >= DEADBAND_M else 0.0), (dd if abs(dd) >= DEADBAND_M else 0.0)
        if ds == dd == 0.0:
            return entry
        scale = self._roads.frame(segment).lateral_scale_m
        corrected = replace(entry, s=entry.s - ds, y_rel=entry.y_rel - dd / scale)
        if entry.heading is None and entry.zone:
            # Its zone is its side of the road, which the upstream's frame may change: a
            # standing car of the inner lane, a metre or two across the centreline here.
            zone = self._roads.zone_on_side(segment, corrected.y_rel * scale)
            if zone is not None and zone != entry.zone:
                corrected = replace(corrected, zone=zone,
                                    direction=self._roads.zones.direction_of(zone))
        return corrected
