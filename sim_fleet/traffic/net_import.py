"""A road network from a map: a SUMO ``.net.xml``, or an OpenStreetMap extract via netconvert.

Every edge that motor vehicles may use becomes a road segment: its centreline the middle of
its lanes, its width theirs together, one zone on it (either side, travelling its way: a
SUMO edge is one direction of a street). Every connection between two such edges is a
junction movement, and so is a chain of connections through edges shorter than
``chain_m`` in all (the short pieces a junction of a real map is cut into), so a vehicle
that crosses them between two drones' views is still handed over.

Coordinates come out in the swarm's ENU ground frame: a georeferenced network (any
``projParameter`` PROJ knows: OSM imports are UTM) goes through latitude and longitude to
the ``origin`` given, by default the centre of the network; a network without a projection
keeps its own metres.
"""

from __future__ import annotations

import math
import re
import subprocess
import tempfile
import xml.etree.ElementTree as ET
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from handover.geodesy import geodetic_to_enu
from handover.road import RoadFrame
from handover.road_network import Junction, RoadNetwork
from handover.zones import ID_PATTERN, Zone, ZoneSet
from sim_fleet.traffic.network import NETCONVERT_TIMEOUT_S, netconvert_binary

DEFAULT_LANE_WIDTH_M = 3.2  # SUMO's default where a lane names no width
CHAIN_M = 60.0  # movements may chain through edges this short in all
MOTOR_CLASSES = ("passenger", "truck", "bus", "delivery")
# What netconvert is asked for an OSM extract: roads for motor vehicles, junctions joined as
# a survey sees them (one junction, not a cluster of nodes), signals and roundabouts guessed.
NETCONVERT_OSM_OPTIONS = (
    "--keep-edges.by-vclass", "passenger", "--remove-edges.isolated", "true",
    "--junctions.join", "true", "--roundabouts.guess", "true", "--tls.guess-signals", "true",
    "--geometry.remove", "true", "--no-turnarounds", "true", "--no-warnings", "true",
)


@dataclass(frozen=True, eq=False)
class ImportedRoads:
    """The network and its zones, the geodetic origin of their frame (``None``: the file's
    own metres), which SUMO edge each zone stands for, and the map from the file's
    coordinates ``(M, 2)`` to the ground frame (for SUMO's own outputs on the network)."""

    network: RoadNetwork
    zones: ZoneSet
    origin: tuple[float, float, float] | None
    edge_of_zone: dict[str, str]
    to_ground: Callable[[np.ndarray], np.ndarray]


def import_roads(path: Path, origin: tuple[float, float, float] | None = None,
                 chain_m: float = CHAIN_M) -> ImportedRoads:
    """The road network of a ``.net.xml`` or ``.osm`` file; ``ValueError`` names what is
    wrong with it."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"cannot read road map {path}")
    if path.name.endswith((".osm", ".osm.xml")):
        with tempfile.TemporaryDirectory(prefix="skyrelay-osm-") as tmp:
            net = Path(tmp) / "map.net.xml"
            run_netconvert(["--osm-files", str(path), "-o", str(net), *NETCONVERT_OSM_OPTIONS])
            return read_sumo_net(net, origin, chain_m)
    if path.name.endswith(".net.xml"):
        return read_sumo_net(path, origin, chain_m)
    raise ValueError(f"{path}: a road map must be a SUMO .net.xml or an OpenStreetMap .osm file")


def run_netconvert(arguments: list[str]) -> None:
    """Run the netconvert of the eclipse-sumo wheel; its own last line where it fails."""
    try:
        binary = netconvert_binary()
    except RuntimeError as error:
        raise ValueError(f"{error} (the project's sim extra)") from None
    done = subprocess.run([str(binary), *arguments], capture_output=True, text=True,
                          timeout=NETCONVERT_TIMEOUT_S)
    if done.returncode != 0:
        last = (done.stderr.strip() or done.stdout.strip()).splitlines()
        raise ValueError(f"netconvert failed: {last[-1] if last else f'exit {done.returncode}'}")


def read_sumo_net(path: Path, origin: tuple[float, float, float] | None = None,
                  chain_m: float = CHAIN_M) -> ImportedRoads:
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as error:
        raise ValueError(f"{path}: not XML: {error}") from None
    if root.tag != "net":
        raise ValueError(f"{path}: not a SUMO network (root element <{root.tag}>, not <net>)")
    to_ground, origin = _ground_map(root.find("location"), origin, path)
    edges = {}
    for element in root.iter("edge"):
        if element.get("function") in (None, "normal") and _motor_lanes(element):
            edges[element.get("id")] = element
    if not edges:
        raise ValueError(f"{path}: no edge that motor vehicles may use")
    names = _zone_ids(list(edges))
    segments, zones, lengths, ends = {}, [], {}, {}
    for edge_id, element in edges.items():
        lanes = _motor_lanes(element)
        try:
            centreline = to_ground(_centreline(lanes))
            frame = RoadFrame(_drop_repeats(centreline), sum(_lane_width(x) for x in lanes))
        except ValueError as error:
            raise ValueError(f"{path}: edge {edge_id!r}: {error}") from None
        name = names[edge_id]
        segments[name] = frame
        zones.append(Zone(name, 0, 1, name))
        lengths[name] = frame.length_m
        ends[name] = element.get("to")
    successors: dict[str, set[str]] = defaultdict(set)
    for connection in root.iter("connection"):
        a, b = connection.get("from"), connection.get("to")
        if a in names and b in names and a != b:
            successors[names[a]].add(names[b])
    junctions = _junctions(successors, lengths, ends, chain_m)
    network = RoadNetwork(segments, junctions)
    return ImportedRoads(network, ZoneSet(tuple(zones), lateral_deadband_m=0.0), origin,
                         {v: k for k, v in names.items()}, to_ground)


def _ground_map(location, origin, path):
    """The map from network coordinates to ground metres, and the origin of the ground."""
    if location is None:
        raise ValueError(f"{path}: no <location> element: not a SUMO network file")
    offset = np.array([float(v) for v in location.get("netOffset", "0,0").split(",")])
    projection = location.get("projParameter", "!")
    if projection == "!":
        return (lambda xy: xy), origin
    try:
        from pyproj import CRS, Transformer
        from pyproj.exceptions import CRSError
    except ImportError:
        raise ValueError("a georeferenced network needs pyproj (the project's sim extra)") from None
    try:
        to_lonlat = Transformer.from_crs(CRS.from_proj4(projection), CRS.from_epsg(4326),
                                         always_xy=True)
    except CRSError as error:
        raise ValueError(f"{path}: projection {projection!r}: {error}") from None
    if origin is None:
        lon0, lat0, lon1, lat1 = (float(v) for v in location.get("origBoundary").split(","))
        origin = (0.5 * (lat0 + lat1), 0.5 * (lon0 + lon1), 0.0)

    def to_ground(xy: np.ndarray) -> np.ndarray:
        lon, lat = to_lonlat.transform(xy[:, 0] - offset[0], xy[:, 1] - offset[1])
        east, north, _ = geodetic_to_enu(np.asarray(lat), np.asarray(lon), 0.0, origin)
        return np.column_stack([east, north])

    return to_ground, origin


def _motor_lanes(edge) -> list:
    return [lane for lane in edge.iter("lane") if _motor(lane)]


def _motor(lane) -> bool:
    allow, disallow = lane.get("allow"), lane.get("disallow")
    if allow is not None:
        allowed = set(allow.split())
        return "all" in allowed or bool(allowed & set(MOTOR_CLASSES))
    return disallow is None or not set(MOTOR_CLASSES) <= set(disallow.split())


def _lane_width(lane) -> float:
    width = float(lane.get("width", DEFAULT_LANE_WIDTH_M))
    return width if width > 0.0 else DEFAULT_LANE_WIDTH_M  # -1: "the default"


def _centreline(lanes: list) -> np.ndarray:
    """The middle of the lanes: their shapes' mean where all have as many points, else the
    middle lane's (or the middle two's) shape."""
    shapes = [_shape(lane) for lane in lanes]
    if len({len(s) for s in shapes}) == 1:
        return np.mean(shapes, axis=0)
    middle = len(shapes) // 2
    pair = shapes[middle - 1 : middle + 1] if len(shapes) % 2 == 0 else [shapes[middle]]
    return np.mean(pair, axis=0) if len({len(s) for s in pair}) == 1 else shapes[middle]


def _shape(lane) -> np.ndarray:
    text = lane.get("shape")
    if not text:
        raise ValueError(f"lane {lane.get('id')!r} has no shape")
    try:
        return np.array([[float(v) for v in point.split(",")[:2]] for point in text.split()])
    except ValueError:
        raise ValueError(f"lane {lane.get('id')!r} shape is not 'x,y x,y ...': "
                         f"{text[:60]!r}") from None


def _drop_repeats(points: np.ndarray) -> np.ndarray:
    """A shape without consecutive duplicate points (a zero-length piece has no heading)."""
    keep = np.concatenate([[True], np.hypot(*np.diff(points, axis=0).T) > 1e-6])
    return points[keep]


def _zone_ids(edge_ids: list[str]) -> dict[str, str]:
    """A wire-safe id per SUMO edge id (OSM's contain '#', ':' and a leading '-')."""
    names: dict[str, str] = {}
    taken: set[str] = set()
    for edge_id in edge_ids:
        base = re.sub(r"[^A-Za-z0-9_.-]", "_", edge_id.replace("#", "."))
        base = base if base[:1].isalnum() else f"e{base}"
        base = base[:60]
        name, n = base, 1
        while name in taken:
            n += 1
            name = f"{base}~{n}"[:64].replace("~", "_")
        if not ID_PATTERN.fullmatch(name):
            raise ValueError(f"edge id {edge_id!r} gives no usable zone id")
        names[edge_id] = name
        taken.add(name)
    return names


def _junctions(successors: dict[str, set[str]], lengths: dict[str, float],
               ends: dict[str, str], chain_m: float) -> tuple[Junction, ...]:
    """Per SUMO junction, the movements out of the edges that end there: to every edge one
    connection away, and on through edges of less than ``chain_m`` in all."""
    if not (math.isfinite(chain_m) and chain_m >= 0.0):
        raise ValueError(f"chain_m must be a finite number >= 0, got {chain_m!r}")
    by_node: dict[str, list[tuple[str, str]]] = defaultdict(list)
    for source in sorted(successors):
        reached: set[str] = set()
        frontier = [(target, 0.0) for target in successors[source]]
        while frontier:
            target, through_m = frontier.pop()
            if target in reached or target == source:
                continue
            reached.add(target)
            if through_m + lengths[target] < chain_m:
                frontier.extend((t, through_m + lengths[target]) for t in successors[target])
        by_node[ends[source]].extend((source, t) for t in sorted(reached))
    junction_ids = _zone_ids(sorted(by_node))
    return tuple(Junction(junction_ids[node], tuple(movements))
                 for node, movements in sorted(by_node.items()) if movements)
