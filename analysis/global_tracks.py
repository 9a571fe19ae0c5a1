"""Global trajectories: every drone's local tracks joined by the global IDs they ended up with.

    per drone, per frame: (local id, ground x/y, speed, heading, moving)  +  local id -> global ID
        -> one row per (global ID, time): the sighting of the drone that sees it deepest inside
           its footprint (nearest its nominal centre; in an overlap both drones see the vehicle)
        -> road frame (s, d), lane, compass heading, km/h, lat/lon when the swarm has an origin

Lanes are counted from the right edge of the carriageway in the direction of travel, 0 the
rightmost (the ground truth's convention), ``lane_width_m`` wide; ``-1`` is off the road (a
side road, a car park), where ``|d|`` exceeds half the road width plus ``OFF_ROAD_MARGIN_M``.
A road of one direction (a map's edge: its only zone takes either side) has its lanes across
its whole width, as many as fit to the nearest whole lane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from handover.geodesy import bearing_deg, enu_to_geodetic
from handover.topology import Swarm

MPS_TO_KMH = 3.6
DEFAULT_LANE_WIDTH_M = 3.5
OFF_ROAD_MARGIN_M = 3.0  # |d| beyond the road edge by more than this: off the road
OFF_ROAD_LANE = -1


@dataclass(frozen=True, eq=False)
class TrackRows:
    """Local track rows of any number of drones, one per track per frame, each with the global
    ID its track ended up with (``""``: none). Columns of equal length."""

    drone: np.ndarray  # str
    t: np.ndarray  # s
    local_id: np.ndarray  # int64
    gid: np.ndarray  # str
    x: np.ndarray  # ground m
    y: np.ndarray
    speed_mps: np.ndarray
    heading_rad: np.ndarray  # ENU, atan2(dy, dx)
    moving: np.ndarray  # bool

    def __post_init__(self) -> None:
        kinds = {"drone": np.str_, "gid": np.str_, "local_id": np.int64, "moving": bool}
        n = len(np.asarray(self.t))
        for f in fields(self):
            column = np.asarray(getattr(self, f.name), dtype=kinds.get(f.name, np.float64))
            if column.shape != (n,):
                raise ValueError(f"track rows column {f.name} has shape {column.shape}, "
                                 f"want ({n},)")
            object.__setattr__(self, f.name, column)
        for name in ("t", "x", "y", "speed_mps", "heading_rad"):
            bad = ~np.isfinite(getattr(self, name))
            if bad.any():
                raise ValueError(f"track rows column {name} is not finite at row "
                                 f"{int(np.flatnonzero(bad)[0])}")

    def __len__(self) -> int:
        return len(self.t)

    @classmethod
    def concat(cls, parts: list[TrackRows]) -> TrackRows:
        if not parts:
            return cls(*([np.zeros(0)] * len(fields(cls))))
        return cls(**{f.name: np.concatenate([getattr(p, f.name) for p in parts])
                      for f in fields(cls)})


@dataclass(frozen=True, eq=False)
class GlobalTrajectories:
    """One row per global ID and time, sorted by (gid, t). ``lat``/``lon`` are None when the
    swarm has no origin. ``heading_deg``: compass bearing, 0 = north, clockwise."""

    gid: np.ndarray
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    s: np.ndarray  # road frame, m
    d: np.ndarray  # m, left of increasing s > 0
    speed_kmh: np.ndarray
    heading_deg: np.ndarray
    lane: np.ndarray  # int64, OFF_ROAD_LANE off the road
    moving: np.ndarray
    drone: np.ndarray
    lat: np.ndarray | None = None
    lon: np.ndarray | None = None
    road: np.ndarray | None = None  # str: the road each sighting lies on (not exported)

    def __len__(self) -> int:
        return len(self.t)

    def gids(self) -> list[str]:
        return list(dict.fromkeys(self.gid.tolist()))

    def spans(self) -> list[tuple[str, int, int]]:
        """``(gid, first row, end row)`` of each global ID, in row order."""
        if len(self) == 0:
            return []
        starts = np.flatnonzero(np.r_[True, self.gid[1:] != self.gid[:-1]])
        ends = np.r_[starts[1:], len(self)]
        return [(str(self.gid[a]), int(a), int(b)) for a, b in zip(starts, ends)]

    def columns(self) -> dict[str, np.ndarray]:
        """The export columns, in order (lat/lon only with an origin)."""
        out = {"gid": self.gid, "t": self.t, "x": self.x, "y": self.y}
        if self.lat is not None:
            out |= {"lat": self.lat, "lon": self.lon}
        return out | {"s": self.s, "d": self.d, "speed_kmh": self.speed_kmh,
                      "heading_deg": self.heading_deg, "lane": self.lane,
                      "moving": self.moving, "drone": self.drone}


def lane_of(d: np.ndarray, road_width_m: float,
            lane_width_m: float = DEFAULT_LANE_WIDTH_M) -> np.ndarray:
    """Lane index per lateral offset ``d`` (m): 0 rightmost of its direction, -1 off road."""
    if not (math.isfinite(lane_width_m) and 0.0 < lane_width_m <= road_width_m / 2.0):
        raise ValueError(f"lane width must be in (0, half the road width {road_width_m / 2:g}] "
                         f"m, got {lane_width_m!r}")
    half = road_width_m / 2.0
    lanes_per_side = max(1, int(half // lane_width_m))
    from_edge = half - np.abs(np.asarray(d, dtype=float))
    lane = np.clip(np.floor(from_edge / lane_width_m), 0, lanes_per_side - 1).astype(np.int64)
    return np.where(from_edge < -OFF_ROAD_MARGIN_M, OFF_ROAD_LANE, lane)


def one_way_lane_of(d: np.ndarray, road_width_m: float, direction: int,
                    lane_width_m: float = DEFAULT_LANE_WIDTH_M) -> np.ndarray:
    """Lane index per lateral offset ``d`` (m) on a road whose traffic all goes one
    ``direction`` (+1 towards increasing ``s``): 0 rightmost, -1 off the road."""
    if not (math.isfinite(lane_width_m) and lane_width_m > 0.0):
        raise ValueError(f"lane width must be a positive number of m, got {lane_width_m!r}")
    lanes = max(1, round(road_width_m / lane_width_m))
    half = road_width_m / 2.0
    from_edge = half + direction * np.asarray(d, dtype=float)  # right is -d going up s
    lane = np.clip(np.floor(from_edge / (road_width_m / lanes)), 0, lanes - 1).astype(np.int64)
    return np.where(np.abs(d) > half + OFF_ROAD_MARGIN_M, OFF_ROAD_LANE, lane)


def _lanes(swarm: Swarm, road_id: str, frame, d: np.ndarray, lane_width_m: float) -> np.ndarray:
    streams = [z for z in swarm.zones if z.segment == road_id]
    if len(streams) == 1 and streams[0].side == 0:
        return one_way_lane_of(d, frame.width_m, streams[0].direction, lane_width_m)
    return lane_of(d, frame.width_m, lane_width_m)


def _on_roads(swarm: Swarm, x: np.ndarray, y: np.ndarray, heading: np.ndarray,
              speed: np.ndarray, lane_width_m: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``s``, ``d`` (m) on the road each sighting lies on, its lane there (-1 off the road,
    or on a motion frame, which has no lanes) and the road's id."""
    where = swarm.map.locate(np.column_stack([x, y]), heading,
                             speed >= swarm.handover.heading_min_speed_mps)
    lane = np.full(len(x), OFF_ROAD_LANE, dtype=np.int64)
    for g, (road_id, frame) in enumerate(swarm.roads.segments.items()):
        on = where.segment == g
        if on.any() and road_id not in swarm.roads.unbounded:
            lane[on] = _lanes(swarm, road_id, frame, where.d[on], lane_width_m)
    road = np.array(list(swarm.roads.segments), dtype=np.str_)[where.segment]
    return where.s, where.d, lane, road


def global_trajectories(rows: TrackRows, swarm: Swarm,
                        lane_width_m: float = DEFAULT_LANE_WIDTH_M) -> GlobalTrajectories:
    """Join ``rows`` by global ID (rows without one are dropped), one sighting per time."""
    keep = rows.gid != ""
    centre = {a: (spec.pose.x, spec.pose.y) for a, spec in swarm.agents.items()}
    unknown = sorted(set(rows.drone[keep].tolist()) - set(centre))
    if unknown:
        raise ValueError(f"track rows of drones not in swarm {swarm.name!r}: {unknown}")
    idx = np.flatnonzero(keep)
    cx = np.array([centre[a][0] for a in rows.drone[idx]]).reshape(-1)
    cy = np.array([centre[a][1] for a in rows.drone[idx]]).reshape(-1)
    depth = np.hypot(rows.x[idx] - cx, rows.y[idx] - cy)
    # Sort by (gid, t, distance from the centre): the first row of each (gid, t) is kept.
    order = idx[np.lexsort((depth, rows.t[idx], rows.gid[idx]))]
    gid, t = rows.gid[order], rows.t[order]
    first = np.r_[True, (gid[1:] != gid[:-1]) | (t[1:] != t[:-1])] if len(order) else np.zeros(
        0, bool)
    sel = order[first]
    x, y = rows.x[sel], rows.y[sel]
    s, d, lane, road = _on_roads(swarm, x, y, rows.heading_rad[sel], rows.speed_mps[sel],
                           lane_width_m)
    lat = lon = None
    if swarm.origin is not None:
        lat, lon, _ = enu_to_geodetic(x, y, np.zeros(len(sel)), swarm.origin)
    return GlobalTrajectories(
        gid=rows.gid[sel], t=rows.t[sel], x=x, y=y, s=s, d=d,
        speed_kmh=rows.speed_mps[sel] * MPS_TO_KMH,
        heading_deg=np.asarray(bearing_deg(rows.heading_rad[sel]), dtype=float),
        lane=lane, moving=rows.moving[sel],
        drone=rows.drone[sel], lat=lat, lon=lon, road=road)
