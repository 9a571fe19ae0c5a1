"""The swarm file: a plain mapping parsed into a validated ``handover.topology.Swarm``.

``parse_swarm(mapping)`` builds a validated ``Swarm`` from the plain mapping that
``tomllib`` returns (this module does no file I/O; ``agent.config.load_swarm_file`` reads
the file). Every problem raises ``TopologyError`` naming the bad thing by its path
(``edges[1].polygon``). Layout of the swarm file::

    [swarm]
    name = "corridor"                  # used in key expressions: letters, digits, _ . -
    origin = { lat = 35.1856, lon = 33.3823, alt = 160.0 }  # optional ENU origin (alt: 0)
    gaps = ["uav2"]                    # optional: stations that may be left empty; their
                                       # neighbours hand over across them (docs/relief.md)

    [defaults]
    detector = "bundled"               # optional default of every agent's detector

    [defaults.camera]                  # optional defaults for every agent's camera
    width_px = 3840
    height_px = 2160
    hfov_deg = 84.0

    [road]                             # centreline in ground metres (local ENU)
    centreline = [[0.0, 0.0], [500.0, 0.0]]
    width_m = 14.0

    # Or a road network instead of [road]: segments by id, and junctions whose movements
    # say which zone a vehicle may turn into (zones then name their road):
    # [[roads]]
    # id = "main"
    # centreline = [[0.0, 0.0], [200.0, 0.0]]
    # width_m = 14.0
    # bounded = false                  # optional: a frame that holds everywhere, no edges
    # [[junctions]]
    # id = "j1"
    # movements = [["main_east", "side_north"], ["side_south", "main_east"]]

    [zoning]                           # optional, classification parameters
    lateral_deadband_m = 1.0           # near the centreline, side is decided by heading
    cos_min = 0.0                      # cos(heading - road tangent) * direction > cos_min

    [[zones]]
    id = "eastbound"
    side = -1                          # right of the centreline (d < 0); 0: either side
    direction = 1                      # towards increasing s
    # road = "main"                    # its road in a network (default: the one [road])

    [[zones]]
    id = "westbound"
    side = 1
    direction = -1

    [[agents]]
    id = "uav1"
    pose = { x = 100.0, y = 0.0, altitude_m = 110.0, yaw_deg = 0.0 }  # nominal; yaw: MAVLink
    endpoint = "tcp/127.0.0.1:7447"    # optional zenoh listen endpoint
    # camera = { hfov_deg = 80.0 }     # optional, overrides defaults.camera key by key
    # detector = "yolo:visdrone.onnx"  # optional: "bundled", "motion" or "yolo:PATH.onnx"
                                       # (a relative PATH is from the swarm file's folder)
    # relieves = "uav2"                # optional: a drone that may take over that station
                                       # (docs/relief.md); its edges are derived

    [[edges]]                          # optional: the directed edge from -> to
    from = "uav1"
    to = "uav2"
    zones = ["eastbound"]              # zones whose traffic flows from -> to
    polygon = [[150.0, -7.0], [200.0, -7.0], [200.0, 0.0], [150.0, 0.0]]  # ground overlap

    [handover]                         # optional: HandoverParams, parsed here (Swarm.handover)
    [network]                          # optional, passed through as Swarm.network
    [telemetry]                        # optional, passed through as Swarm.telemetry:
                                       # key_file, max_pose_age_s, first_pose_wait_s

Polygons may be non-convex; they must be simple (not self-intersecting), have a non-zero
area and lie inside the nominal footprints of both drones of their edge, give or take
``footprint_tolerance_m``. Unknown keys are rejected everywhere except inside the
pass-through ``[network]`` and ``[telemetry]`` tables (the protocol layer and the agent
parse them).
"""

from __future__ import annotations

import copy
import difflib
import math
from collections.abc import Mapping
from collections.abc import Set as AbstractSet
from typing import Any

import numpy as np
from shapely.geometry import Polygon

from handover.params import HandoverParams
from handover.camera import CameraSpec, Pose
from handover.road import RoadFrame
from handover.road_network import Junction, RoadNetwork
from handover.topology import AgentSpec, Edge, Swarm, TopologyError, check_origin
from handover.zones import DEFAULT_SEGMENT, Zone, ZoneSet


def parse_swarm(mapping: Mapping[str, Any], *, footprint_tolerance_m: float = 5.0) -> Swarm:
    """Build a ``Swarm`` from a tomllib-shaped mapping (see the module docstring)."""
    top = _table(
        mapping,
        "the swarm file",
        required={"swarm", "zones", "agents"},
        optional={"road", "roads", "junctions", "defaults", "zoning", "edges", "handover",
                  "network", "telemetry"},
    )
    head = _table(top["swarm"], "swarm", required={"name"}, optional={"origin", "gaps"})
    name = _string(head, "name", "swarm")
    origin = _origin(head["origin"]) if "origin" in head else None
    gaps = head.get("gaps", [])
    if not isinstance(gaps, list) or not all(isinstance(g, str) for g in gaps):
        raise TopologyError(f"swarm.gaps must be an array of agent ids, got {gaps!r}")
    roads = _roads(top)

    zoning = _table(top.get("zoning", {}), "zoning", optional={"lateral_deadband_m", "cos_min"})
    zone_list = [_zone(t, f"zones[{i}]") for i, t in enumerate(_array(top["zones"], "zones"))]
    zones = _build("zones", ZoneSet, zone_list, **{k: _number(zoning, k, "zoning") for k in zoning})

    defaults = _table(top.get("defaults", {}), "defaults", optional={"camera", "detector"})
    default_camera = _table(defaults.get("camera", {}), "defaults.camera", optional=_CAMERA_KEYS)
    default_detector = _string(defaults, "detector", "defaults") if "detector" in defaults else None
    agents: dict[str, AgentSpec] = {}
    for i, t in enumerate(_array(top["agents"], "agents")):
        spec = _agent(t, f"agents[{i}]", default_camera, default_detector)
        if spec.id in agents:
            first = list(agents).index(spec.id)
            raise TopologyError(f"agents[{i}].id {spec.id!r} duplicates agents[{first}].id")
        agents[spec.id] = spec

    edges = tuple(
        _edge(t, f"edges[{i}]")
        for i, t in enumerate(_array(top.get("edges", []), "edges", allow_empty=True))
    )
    handover = _handover(_table(top.get("handover", {}), "handover", passthrough=True))
    network = copy.deepcopy(dict(_table(top.get("network", {}), "network", passthrough=True)))
    telemetry = copy.deepcopy(dict(_table(top.get("telemetry", {}), "telemetry",
                                          passthrough=True)))
    args = (name, origin, roads, zones, agents, edges, handover, network, footprint_tolerance_m)
    return Swarm(*args, telemetry=telemetry, gaps=tuple(gaps))


_CAMERA_KEYS = {"width_px", "height_px", "hfov_deg"}


def _handover(table: Mapping[str, Any]) -> HandoverParams:
    try:
        return HandoverParams.from_mapping(dict(table))
    except (ValueError, TypeError) as e:
        raise TopologyError(f"[handover] {e}") from e


def _build(path: str, cls: type, *args: Any, **kwargs: Any) -> Any:
    """Construct ``cls``, prefixing its validation error with ``path``."""
    try:
        return cls(*args, **kwargs)
    except ValueError as e:
        raise TopologyError(f"{path}: {e}") from e


def _type_name(value: object) -> str:
    return {dict: "a table", list: "an array", str: "a string", bool: "a boolean"}.get(
        type(value), type(value).__name__
    )


def _table(
    value: object,
    path: str,
    required: AbstractSet[str] = frozenset(),
    optional: AbstractSet[str] = frozenset(),
    passthrough: bool = False,
) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise TopologyError(f"{path} must be a table, got {_type_name(value)}")
    if passthrough:
        return value
    known = required | optional
    for key in value:
        if key not in known:
            hint = difflib.get_close_matches(str(key), sorted(known), n=1)
            did_you_mean = f"; did you mean {hint[0]!r}?" if hint else ""
            raise TopologyError(
                f"unknown key {key!r} in {path} (expected: {', '.join(sorted(known))})"
                f"{did_you_mean}"
            )
    for key in sorted(required):
        if key not in value:
            raise TopologyError(f"missing field {_join(path, key)}")
    return value


def _join(path: str, key: str) -> str:
    return key if path == "the swarm file" else f"{path}.{key}"


def _array(value: object, path: str, allow_empty: bool = False) -> list[Any]:
    if not isinstance(value, list):
        raise TopologyError(f"{path} must be an array of tables, got {_type_name(value)}")
    if not value and not allow_empty:
        raise TopologyError(f"{path} is empty: at least one is needed")
    return value


def _number(table: Mapping[str, Any], key: str, path: str) -> float:
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TopologyError(f"{_join(path, key)} must be a number, got {_type_name(value)}")
    if not math.isfinite(value):
        raise TopologyError(f"{_join(path, key)} must be finite, got {value!r}")
    return float(value)


def _integer(table: Mapping[str, Any], key: str, path: str) -> int:
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int):
        raise TopologyError(f"{_join(path, key)} must be an integer, got {_type_name(value)}")
    return value


def _string(table: Mapping[str, Any], key: str, path: str) -> str:
    value = table[key]
    if not isinstance(value, str):
        raise TopologyError(f"{_join(path, key)} must be a string, got {_type_name(value)}")
    return value


def _points(value: object, path: str, min_points: int) -> np.ndarray:
    """An array of ``[x, y]`` number pairs, as ``(N, 2)`` floats."""
    if not isinstance(value, list):
        raise TopologyError(
            f"{path} must be an array of [x, y] number pairs, got {_type_name(value)}"
        )
    for i, pt in enumerate(value):
        if not (isinstance(pt, list) and len(pt) == 2):
            raise TopologyError(f"{path}[{i}] must be an [x, y] pair, got {pt!r}")
        if any(isinstance(c, bool) or not isinstance(c, (int, float)) for c in pt):
            raise TopologyError(f"{path}[{i}] must hold two numbers, got {pt!r}")
        if not all(math.isfinite(c) for c in pt):
            raise TopologyError(f"{path}[{i}] must be finite, got {pt!r}")
    pts = np.array(value, dtype=float).reshape(-1, 2)
    if len(pts) < min_points:
        raise TopologyError(f"{path} has {len(pts)} points, at least {min_points} are needed")
    return pts


def _origin(value: object) -> tuple[float, float, float]:
    t = _table(value, "swarm.origin", required={"lat", "lon"}, optional={"alt"})
    alt = _number(t, "alt", "swarm.origin") if "alt" in t else 0.0
    return check_origin(
        (_number(t, "lat", "swarm.origin"), _number(t, "lon", "swarm.origin"), alt)
    )


def _roads(top: Mapping[str, Any]) -> RoadNetwork:
    """``[road]`` (a corridor) or ``[[roads]]`` with optional ``[[junctions]]``."""
    if "road" in top and "roads" in top:
        raise TopologyError("the swarm file has both [road] and [[roads]]: keep one (one road, "
                            "or a road network)")
    if "road" not in top and "roads" not in top:
        raise TopologyError("missing field road: the swarm file needs [road] (one road) or "
                            "[[roads]] (a road network)")
    if "road" in top:
        if "junctions" in top:
            raise TopologyError("[[junctions]] needs a road network ([[roads]]), not [road]")
        return RoadNetwork.corridor(_road(top["road"], "road", with_id=False)[1])
    segments: dict[str, RoadFrame] = {}
    unbounded = set()
    for i, value in enumerate(_array(top["roads"], "roads")):
        road_id, frame = _road(value, f"roads[{i}]", with_id=True)
        if road_id in segments:
            raise TopologyError(f"roads[{i}].id {road_id!r} is already a road")
        segments[road_id] = frame
        bounded = value.get("bounded", True)
        if not isinstance(bounded, bool):
            raise TopologyError(f"roads[{i}].bounded must be true or false, got "
                                f"{_type_name(bounded)}")
        if not bounded:
            unbounded.add(road_id)
    junctions = []
    for i, value in enumerate(_array(top.get("junctions", []), "junctions", allow_empty=True)):
        path = f"junctions[{i}]"
        t = _table(value, path, required={"id", "movements"})
        movements = t["movements"]
        if not isinstance(movements, list):
            raise TopologyError(f"{path}.movements must be an array of [from zone, to zone] "
                                f"pairs, got {_type_name(movements)}")
        junctions.append(_build(path, Junction, _string(t, "id", path), tuple(movements)))
    return _build("roads", RoadNetwork, segments, tuple(junctions), frozenset(unbounded))


def _road(value: object, path: str, with_id: bool) -> tuple[str, RoadFrame]:
    t = _table(value, path, required={"centreline", "width_m"} | ({"id"} if with_id else set()),
               optional={"bounded"} if with_id else set())
    road_id = _string(t, "id", path) if with_id else DEFAULT_SEGMENT
    centreline = _points(t["centreline"], f"{path}.centreline", 2)
    return road_id, _build(path, RoadFrame, centreline, _number(t, "width_m", path))


def _zone(value: object, path: str) -> Zone:
    t = _table(value, path, required={"id", "side", "direction"}, optional={"road"})
    fields = (_string(t, "id", path), _integer(t, "side", path), _integer(t, "direction", path))
    road = _string(t, "road", path) if "road" in t else DEFAULT_SEGMENT
    return _build(path, Zone, *fields, road)


def _agent(value: object, path: str, default_camera: Mapping[str, Any],
           default_detector: str | None) -> AgentSpec:
    t = _table(value, path, required={"id", "pose"},
               optional={"camera", "endpoint", "detector", "relieves"})
    agent_id = _string(t, "id", path)

    cam_path = f"{path}.camera"
    cam = {**default_camera, **_table(t.get("camera", {}), cam_path, optional=_CAMERA_KEYS)}
    missing = sorted(_CAMERA_KEYS - cam.keys())
    if missing:
        raise TopologyError(
            f"missing field {cam_path}.{missing[0]} (and no defaults.camera.{missing[0]})"
        )
    size = (_integer(cam, "width_px", cam_path), _integer(cam, "height_px", cam_path))
    camera = _build(cam_path, CameraSpec, *size, _number(cam, "hfov_deg", cam_path))

    pose_path = f"{path}.pose"
    p = _table(t["pose"], pose_path, required={"x", "y", "altitude_m"}, optional={"yaw_deg"})
    yaw_deg = _number(p, "yaw_deg", pose_path) if "yaw_deg" in p else 0.0
    xyz = (_number(p, key, pose_path) for key in ("x", "y", "altitude_m"))
    pose = _build(pose_path, Pose, *xyz, math.radians(yaw_deg))

    endpoint = _string(t, "endpoint", path) if "endpoint" in t else None
    detector = _string(t, "detector", path) if "detector" in t else default_detector
    relieves = _string(t, "relieves", path) if "relieves" in t else None
    return _build(path, AgentSpec, agent_id, camera, pose, endpoint, detector, relieves)


def _edge(value: object, path: str) -> Edge:
    t = _table(value, path, required={"from", "to", "zones", "polygon"})
    source = _string(t, "from", path)
    target = _string(t, "to", path)
    zones = t["zones"]
    if not isinstance(zones, list) or not all(isinstance(z, str) for z in zones):
        raise TopologyError(f"{path}.zones must be an array of zone id strings, got {zones!r}")
    pts = _points(t["polygon"], f"{path}.polygon", 3)
    if len(pts) > 3 and np.array_equal(pts[0], pts[-1]):
        pts = pts[:-1]  # an explicitly closed ring
    if len(pts) < 3:
        raise TopologyError(f"{path}.polygon has {len(pts)} distinct points, at least 3 needed")
    return _build(path, Edge, source, target, Polygon(pts), tuple(zones))
