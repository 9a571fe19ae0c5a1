"""The swarm topology: roads, zones, agents and directed handover edges.

``Swarm`` is the validated whole; ``handover.swarm_file.parse_swarm`` builds one from the
tomllib mapping of a swarm file (its docstring gives the file's layout) and is re-exported
here. Every problem raises ``TopologyError`` naming the bad thing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from shapely.geometry import Point, Polygon
from shapely.validation import explain_validity

from handover.camera import CameraSpec, NadirCamera, Pose
from handover.params import HandoverParams
from handover.relief import check_stations, derived_edges
from handover.road import RoadFrame
from handover.road_network import RoadMap, RoadNetwork
from handover.zones import ID_PATTERN, ZoneSet, shown


class TopologyError(ValueError):
    """The swarm topology is invalid; the message names the bad field or element."""


def _amount(value: float) -> str:
    """One decimal, or 4 significant digits for a huge value (a polygon at 1e300 m)."""
    return f"{value:.1f}" if abs(value) < 1e9 else f"{value:.4g}"


def _check_id(value: object, what: str) -> None:
    if not isinstance(value, str) or not ID_PATTERN.fullmatch(value):
        raise TopologyError(
            f"{what} must match {ID_PATTERN.pattern} (letters, digits, '_', '.', '-'), "
            f"got {shown(value)}"
        )


def check_polygon(polygon: object, what: str) -> None:
    """Raise ``TopologyError`` unless ``polygon`` is a simple polygon of non-zero area."""
    if not isinstance(polygon, Polygon):
        raise TopologyError(f"{what} must be a shapely Polygon, got {type(polygon).__name__}")
    if polygon.is_empty or polygon.convex_hull.area <= 0.0:
        raise TopologyError(f"{what} is degenerate: it has zero area")
    if not polygon.is_valid:
        reason = explain_validity(polygon)
        kind = "self-intersecting" if "intersection" in reason.lower() else "invalid"
        raise TopologyError(f"{what} is {kind}: {reason}")


@dataclass(frozen=True)
class AgentSpec:
    """One drone: its id, camera, nominal pose, optional Zenoh listen endpoint, and the
    detector its agent runs on frames (a spec the agent resolves: ``bundled``, ``motion`` or
    ``yolo:PATH.onnx``; None: the agent's default). ``relieves``: the station (another
    agent) this drone may take over (``handover/relief.py``); None for a station itself."""

    id: str
    camera: CameraSpec
    pose: Pose
    endpoint: str | None = None
    detector: str | None = None
    relieves: str | None = None

    def __post_init__(self) -> None:
        _check_id(self.id, "agent id")
        if not isinstance(self.camera, CameraSpec):
            raise TopologyError(f"agent {self.id!r} camera must be a CameraSpec")
        if not isinstance(self.pose, Pose):
            raise TopologyError(f"agent {self.id!r} pose must be a Pose")
        if self.endpoint is not None and not (isinstance(self.endpoint, str) and self.endpoint):
            raise TopologyError(
                f"agent {self.id!r} endpoint must be a non-empty string, got {self.endpoint!r}"
            )
        if self.detector is not None and not (isinstance(self.detector, str)
                                              and self.detector.strip()):
            raise TopologyError(
                f"agent {self.id!r} detector must be a non-empty string, got {self.detector!r}"
            )
        if self.relieves is not None:
            _check_id(self.relieves, f"agent {self.id!r} relieves")
            if self.relieves == self.id:
                raise TopologyError(f"agent {self.id!r} relieves itself")

    def footprint(self) -> Polygon:
        """Ground footprint of the camera at the nominal pose."""
        return Polygon(NadirCamera(self.camera, self.pose).footprint())


@dataclass(frozen=True)
class Edge:
    """Directed handover edge ``source -> target``: the calibrated ground overlap polygon,
    and the zones whose traffic flows from source to target across it.

    ``kind``: ``overlap`` (declared in the swarm file) or one derived by
    ``handover/relief.py``: ``relief`` (a neighbour's edge copied to a relief drone),
    ``handoff`` (a station to its relief, over its whole view) or ``gap`` (across the empty
    station ``via``: the source offers in ``polygon``, its exit, the target takes entries in
    ``entry_polygon``, its entrance, ``gap_m`` apart)."""

    source: str
    target: str
    polygon: Polygon
    zones: tuple[str, ...]
    kind: str = "overlap"
    via: str | None = None
    entry_polygon: Polygon | None = None
    gap_m: float = 0.0

    def __post_init__(self) -> None:
        _check_id(self.source, "edge source")
        _check_id(self.target, "edge target")
        name = f"edge {self.source}->{self.target}"
        if self.source == self.target:
            raise TopologyError(f"{name} is a self-edge (source equals target)")
        check_polygon(self.polygon, f"{name} polygon")
        if isinstance(self.zones, str):
            raise TopologyError(f"{name} zones must be a list of zone ids, got a string")
        zones = tuple(self.zones)
        if not zones:
            raise TopologyError(f"{name} zones is empty: an edge carries at least one zone")
        for zone_id in zones:
            _check_id(zone_id, f"{name} zone id")
        duplicates = sorted({z for z in zones if zones.count(z) > 1})
        if duplicates:
            raise TopologyError(f"{name} zones lists {', '.join(duplicates)} more than once")
        object.__setattr__(self, "zones", zones)
        if (self.kind == "gap") != (self.via is not None and self.entry_polygon is not None):
            raise TopologyError(f"{name}: a gap edge, and only one, has via and entry_polygon")

    @property
    def name(self) -> str:
        return f"{self.source}->{self.target}"

    @property
    def entrance(self) -> Polygon:
        """Where the target takes new tracks as entries from the source."""
        return self.polygon if self.entry_polygon is None else self.entry_polygon


@dataclass(frozen=True, eq=False)
class Swarm:
    """The validated swarm: everything an agent needs to know about its neighbours.

    ``origin`` is ``(lat_deg, lon_deg, alt_m)`` of the ground frame's origin, or ``None``.
    ``handover``: the file's ``[handover]`` table, parsed once; ``network``: its
    ``[network]`` table, untouched (the protocol layer parses it); ``telemetry``: its
    ``[telemetry]`` table, untouched (the agent parses it, ``agent.config``).
    ``footprint_tolerance_m``: how far (m) an overlap polygon may reach outside a drone's
    nominal footprint. ``gaps``: the stations that may be left empty; with them and the
    agents that relieve a station, ``edges`` holds the derived edges after the declared ones
    (``handover/relief.py``).
    """

    name: str
    origin: tuple[float, float, float] | None
    roads: RoadNetwork
    zones: ZoneSet
    agents: dict[str, AgentSpec]
    edges: tuple[Edge, ...]
    handover: HandoverParams = field(default_factory=HandoverParams)
    network: dict[str, Any] = field(default_factory=dict)
    footprint_tolerance_m: float = 5.0
    telemetry: dict[str, Any] = field(default_factory=dict)
    gaps: tuple[str, ...] = ()
    map: RoadMap = field(init=False, repr=False)  # the roads with their zones, checked
    _footprints: dict[str, Polygon] = field(init=False, repr=False)
    _edges_by_pair: dict[tuple[str, str], Edge] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        _check_id(self.name, "swarm name")
        if self.origin is not None:
            object.__setattr__(self, "origin", check_origin(self.origin))
        if isinstance(self.roads, RoadFrame):  # a corridor's one road
            object.__setattr__(self, "roads", RoadNetwork.corridor(self.roads))
        if not isinstance(self.roads, RoadNetwork):
            raise TopologyError("swarm roads must be a RoadNetwork or a RoadFrame")
        if not isinstance(self.zones, ZoneSet):
            raise TopologyError("swarm zones must be a ZoneSet")
        try:
            object.__setattr__(self, "map", RoadMap(self.roads, self.zones))
        except ValueError as e:
            raise TopologyError(str(e)) from e
        if not isinstance(self.handover, HandoverParams):
            raise TopologyError("swarm handover must be HandoverParams")
        if not self.agents:
            raise TopologyError("swarm has no agents")
        for key, spec in self.agents.items():
            if not isinstance(spec, AgentSpec) or spec.id != key:
                raise TopologyError(f"swarm agents[{key!r}] must be the AgentSpec with id {key!r}")
        tol = self.footprint_tolerance_m
        if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not tol >= 0.0:
            raise TopologyError(f"footprint_tolerance_m must be a number >= 0, got {tol!r}")
        try:
            check_stations(self.agents, self.gaps)
        except ValueError as e:
            raise TopologyError(str(e)) from e
        edges = tuple(self.edges)
        footprints = {a: spec.footprint() for a, spec in self.agents.items()}
        if all(isinstance(e, Edge) for e in edges):
            edges += derived_edges(self.agents, edges, self.zones.ids, tuple(self.gaps),
                                   footprints)
        by_pair: dict[tuple[str, str], Edge] = {}
        for i, edge in enumerate(edges):
            self._check_edge(i, edge, by_pair, footprints)
            by_pair[(edge.source, edge.target)] = edge
        set_ = object.__setattr__
        set_(self, "agents", dict(self.agents))
        set_(self, "edges", edges)
        set_(self, "gaps", tuple(self.gaps))
        set_(self, "footprint_tolerance_m", float(tol))
        set_(self, "_footprints", footprints)
        set_(self, "_edges_by_pair", by_pair)

    def _check_edge(
        self,
        i: int,
        edge: Edge,
        seen: dict[tuple[str, str], Edge],
        footprints: dict[str, Polygon],
    ) -> None:
        if not isinstance(edge, Edge):
            raise TopologyError(f"edges[{i}] must be an Edge, got {type(edge).__name__}")
        where = f"edges[{i}] ({edge.name})"
        for role, agent in (("from", edge.source), ("to", edge.target)):
            if agent not in self.agents:
                raise TopologyError(
                    f"{where}: {role} = {agent!r} is an unknown agent "
                    f"(agents: {', '.join(self.agents)})"
                )
        if (edge.source, edge.target) in seen:
            raise TopologyError(f"{where}: duplicate edge, {edge.name} is already defined")
        for zone_id in edge.zones:
            if zone_id not in self.zones:
                raise TopologyError(
                    f"{where}: unknown zone {zone_id!r} (zones: {', '.join(self.zones.ids)})"
                )
        for agent, polygon in ((edge.source, edge.polygon), (edge.target, edge.entrance)):
            footprint = footprints[agent]
            reach_m = max(footprint.distance(Point(xy)) for xy in polygon.exterior.coords)
            if reach_m > self.footprint_tolerance_m:
                outside_m2 = polygon.difference(footprint).area
                raise TopologyError(
                    f"{where}: overlap polygon is not inside the nominal footprint of "
                    f"{agent!r}: it reaches {_amount(reach_m)} m outside "
                    f"({_amount(outside_m2)} m^2 outside; "
                    f"footprint_tolerance_m = {self.footprint_tolerance_m})"
                )

    @property
    def reliefs(self) -> dict[str, str]:
        """Each relief drone's station (``AgentSpec.relieves``)."""
        return {a: spec.relieves for a, spec in self.agents.items() if spec.relieves}

    @property
    def declared_edges(self) -> tuple[Edge, ...]:
        """The edges of the swarm file, without the derived ones."""
        return tuple(e for e in self.edges if e.kind == "overlap")

    @property
    def road(self) -> RoadFrame:
        """The one road of a corridor swarm (for the analyses made for one road)."""
        single = self.roads.single
        if single is None:
            raise TopologyError(f"swarm {self.name!r} has {len(self.roads.segments)} roads "
                                f"({', '.join(self.roads.segments)}); this needs one road")
        return single

    def footprint(self, agent_id: str) -> Polygon:
        """Ground footprint of ``agent_id`` at its nominal pose."""
        self._require(agent_id)
        return self._footprints[agent_id]

    def upstream_edges(self, agent_id: str) -> tuple[Edge, ...]:
        """Edges into ``agent_id`` (it receives offers on them), in file order."""
        self._require(agent_id)
        return tuple(e for e in self.edges if e.target == agent_id)

    def downstream_edges(self, agent_id: str) -> tuple[Edge, ...]:
        """Edges out of ``agent_id`` (it sends offers on them), in file order."""
        self._require(agent_id)
        return tuple(e for e in self.edges if e.source == agent_id)

    def edge(self, source: str, target: str) -> Edge:
        """The edge ``source -> target`` (``KeyError`` naming it if there is none)."""
        try:
            return self._edges_by_pair[(source, target)]
        except KeyError:
            raise KeyError(f"no edge {source}->{target} in swarm {self.name!r}") from None

    def _require(self, agent_id: str) -> None:
        if agent_id not in self.agents:
            raise KeyError(f"unknown agent {agent_id!r} (agents: {', '.join(self.agents)})")


def check_origin(origin: object) -> tuple[float, float, float]:
    """The origin as ``(lat_deg, lon_deg, alt_m)`` floats; ``TopologyError`` if it is not."""
    if not (isinstance(origin, (tuple, list)) and len(origin) == 3) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in origin
    ):
        raise TopologyError(
            f"swarm origin must be 3 finite numbers (lat, lon, alt), got {origin!r}"
        )
    lat, lon, alt = (float(v) for v in origin)
    if not -90.0 <= lat <= 90.0:
        raise TopologyError(f"swarm.origin.lat must be in [-90, 90], got {lat!r}")
    if not -180.0 <= lon <= 180.0:
        raise TopologyError(f"swarm.origin.lon must be in [-180, 180], got {lon!r}")
    return (lat, lon, alt)


def __getattr__(name: str) -> Any:
    # A lazy re-export: handover.swarm_file imports this module, so an eager import here
    # would fail whenever swarm_file is imported first.
    if name == "parse_swarm":
        from handover.swarm_file import parse_swarm

        return parse_swarm
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
