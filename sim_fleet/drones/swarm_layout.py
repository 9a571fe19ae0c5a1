"""Generated swarms: drones along a corridor, and the topology mapping that links them.

``layout_corridor`` places drones ``uav1..uavN`` on the road's centreline, each camera yawed so
the image's long side (its ``u`` axis) runs along the road, at the one altitude at which the
along-road footprint lengths cover ``[start_s, end_s]`` with ``overlap_m`` between neighbours:
``N * F - (N - 1) * overlap_m = end_s - start_s``. ``build_swarm_mapping`` turns a layout into
the mapping ``handover.swarm_file.parse_swarm`` reads: per neighbour pair and direction of travel,
one directed edge (upstream to downstream) whose polygon is the two nominal footprints
intersected with the half of the road that direction's zones drive on. ``misalign_m`` shifts
each polygon along the road by that distance, with a random sign, to emulate a bad calibration.

Drones in a grid over traffic of any shape: ``sim_fleet.drones.grid_layout``, which shares
the mapping builder here; ``toml_text`` writes any of these mappings as a swarm file.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from shapely.geometry import LineString, Polygon
from shapely.geometry.base import BaseGeometry

from handover.camera import CameraSpec, Pose
from handover.road import RoadFrame
from handover.road_network import RoadNetwork
from handover.swarm_file import parse_swarm
from handover.topology import AgentSpec, Swarm
from handover.zones import DEFAULT_SEGMENT, ZoneSet

DEFAULT_CAMERA = CameraSpec(3840, 2160, 84.0)
DEFAULT_BASE_PORT = 7447
DEFAULT_FOOTPRINT_TOLERANCE_M = 5.0  # parse_swarm's own default
# Decimals of a metre kept in generated coordinates: micrometres, far below any tolerance.
COORD_DECIMALS = 6


class DroneLayout:
    """A layout iterates and indexes like its tuple of ``AgentSpec`` (no endpoints)."""

    agents: tuple[AgentSpec, ...]

    def __iter__(self) -> Iterator[AgentSpec]:
        return iter(self.agents)

    def __len__(self) -> int:
        return len(self.agents)

    def __getitem__(self, index: int) -> AgentSpec:
        return self.agents[index]

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(a.id for a in self.agents)


@dataclass(frozen=True, eq=False)
class CorridorLayout(DroneLayout):
    """Drones along a road.

    ``s_m``: arc length (m) of each drone's nominal position; ``footprint_along_m``: the
    footprint's length along the road (m); ``altitude_m``: the common altitude (m).
    """

    road: RoadFrame
    camera: CameraSpec
    agents: tuple[AgentSpec, ...]
    s_m: tuple[float, ...]
    altitude_m: float
    footprint_along_m: float
    overlap_m: float
    start_s: float
    end_s: float



def layout_corridor(
    road: RoadFrame,
    n_drones: int = 3,
    overlap_m: float = 50.0,
    camera: CameraSpec = DEFAULT_CAMERA,
    start_s: float = 0.0,
    end_s: float | None = None,
) -> CorridorLayout:
    """Drones ``uav1..uav{n_drones}`` evenly along ``road`` covering ``[start_s, end_s]`` (m).

    ``end_s`` defaults to the road's length. ``overlap_m``: along-road overlap (m) of
    neighbouring footprints. Each yaw puts the image ``u`` axis along the chord of the road
    under that footprint, so on a polyline the overlaps hold approximately, exactly on a
    straight road.
    """
    end = road.length_m if end_s is None else end_s
    if isinstance(n_drones, bool) or not isinstance(n_drones, int) or n_drones < 1:
        raise ValueError(f"n_drones must be an integer >= 1, got {n_drones!r}")
    for name, value in (("overlap_m", overlap_m), ("start_s", start_s), ("end_s", end)):
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value!r}")
    if not end > start_s:
        raise ValueError(f"end_s must exceed start_s, got start_s={start_s!r}, end_s={end!r}")
    span = end - start_s
    if not 0.0 <= overlap_m < span:
        raise ValueError(f"overlap_m must be in [0, {span:g}) (the covered length), "
                         f"got {overlap_m!r}")
    along = (span + (n_drones - 1) * overlap_m) / n_drones
    altitude = along / 2.0 / math.tan(math.radians(camera.hfov_deg) / 2.0)
    across = along * camera.height_px / camera.width_px
    if across < road.width_m:
        raise ValueError(f"footprints {across:.1f} m across cannot hold the {road.width_m:g} m "
                         f"road: use fewer drones or a larger overlap")
    s_centres = start_s + along / 2.0 + np.arange(n_drones) * (along - overlap_m)
    agents = []
    for i, s in enumerate(s_centres.tolist()):
        ends = road.to_ground(np.array([s - along / 2.0, s + along / 2.0]), 0.0)
        dx, dy = ends[1] - ends[0]
        centre = road.to_ground(s, 0.0)[0]
        # Image right is (cos yaw, -sin yaw) in ENU: along heading h when yaw = -h.
        yaw = wrap_angle(-math.atan2(dy, dx)) + 0.0  # + 0.0: no negative zero in files
        pose = Pose(float(centre[0]), float(centre[1]), altitude, yaw)
        agents.append(AgentSpec(f"uav{i + 1}", camera, pose))
    return CorridorLayout(road, camera, tuple(agents), tuple(s_centres.tolist()), altitude,
                          along, float(overlap_m), float(start_s), float(end))


def wrap_angle(angle: float) -> float:
    """Angle in (-pi, pi]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def build_swarm_mapping(
    zones: ZoneSet,
    layout: CorridorLayout,
    misalign_m: float = 0.0,
    rng: np.random.Generator | None = None,
    name: str = "corridor",
    base_port: int | None = DEFAULT_BASE_PORT,
    road_margin_m: float = 1.0,
    origin: tuple[float, float, float] | None = None,
    handover: Mapping[str, Any] | None = None,
    network: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The tomllib-shaped mapping of the swarm on ``layout.road`` (see ``handover.topology``).

    Edges: for each direction of travel in zone order, for each neighbour pair in travel order,
    ``upstream -> downstream`` carrying the zones of that direction. Its polygon: both nominal
    footprints intersected with the road halves of those zones, each reaching
    ``road_margin_m`` (m) beyond the road edge. ``misalign_m`` (m) > 0 shifts every polygon
    along the road tangent at its centroid by ``+-misalign_m``, the sign drawn from ``rng``
    per polygon. ``base_port``: agent ``i`` listens on ``tcp/127.0.0.1:<base_port + i>``
    (``None``: no endpoints). ``origin``: ``(lat, lon, alt)``; ``handover``/``network``: the
    pass-through tables.
    """
    road = layout.road
    if not (math.isfinite(misalign_m) and misalign_m >= 0.0):
        raise ValueError(f"misalign_m must be a finite number >= 0, got {misalign_m!r}")
    if misalign_m > 0.0 and rng is None:
        raise ValueError("misalign_m > 0 needs an rng to draw the shift signs")
    if not (math.isfinite(road_margin_m) and road_margin_m >= 0.0):
        raise ValueError(f"road_margin_m must be a finite number >= 0, got {road_margin_m!r}")
    footprints = [a.footprint() for a in layout]
    halves = {side: _road_half(road, side, road_margin_m, layout.footprint_along_m)
              for side in (-1, 1)}
    directions = list(dict.fromkeys(z.direction for z in zones))  # first-seen order
    edges = []
    for direction in directions:
        stream = [z for z in zones if z.direction == direction]
        half = _union([halves[z.side] for z in stream])
        pairs = [(i, i + 1) for i in range(len(layout) - 1)]
        if direction < 0:
            pairs = [(j, i) for i, j in reversed(pairs)]
        for a, b in pairs:
            polygon = single_polygon(footprints[a].intersection(footprints[b]).intersection(half),
                                      f"{layout[a].id}->{layout[b].id}")
            if misalign_m > 0.0:
                polygon = _shift_along(road, polygon, misalign_m * float(rng.choice([-1.0, 1.0])))
            edges.append({"from": layout[a].id, "to": layout[b].id,
                          "zones": [z.id for z in stream], "polygon": polygon_coords(polygon)})
    return swarm_mapping(RoadNetwork.corridor(road), zones, layout.camera, layout.agents, edges,
                    name, base_port, origin, handover, network)


def swarm_mapping(roads: RoadNetwork, zones: ZoneSet, camera: CameraSpec,
             agents: tuple[AgentSpec, ...], edges: list[dict[str, Any]], name: str,
             base_port: int | None, origin: tuple[float, float, float] | None,
             handover: Mapping[str, Any] | None, network: Mapping[str, Any] | None
             ) -> dict[str, Any]:
    """The swarm-file mapping of any layout: its roads, zones, agents (agent ``i`` at
    ``base_port + i``, none without a port) and the edges given."""
    mapping: dict[str, Any] = {
        "swarm": {"name": name},
        "defaults": {"camera": {"width_px": camera.width_px, "height_px": camera.height_px,
                                "hfov_deg": camera.hfov_deg}},
        **_road_tables(roads),
        "zoning": {"lateral_deadband_m": zones.lateral_deadband_m, "cos_min": zones.cos_min},
        "zones": [{"id": z.id, "side": z.side, "direction": z.direction}
                  | ({} if roads.single is not None else {"road": z.segment}) for z in zones],
        "agents": [_agent_table(a, None if base_port is None else base_port + i)
                   for i, a in enumerate(agents)],
        "edges": edges,
    }
    if origin is not None:
        mapping["swarm"]["origin"] = dict(zip(("lat", "lon", "alt"), origin))
    if handover is not None:
        mapping["handover"] = dict(handover)
    if network is not None:
        mapping["network"] = dict(network)
    return mapping


def _road_tables(roads: RoadNetwork) -> dict[str, Any]:
    """``[road]`` for one road of the corridor's name, else ``[[roads]]`` and junctions."""
    def table(frame: RoadFrame) -> dict[str, Any]:
        return {"centreline": np.round(frame.centreline, COORD_DECIMALS).tolist(),
                "width_m": frame.width_m}

    if roads.single is not None and DEFAULT_SEGMENT in roads.segments:
        return {"road": table(roads.single)}
    tables: dict[str, Any] = {"roads": [
        {"id": road_id, **table(frame)} | ({"bounded": False} if road_id in roads.unbounded
                                           else {})
        for road_id, frame in roads.segments.items()]}
    if roads.junctions:
        tables["junctions"] = [{"id": j.id, "movements": [list(m) for m in j.movements]}
                               for j in roads.junctions]
    return tables


def build_swarm(
    zones: ZoneSet,
    layout: CorridorLayout,
    misalign_m: float = 0.0,
    rng: np.random.Generator | None = None,
    footprint_tolerance_m: float | None = None,
    **mapping_kwargs: Any,
) -> Swarm:
    """``parse_swarm(build_swarm_mapping(...))``; the footprint tolerance (m) defaults to
    ``max(5, misalign_m + 1)`` so that shifted polygons still pass the topology check."""
    mapping = build_swarm_mapping(zones, layout, misalign_m, rng, **mapping_kwargs)
    if footprint_tolerance_m is None:
        footprint_tolerance_m = footprint_tolerance(misalign_m)
    return parse_swarm(mapping, footprint_tolerance_m=footprint_tolerance_m)


def footprint_tolerance(misalign_m: float) -> float:
    """Footprint tolerance (m) that lets polygons shifted by ``misalign_m`` pass the check."""
    return max(DEFAULT_FOOTPRINT_TOLERANCE_M, misalign_m + 1.0)


def _agent_table(agent: AgentSpec, port: int | None) -> dict[str, Any]:
    p = agent.pose
    pose = {"x": round(p.x, COORD_DECIMALS), "y": round(p.y, COORD_DECIMALS),
            "altitude_m": round(p.altitude_m, COORD_DECIMALS),
            "yaw_deg": round(math.degrees(p.yaw_rad), COORD_DECIMALS)}
    table: dict[str, Any] = {"id": agent.id, "pose": pose}
    if port is not None:
        table["endpoint"] = f"tcp/127.0.0.1:{port}"
    return table


def _road_half(road: RoadFrame, side: int, margin_m: float, extend_m: float) -> Polygon:
    """The road's half on ``side`` (+1 left), ``margin_m`` beyond its edge, with both end
    segments extended ``extend_m`` (m) so footprints reaching past the ends are covered."""
    pts = road.centreline
    head = pts[0] - extend_m * (pts[1] - pts[0]) / np.linalg.norm(pts[1] - pts[0])
    tail = pts[-1] + extend_m * (pts[-1] - pts[-2]) / np.linalg.norm(pts[-1] - pts[-2])
    line = LineString(np.vstack([head, pts, tail]))
    # Single-sided buffers lie left of the line for a positive distance.
    return line.buffer(side * (road.width_m / 2.0 + margin_m), single_sided=True, cap_style="flat")


def _union(parts: list[BaseGeometry]) -> BaseGeometry:
    out = parts[0]
    for part in parts[1:]:
        out = out.union(part)
    return out


def single_polygon(geometry: BaseGeometry, edge: str) -> Polygon:
    if not isinstance(geometry, Polygon) or geometry.is_empty or geometry.area <= 0.0:
        raise ValueError(f"edge {edge}: the footprints and road half do not overlap in one "
                         f"polygon (got {geometry.geom_type}); increase overlap_m")
    # Drop the collinear vertices the buffer leaves on straight stretches.
    return geometry.simplify(10.0 ** -COORD_DECIMALS, preserve_topology=True)


def _shift_along(road: RoadFrame, polygon: Polygon, shift_m: float) -> Polygon:
    centroid = np.array(polygon.centroid.coords[0])
    s, _ = road.to_road(centroid)
    h = road.tangent_heading(float(s[0]))
    dx, dy = shift_m * math.cos(h), shift_m * math.sin(h)
    return Polygon(np.array(polygon.exterior.coords) + np.array([dx, dy]))


def polygon_coords(polygon: Polygon) -> list[list[float]]:
    """Exterior ring without the closing point, rounded."""
    return np.round(np.array(polygon.exterior.coords[:-1]), COORD_DECIMALS).tolist()


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        if not math.isfinite(value):
            raise ValueError(f"TOML has no {value!r} here")
        return repr(float(value)) if isinstance(value, float) else str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    return "[" + ", ".join(_toml_value(v) for v in value) + "]"


def toml_text(mapping: Mapping[str, Any]) -> str:
    """TOML of a swarm-file-shaped mapping: top-level tables and arrays of tables."""
    lines: list[str] = []
    for key, value in mapping.items():
        if isinstance(value, Mapping):
            lines += ["", f"[{key}]", *(f"{k} = {_toml_value(v)}" for k, v in value.items())]
        elif isinstance(value, list) and value and all(isinstance(v, Mapping) for v in value):
            for item in value:
                lines += ["", f"[[{key}]]", *(f"{k} = {_toml_value(v)}" for k, v in item.items())]
        else:
            lines.insert(0, f"{key} = {_toml_value(value)}")
    return "\n".join(lines).lstrip("\n") + "\n"
