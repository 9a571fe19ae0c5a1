"""Gates of a road network: where its roads enter and leave the drones' coverage.

On a corridor the gates are the covered road's two ends and its side roads
(``analysis.od``). On a network of several roads a vehicle enters and leaves the covered
area wherever a road crosses the edge of the drones' nominal footprints (their union), or
where a road begins or ends inside it with no road joining it there (the map's own edge, a
car park). Those points, both directions of one street merged when they lie within
``arm_merge_m`` of each other, are the gates: one per arm of a crossroads or a roundabout,
named by the compass direction from the coverage's centre ("north arm").

A trajectory's first (last) sighting within ``gate_depth_m`` of a gate's point entered
(left) there; anywhere else its end is unknown, as on the corridor.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import LineString, Point
from shapely.ops import unary_union

from handover.topology import Swarm

ARM_MERGE_M = 30.0  # m: crossings closer than this are one street's two directions
COMPASS = ("north", "north-east", "east", "south-east", "south", "south-west", "west",
           "north-west")


@dataclass(frozen=True)
class ArmGate:
    """Where roads cross the edge of the coverage: its name and ground point (m)."""

    name: str
    x: float
    y: float


def coverage(swarm: Swarm):
    """The union of the drones' nominal footprints (a shapely geometry)."""
    return unary_union([swarm.footprint(agent) for agent in sorted(swarm.agents)])


def _joined_ends(swarm: Swarm) -> set[tuple[str, int]]:
    """``(road, 0)`` for a road some movement enters, ``(road, -1)`` for one it leaves."""
    segment = {z.id: z.segment for z in swarm.zones}
    joined = set()
    for junction in swarm.roads.junctions:
        for from_zone, to_zone in junction.movements:
            joined |= {(segment[from_zone], -1), (segment[to_zone], 0)}
    return joined


def _crossings(swarm: Swarm, area) -> list[tuple[float, float]]:
    """Points where a bounded road enters or leaves ``area``, and its unjoined ends in it."""
    joined = _joined_ends(swarm)
    points: list[tuple[float, float]] = []
    for road_id, frame in swarm.roads.segments.items():
        if road_id in swarm.roads.unbounded:
            continue
        line = frame.centreline
        cut = LineString(line).intersection(area.boundary)
        points += [(p.x, p.y) for p in getattr(cut, "geoms", [cut]) if isinstance(p, Point)]
        for end in (0, -1):
            if (road_id, end) not in joined and shapely.contains_xy(area, *line[end]):
                points.append((float(line[end][0]), float(line[end][1])))
    return points


def _merge(points: list[tuple[float, float]], radius_m: float) -> list[np.ndarray]:
    """Groups of points chained within ``radius_m`` of each other (single linkage)."""
    pts = np.array(points, dtype=float).reshape(-1, 2)
    group = np.arange(len(pts))
    for i in range(len(pts)):
        near = np.flatnonzero(np.hypot(*(pts - pts[i]).T) <= radius_m)
        group[np.isin(group, group[near])] = group[i]
    return [pts[group == g] for g in dict.fromkeys(group.tolist())]


def _compass(dx: float, dy: float) -> str:
    bearing = math.degrees(math.atan2(dx, dy)) % 360.0
    return COMPASS[round(bearing / 45.0) % 8]


def arm_gates(swarm: Swarm, arm_merge_m: float = ARM_MERGE_M) -> tuple[ArmGate, ...]:
    """The network's gates, sorted by bearing from the coverage's centre (north first)."""
    area = coverage(swarm)
    centre = area.centroid
    groups = [g.mean(axis=0) for g in _merge(_crossings(swarm, area), arm_merge_m)]
    groups.sort(key=lambda p: math.atan2(p[0] - centre.x, p[1] - centre.y) % (2 * math.pi))
    words = [_compass(p[0] - centre.x, p[1] - centre.y) for p in groups]
    count = Counter(words)
    gates = []
    for word, p in zip(words, groups):
        name = f"{word} arm" if count[word] == 1 else f"{word} arm at ({p[0]:.0f}, {p[1]:.0f})"
        gates.append(ArmGate(name, float(p[0]), float(p[1])))
    return tuple(gates)


def gate_near(x: float, y: float, gates: tuple[ArmGate, ...], depth_m: float) -> str | None:
    """The nearest gate within ``depth_m`` of ``(x, y)``, or None."""
    best = min(((math.hypot(x - g.x, y - g.y), g.name) for g in gates), default=None)
    return best[1] if best is not None and best[0] <= depth_m else None
