"""Drones in a grid over traffic of any shape (an intersection, a city block).

``layout_grid`` places drones in a rows x columns grid over the traffic at about the lowest
altitude that covers it with at least ``overlap_m`` between neighbours;
``build_grid_swarm_mapping`` links every two drones whose footprints overlap, both ways, each
edge carrying the zones whose traffic heads from the one towards the other.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from shapely.geometry import LineString, Point, Polygon

from handover.camera import CameraSpec, Pose
from handover.road import RoadFrame
from handover.road_network import RoadMap, RoadNetwork
from handover.topology import AgentSpec
from handover.zones import ZoneSet
from sim_fleet.drones.swarm_layout import (
    DEFAULT_BASE_PORT,
    DEFAULT_CAMERA,
    DroneLayout,
    polygon_coords,
    single_polygon,
    swarm_mapping,
    wrap_angle,
)


@dataclass(frozen=True, eq=False)
class GridLayout(DroneLayout):
    """Drones in ``rows`` x ``columns`` over an area."""

    camera: CameraSpec
    agents: tuple[AgentSpec, ...]
    rows: int
    columns: int
    altitude_m: float
    overlap_m: float  # the least overlap between neighbours, m (at least the one asked for)


    def describe(self) -> str:
        return (f"{self.rows}x{self.columns} grid at {self.altitude_m:.0f} m, overlap "
                f"{self.overlap_m:.0f} m or more")


LAYOUT_ALTITUDE_SLACK = 0.1  # a grid this much higher than the lowest may overlap less
# Neighbours share at most this much of a footprint's side, so no point lies in more than two
# views along a row. Over traffic narrower than the grid this spreads the drones past it
# rather than stacking them over one another (four views of one junction 12 m apart: every
# vehicle there has four IDs to agree on).
MAX_OVERLAP_SHARE = 0.5


def layout_grid(points: np.ndarray, axis: np.ndarray, n_drones: int, overlap_m: float,
                camera: CameraSpec = DEFAULT_CAMERA, margin_m: float = 5.0) -> GridLayout:
    """Drones ``uav1..uavN`` in the grid (of every rows x columns = ``n_drones``, either
    camera orientation) that covers ``points`` ``(M, 2)`` at about the lowest altitude. The grid
    runs along ``axis`` (a unit vector); ``margin_m`` pads the extent; neighbours overlap by
    ``overlap_m`` or more (more where the other direction sets the altitude)."""
    if isinstance(n_drones, bool) or not isinstance(n_drones, int) or n_drones < 1:
        raise ValueError(f"n_drones must be an integer >= 1, got {n_drones!r}")
    if not (math.isfinite(overlap_m) and overlap_m >= 0.0):
        raise ValueError(f"overlap_m must be a finite number >= 0, got {overlap_m!r}")
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(pts) == 0:
        raise ValueError("no points to lay drones over")
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    left = np.array([-axis[1], axis[0]])
    u, v = pts @ axis, pts @ left
    (u0, u1), (v0, v1) = (np.percentile(c, (0.5, 99.5)) + (-margin_m, margin_m) for c in (u, v))
    aspect = camera.width_px / camera.height_px
    half_fov = math.tan(math.radians(camera.hfov_deg) / 2.0)
    options = []
    for rows in (r for r in range(1, n_drones + 1) if n_drones % r == 0):
        columns = n_drones // rows
        need_u = _side_needed(u1 - u0, columns, overlap_m)
        need_v = _side_needed(v1 - v0, rows, overlap_m)
        for turned in (False, True):  # the image's long side along the axis, or across
            long_side = max(need_v, need_u * aspect) if turned else max(need_u, need_v * aspect)
            size_u, size_v = (long_side / aspect, long_side) if turned else (long_side,
                                                                             long_side / aspect)
            centres_u = _centres(u0, u1, size_u, columns)
            centres_v = _centres(v0, v1, size_v, rows)
            overlaps = [o for o in (_overlap(centres_u, size_u), _overlap(centres_v, size_v))
                        if math.isfinite(o)]
            options.append((long_side, max(overlaps, default=0.0), min(overlaps, default=0.0),
                            rows, columns, turned, centres_u, centres_v))
    # The lowest altitude, give or take LAYOUT_ALTITUDE_SLACK: of those, the least overlap
    # (a vehicle seen by fewer drones at once has fewer IDs to agree on).
    lowest = min(o[0] for o in options)
    long_side, _, least, rows, columns, turned, centres_u, centres_v = min(
        (o for o in options if o[0] <= lowest * (1.0 + LAYOUT_ALTITUDE_SLACK)),
        key=lambda o: (o[1], o[0]))
    heading = math.atan2(axis[1], axis[0]) + (math.pi / 2.0 if turned else 0.0)
    yaw = wrap_angle(-heading) + 0.0
    altitude = long_side / 2.0 / half_fov
    agents = []
    for r, cv in enumerate(centres_v):
        for c, cu in enumerate(centres_u):
            x, y = cu * axis + cv * left
            pose = Pose(float(x), float(y), altitude, yaw)
            agents.append(AgentSpec(f"uav{r * columns + c + 1}", camera, pose))
    return GridLayout(camera, tuple(agents), rows, columns, altitude, least)


def _side_needed(extent: float, count: int, overlap_m: float) -> float:
    """The footprint side that lets ``count`` drones in a row cover ``extent`` with
    ``overlap_m`` between neighbours, and that overlap no more than ``MAX_OVERLAP_SHARE``."""
    side = (extent + (count - 1) * overlap_m) / count
    return side if count == 1 else max(side, overlap_m / MAX_OVERLAP_SHARE)


def _centres(lo: float, hi: float, size: float, count: int) -> list[float]:
    if count == 1:
        return [0.5 * (lo + hi)]
    step = max(size * (1.0 - MAX_OVERLAP_SHARE), (hi - lo - size) / (count - 1))
    first = 0.5 * (lo + hi) - 0.5 * step * (count - 1)
    return [first + i * step for i in range(count)]


def _overlap(centres: list[float], size: float) -> float:
    return math.inf if len(centres) < 2 else size - (centres[1] - centres[0])


# An edge carries a zone when its traffic heads from source to target: the target's centre
# lies ahead along the zone's heading. Where it lies abreast (within this), the edge from the
# lower-numbered drone carries it, so that a vehicle first seen by both at once is never
# waited for by each on the other.
ABREAST_TOLERANCE_M = 1.0
ENTRY_STEP_M = 2.0  # how far before the overlap a road's traffic is looked for
MIN_OVERLAP_M2 = 1.0  # footprints touching at a corner are not neighbours


def build_grid_swarm_mapping(
    roads: RoadNetwork, zones: ZoneSet, layout: GridLayout, misalign_m: float = 0.0,
    rng: np.random.Generator | None = None, name: str = "grid",
    base_port: int | None = DEFAULT_BASE_PORT,
    origin: tuple[float, float, float] | None = None,
    handover: Mapping[str, Any] | None = None, network: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The swarm mapping of ``layout``: an edge each way between every two drones whose
    footprints overlap, its polygon their intersection, carrying the zones whose traffic
    comes into the overlap from the source's view (``_entered_first``; where it comes from
    neither, whose traffic heads from source towards target, ``ABREAST_TOLERANCE_M``): along
    every zone of a road the edges run one way, so no two drones wait for each other. A motion
    frame's zone (a heading sector, too coarse to tell which way a vehicle crosses an
    overlap it drives along) goes both ways: the engine never waits on a neighbour for a
    vehicle that came from it (``OutgoingBuffers.sample``). ``misalign_m`` shifts
    each polygon along the bearing by that distance, with a random sign."""
    if not (math.isfinite(misalign_m) and misalign_m >= 0.0):
        raise ValueError(f"misalign_m must be a finite number >= 0, got {misalign_m!r}")
    if misalign_m > 0.0 and rng is None:
        raise ValueError("misalign_m > 0 needs an rng to draw the shift signs")
    roadmap = RoadMap(roads, zones)
    footprints = [a.footprint() for a in layout]
    edges = []
    for a, b in ((a, b) for a in range(len(layout)) for b in range(len(layout)) if a != b):
        overlap = footprints[a].intersection(footprints[b])
        if overlap.area < MIN_OVERLAP_M2:
            continue
        towards = np.array(footprints[b].centroid.coords[0]) - footprints[a].centroid.coords[0]
        bearing = math.atan2(towards[1], towards[0])
        centroid = np.array(overlap.centroid.coords[0])
        carried = []
        for z in zones:
            if z.segment in roads.unbounded:
                carried.append(z.id)
                continue
            frame = roads.frame(z.segment)
            if not _crosses(frame, overlap):
                continue
            order = _entered_first(frame, z.direction, footprints[a], footprints[b], overlap)
            if order == 0:  # the road starts in the overlap, or enters it from neither view
                heading = _zone_heading(roadmap, z.id, centroid)
                ahead = float(towards @ np.array([math.cos(heading), math.sin(heading)]))
                order = 1 if ahead > ABREAST_TOLERANCE_M or (
                    abs(ahead) <= ABREAST_TOLERANCE_M and a < b) else -1
            if order > 0:
                carried.append(z.id)
        if not carried:
            continue
        polygon = single_polygon(overlap, f"{layout[a].id}->{layout[b].id}")
        if misalign_m > 0.0:
            shift = misalign_m * float(rng.choice([-1.0, 1.0]))
            polygon = Polygon(np.array(polygon.exterior.coords)
                              + shift * np.array([math.cos(bearing), math.sin(bearing)]))
        edges.append({"from": layout[a].id, "to": layout[b].id, "zones": carried,
                      "polygon": polygon_coords(polygon)})
    return swarm_mapping(roads, zones, layout.camera, layout.agents, edges, name, base_port,
                    origin, handover, network)


def _crosses(frame: RoadFrame, overlap: Polygon) -> bool:
    """Whether a road's carriageway reaches into an overlap (only those zones ride its
    edge: a map's roads mostly run elsewhere)."""
    return LineString(frame.centreline).buffer(frame.width_m).intersects(overlap)


def _entered_first(frame: RoadFrame, direction: int, view_a: Polygon, view_b: Polygon,
                   overlap: Polygon) -> int:
    """+1 where a zone's traffic comes into the overlap of two views from view ``a`` alone,
    -1 from ``b`` alone, 0 where neither (the road starts inside it, or enters it from
    outside both), judged on the longest stretch of the road inside the overlap. A side road
    crossing the overlap across the line between the two drones runs from the one whose view
    it reaches first, wherever their centres lie."""
    centreline = LineString(frame.centreline)
    inside = centreline.intersection(overlap)
    stretches = [g for g in getattr(inside, "geoms", [inside])
                 if isinstance(g, LineString) and g.length > 0.0]
    if not stretches:
        return 0
    longest = max(stretches, key=lambda g: g.length)
    ends = [centreline.project(Point(xy)) for xy in (longest.coords[0], longest.coords[-1])]
    before = (min(ends) if direction > 0 else max(ends)) - direction * ENTRY_STEP_M
    if not 0.0 <= before <= frame.length_m:
        return 0
    point = centreline.interpolate(before)
    in_a, in_b = view_a.contains(point), view_b.contains(point)
    return 1 if in_a and not in_b else -1 if in_b and not in_a else 0


def _zone_heading(roadmap: RoadMap, zone_id: str, point: np.ndarray) -> float:
    """The heading (rad) of a zone's traffic at ``point``: its road's tangent, reversed for
    a zone travelling towards decreasing ``s``."""
    frame = roadmap.frame_of(zone_id)
    (s,), _ = frame.to_road(point)
    reverse = roadmap.zones.direction_of(zone_id) < 0
    return float(frame.tangent_heading(float(s))) + (math.pi if reverse else 0.0)
