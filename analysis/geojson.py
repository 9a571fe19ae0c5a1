"""The swarm's map as GeoJSON: drone footprints, overlap polygons, zones, trajectories.

Features carry ``properties.kind``: ``footprint`` (a drone's nominal ground footprint),
``overlap`` (an edge's calibrated polygon, where its handovers happen), ``zone`` (the road
half a zone's traffic drives on, over the covered span) and ``trajectory`` (a global ID's
LineString, with its first and last time and the drones that saw it; an ID seen at one
position only has none).

With a swarm origin the coordinates are WGS84 longitude, latitude (RFC 7946). Without one
they are the swarm's local ENU metres, and the collection says so in its foreign member
``"skyrelay_frame": "local ENU metres"``: the file is then a valid GeoJSON structure that GIS
tools will not place on the globe.
"""

from __future__ import annotations

import numpy as np

from analysis.global_tracks import GlobalTrajectories
from analysis.od import covered_span
from handover.zones import Zone
from handover.geodesy import enu_to_geodetic
from handover.topology import Swarm

ZONE_STEP_M = 10.0  # vertex spacing of a zone's outline along the road
LONLAT_DECIMALS = 8  # ~1 mm
METRE_DECIMALS = 3


def _coords(xy: np.ndarray, swarm: Swarm) -> list[list[float]]:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if swarm.origin is None:
        return np.round(xy, METRE_DECIMALS).tolist()
    lat, lon, _ = enu_to_geodetic(xy[:, 0], xy[:, 1], np.zeros(len(xy)), swarm.origin)
    return np.round(np.column_stack([lon, lat]), LONLAT_DECIMALS).tolist()


def _ring(xy: np.ndarray, swarm: Swarm) -> list[list[float]]:
    """A closed, counter-clockwise ring (RFC 7946's winding for exteriors)."""
    xy = np.asarray(xy, dtype=float)
    if np.allclose(xy[0], xy[-1]):
        xy = xy[:-1]
    x, y = xy[:, 0], xy[:, 1]
    if np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y) < 0:  # clockwise
        xy = xy[::-1]
    ring = _coords(xy, swarm)
    return ring + [ring[0]]


def _feature(geometry: dict, **properties) -> dict:
    return {"type": "Feature", "geometry": geometry, "properties": properties}


def zone_outline(swarm: Swarm, zone: Zone) -> np.ndarray:
    """The zone's half of its road (both halves for a zone of either side), as a polygon
    ``(N, 2)``: over the drones' covered span on a corridor, the whole road in a network."""
    road = swarm.roads.frame(zone.segment)
    s0, s1 = covered_span(swarm) if swarm.roads.single is not None else (0.0, road.length_m)
    s = np.linspace(s0, s1, max(2, int(np.ceil((s1 - s0) / ZONE_STEP_M)) + 1))
    half = road.width_m / 2.0
    inner = road.to_ground(s, 0.0 if zone.side else -half)
    outer = road.to_ground(s, (zone.side or 1) * half)
    return np.vstack([inner, outer[::-1]])


def swarm_geojson(swarm: Swarm, trajectories: GlobalTrajectories | None = None) -> dict:
    features = []
    for agent in sorted(swarm.agents):
        outline = np.asarray(swarm.footprint(agent).exterior.coords)
        features.append(_feature({"type": "Polygon", "coordinates": [_ring(outline, swarm)]},
                                 kind="footprint", drone=agent))
    for edge in swarm.edges:
        outline = np.asarray(edge.polygon.exterior.coords)
        features.append(_feature({"type": "Polygon", "coordinates": [_ring(outline, swarm)]},
                                 kind="overlap", edge=edge.name, zones=list(edge.zones)))
    for zone in swarm.zones:
        if zone.segment in swarm.roads.unbounded:
            continue  # a motion frame's zone is a heading, not a stretch of road
        outline = zone_outline(swarm, zone)
        features.append(_feature({"type": "Polygon", "coordinates": [_ring(outline, swarm)]},
                                 kind="zone", zone=zone.id, direction=zone.direction))
    if trajectories is not None:
        tr = trajectories
        for gid, a, b in tr.spans():
            line = _coords(np.column_stack([tr.x[a:b], tr.y[a:b]]), swarm)
            if len({tuple(p) for p in line}) < 2:
                continue  # a LineString needs two distinct positions
            features.append(_feature(
                {"type": "LineString", "coordinates": line}, kind="trajectory", gid=gid,
                t_start=float(tr.t[a]), t_end=float(tr.t[b - 1]),
                drones=sorted(set(tr.drone[a:b].tolist()))))
    collection = {"type": "FeatureCollection", "features": features}
    if swarm.origin is None:
        collection["skyrelay_frame"] = "local ENU metres"
    return collection
