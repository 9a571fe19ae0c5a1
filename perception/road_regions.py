"""Where in a frame the detector looks: the parts that hold the swarm's roads.

A drone over a corridor films about as much verge, roof and field as road, and the handover
needs only the vehicles on its roads. From the road map and the frame's pose, the roads
(buffered by ``ROAD_MARGIN_M`` for the pose's error) and the floors of their junctions
(between the road ends each turn movement joins) are laid on a fixed grid of cells
(``CELL_FRACTION`` of the frame's long side); the cells they touch in each of ``SLABS``
horizontal slabs of the frame are boxed, and boxes of the same columns in neighbouring slabs
merge: a road across the frame gives one rectangle, a junction or a diagonal road a few, never
more than ``SLABS`` model runs. Each grows by ``REGION_OVERLAP_M`` each side, so a vehicle cut
by one rectangle's edge is whole in the next (the detector drops the cut copy, as between
tiles). The grid is fixed in frame pixels: two runs whose poses differ a little (an agent's
telemetry, its in-process reference) get the same rectangles, hence the same detections,
unless a road's edge crosses a cell boundary between them.

None means the whole frame: a map with an unbounded road (a motion frame fitted to traffic
of no known road), or roads covering most of the view (``WHOLE_FRAME_SHARE``), where cutting
would cost more runs than it saves pixels.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import shapely

from handover.camera import NadirCamera
from handover.road_network import RoadMap

# A standard receiver's 1.5 m and a 3 deg compass error 100 m off the image centre (5 m): a
# vehicle on the road stays inside whatever the pose error.
ROAD_MARGIN_M = 6.0
CELL_FRACTION = 16  # cells per long side of the frame
SLABS = 4  # at most this many regions, hence model runs, a frame
REGION_OVERLAP_M = 6.0  # each side: neighbouring regions share more than a car's length
WHOLE_FRAME_SHARE = 0.7  # regions over this share of the frame: run the whole frame

Region = tuple[int, int, int, int]  # x0, y0, x1, y1 in frame pixels


def road_area(roads: RoadMap, margin_m: float = ROAD_MARGIN_M) -> shapely.Geometry | None:
    """The ground where vehicles of ``roads`` can be: each road's centreline buffered by
    half its width where its zones lie on both sides (a two-way road), by its width where
    not (a one-way road's lanes may all lie on one side of its line), and by ``margin_m``;
    None when a road is unbounded (every point is on it)."""
    if roads.network.unbounded:
        return None
    reach, parts = {}, []  # per road, how far from its centreline its vehicles may be
    for segment_id, frame in roads.network.segments.items():
        sides = {z.side for z in roads.zones if z.segment == segment_id}
        reach[segment_id] = (frame.width_m / 2 if sides == {-1, 1} else frame.width_m) + margin_m
        parts.append(shapely.LineString(frame.centreline).buffer(reach[segment_id]))
    for junction in roads.network.junctions:  # the junction's floor, between its roads' ends
        for movement in junction.movements:
            parts.append(_movement_floor(roads, *movement, reach))
    area = shapely.union_all(parts)
    shapely.prepare(area)
    return area


def _movement_floor(roads: RoadMap, from_zone: str, to_zone: str,
                    reach: dict[str, float]) -> shapely.Geometry:
    """The ground a turn crosses: the hull of the end its vehicles leave ``from_zone``'s road
    by and the end they enter ``to_zone``'s by (each zone's direction of travel says which)."""
    ends = []
    for zone_id, leaving in ((from_zone, True), (to_zone, False)):
        zone = roads.zones.zone(zone_id)
        line = roads.network.segments[zone.segment].centreline
        at_end = (zone.direction > 0) == leaving
        ends.append(shapely.Point(line[-1] if at_end else line[0]).buffer(reach[zone.segment]))
    return shapely.convex_hull(shapely.union(*ends))


def road_regions(area: shapely.Geometry | None, camera: NadirCamera,
                 frame_wh: tuple[int, int]) -> tuple[Region, ...] | None:
    """The rectangles of a ``frame_wh`` frame (a view of ``camera``, maybe smaller than its
    resolution) that hold ``area``; () when no road is in view, None for the whole frame."""
    if area is None:
        return None
    w, h = frame_wh
    px_per_camera_px = w / camera.spec.width_px
    cell, cells = _grid(w, h)
    in_view = shapely.transform(area, lambda xy: camera.ground_to_pixel(xy) * px_per_camera_px)
    touched = shapely.intersects(in_view, cells)
    if not touched.any():
        return ()
    grow = math.ceil(REGION_OVERLAP_M / (camera.gsd_m / px_per_camera_px))
    regions = [(max(0, c0 * cell - grow), max(0, r0 * cell - grow),
                min(w, c1 * cell + grow), min(h, r1 * cell + grow))
               for r0, r1, c0, c1 in _slab_boxes(touched)]
    return None if covered_share(regions, frame_wh) > WHOLE_FRAME_SHARE else tuple(regions)


def covered_share(regions: tuple[Region, ...] | list[Region] | None,
                  frame_wh: tuple[int, int]) -> float:
    """The share of a ``frame_wh`` frame that ``regions`` cover (None: all of it)."""
    if regions is None:
        return 1.0
    if not len(regions):
        return 0.0
    return shapely.union_all(shapely.box(*np.array(regions).T)).area / (frame_wh[0] * frame_wh[1])


@functools.lru_cache(maxsize=8)
def _grid(w: int, h: int) -> tuple[int, np.ndarray]:
    """The cell size and the ``(rows, columns)`` cells of a ``w x h`` frame's fixed grid (one
    grid per frame size, made once)."""
    cell = math.ceil(max(w, h) / CELL_FRACTION)
    gx, gy = np.meshgrid(np.arange(math.ceil(w / cell)) * cell,
                         np.arange(math.ceil(h / cell)) * cell)
    return cell, shapely.box(gx, gy, gx + cell, gy + cell)


def _slab_boxes(touched: np.ndarray) -> list[tuple[int, int, int, int]]:
    """The touched cells of each of ``SLABS`` horizontal slabs, boxed, as ``(row0, row1,
    column0, column1)`` (ends exclusive); neighbouring boxes of the same columns merged."""
    rows = touched.shape[0]
    out: list[list[int]] = []
    for k in range(SLABS):
        r0, r1 = k * rows // SLABS, (k + 1) * rows // SLABS
        hit_rows = np.flatnonzero(touched[r0:r1].any(axis=1))
        if not len(hit_rows):
            continue
        hit_columns = np.flatnonzero(touched[r0:r1].any(axis=0))
        box = [r0 + int(hit_rows[0]), r0 + int(hit_rows[-1]) + 1,
               int(hit_columns[0]), int(hit_columns[-1]) + 1]
        if out and out[-1][1] == box[0] and out[-1][2:] == box[2:]:
            out[-1][1] = box[1]
        else:
            out.append(box)
    return [tuple(box) for box in out]
