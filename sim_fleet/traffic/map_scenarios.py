"""Traffic scenarios on road networks beyond the corridor: a signalised crossroads, a
roundabout and an arterial with two junctions.

A ``MapScenario`` is a street plan (nodes in ground metres, two-way streets with their lanes
per direction, which nodes have signals, an optional one-way ring) and its demand: Poisson
arrivals at every arm's end, each vehicle bound for another arm's end drawn at random (so
every turn is driven), routed by SUMO. ``build_map_network`` writes the plan and runs
netconvert with offset normalisation off, so the network's coordinates are ground metres and
``sim_fleet.traffic.net_import`` reads the roads the agents get straight from it.
"""

from __future__ import annotations

import hashlib
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim_fleet.traffic.net_import import run_netconvert
from sim_fleet.traffic.scenarios import (
    DEFAULT_COLOUR_MIX,
    DEFAULT_VEHICLE_MIX,
    SECONDS_PER_HOUR,
    ColourShare,
    Drivers,
    PlannedVehicle,
    plan_classes,
)

URBAN_DRIVERS = Drivers(speed_factor_mean=1.0, speed_factor_std=0.08)


@dataclass(frozen=True)
class MapScenario:
    """``streets``: ``(node, node, lanes each way)``; ``ring``: nodes of a one-way ring in
    driving order (a roundabout, one lane); ``signals``: nodes with traffic lights (SUMO's
    default programme); ``arm_veh_h``: arrivals per hour at each arm's end (a node of one
    street: the network's fringe). The drivers, mixes and warm-up mean what they mean in
    ``sim_fleet.traffic.scenarios.Scenario``."""

    name: str
    nodes: dict[str, tuple[float, float]]
    streets: tuple[tuple[str, str, int], ...]
    arm_veh_h: float
    signals: tuple[str, ...] = ()
    ring: tuple[str, ...] = ()
    drivers: Drivers = URBAN_DRIVERS
    speed_limit_mps: float = 13.89
    vehicle_mix: tuple[tuple[str, float], ...] = DEFAULT_VEHICLE_MIX
    colour_mix: tuple[ColourShare, ...] = DEFAULT_COLOUR_MIX
    warmup_s: float = 90.0

    def __post_init__(self) -> None:
        for a, b, lanes in self.streets:
            if a not in self.nodes or b not in self.nodes:
                raise ValueError(f"scenario {self.name!r} street {a}-{b} names an unknown node")
            if not (isinstance(lanes, int) and lanes >= 1):
                raise ValueError(f"scenario {self.name!r} street {a}-{b} lanes must be >= 1")
        if not (math.isfinite(self.arm_veh_h) and self.arm_veh_h >= 0.0):
            raise ValueError(f"scenario {self.name!r} arm_veh_h must be >= 0, "
                             f"got {self.arm_veh_h!r}")

    def arms(self) -> tuple[str, ...]:
        """The fringe nodes, where traffic enters and leaves."""
        degree: dict[str, int] = {}
        for a, b, _ in self.streets:
            degree[a] = degree.get(a, 0) + 1
            degree[b] = degree.get(b, 0) + 1
        return tuple(n for n in self.nodes if degree.get(n) == 1 and n not in self.ring)


def build_map_network(scenario: MapScenario, work_dir: Path) -> Path:
    """The scenario's ``.net.xml`` in ``work_dir`` (built once per plan)."""
    nodes = ET.Element("nodes")
    for node_id, (x, y) in scenario.nodes.items():
        kind = "traffic_light" if node_id in scenario.signals else "priority"
        ET.SubElement(nodes, "node", id=node_id, x=repr(x), y=repr(y), type=kind)
    edges = ET.Element("edges")
    for a, b, lanes in scenario.streets:
        for src, dst in ((a, b), (b, a)):
            ET.SubElement(edges, "edge", id=f"{src}_{dst}", attrib={"from": src, "to": dst},
                          numLanes=str(lanes), priority="2",
                          speed=repr(scenario.speed_limit_mps))
    ring = scenario.ring
    for k, src in enumerate(ring):
        dst = ring[(k + 1) % len(ring)]
        ET.SubElement(edges, "edge", id=f"{src}_{dst}", attrib={"from": src, "to": dst},
                      numLanes="1", priority="3", speed=repr(scenario.speed_limit_mps))
    if ring:
        ring_edges = " ".join(f"{s}_{ring[(k + 1) % len(ring)]}" for k, s in enumerate(ring))
        ET.SubElement(edges, "roundabout", nodes=" ".join(ring), edges=ring_edges)
    texts = [ET.tostring(nodes, encoding="unicode"), ET.tostring(edges, encoding="unicode")]
    digest = hashlib.sha256("".join(texts).encode()).hexdigest()[:16]
    work_dir = Path(work_dir)
    work_dir.mkdir(parents=True, exist_ok=True)
    net = work_dir / f"{scenario.name}-{digest}.net.xml"
    if not net.exists():
        nod, edg = work_dir / f"{scenario.name}.nod.xml", work_dir / f"{scenario.name}.edg.xml"
        nod.write_text(texts[0], encoding="utf-8")
        edg.write_text(texts[1], encoding="utf-8")
        run_netconvert(["--node-files", str(nod), "--edge-files", str(edg), "-o", str(net),
                        "--offset.disable-normalization", "true", "--no-turnarounds", "true",
                        "--tls.default-type", "static", "--no-warnings", "true"])
    return net


def plan_trips(scenario: MapScenario, horizon_s: float, rng: np.random.Generator
               ) -> tuple[PlannedVehicle, ...]:
    """Vehicles departing in ``[0, horizon_s)``: ``route`` is ``"<from edge> <to edge>"``,
    out of one arm's end and into another's."""
    arms = scenario.arms()
    if len(arms) < 2:
        raise ValueError(f"scenario {scenario.name!r} needs two arms, has {len(arms)}")
    inner = {a: _neighbour(scenario, a) for a in arms}
    departures = []
    for arm in arms:
        count = rng.poisson(scenario.arm_veh_h / SECONDS_PER_HOUR * horizon_s)
        for t in rng.uniform(0.0, horizon_s, count):
            exit_arm = arms[(arms.index(arm) + rng.integers(1, len(arms))) % len(arms)]
            departures.append((float(t), f"{arm}_{inner[arm]} {inner[exit_arm]}_{exit_arm}"))
    departures.sort()
    return plan_classes(departures, scenario.drivers, scenario.vehicle_mix,
                        scenario.colour_mix, rng)


def _neighbour(scenario: MapScenario, arm: str) -> str:
    return next(b if a == arm else a for a, b, _ in scenario.streets if arm in (a, b))


def _ring(radius_m: float, count: int) -> dict[str, tuple[float, float]]:
    return {f"r{k}": (round(radius_m * math.cos(2 * math.pi * k / count), 3),
                      round(radius_m * math.sin(2 * math.pi * k / count), 3))
            for k in range(count)}


MAP_SCENARIOS = {
    s.name: s
    for s in (
        # Four arms of 250 m, two lanes each way, signalled: turns from every arm.
        MapScenario(
            name="intersection",
            nodes={"c": (0.0, 0.0), "n": (0.0, 250.0), "s": (0.0, -250.0),
                   "e": (250.0, 0.0), "w": (-250.0, 0.0)},
            streets=(("c", "n", 2), ("c", "s", 2), ("c", "e", 2), ("c", "w", 2)),
            signals=("c",), arm_veh_h=400.0,
        ),
        # A one-lane ring of 30 m radius, four arms of 200 m.
        MapScenario(
            name="roundabout",
            nodes={**_ring(30.0, 8), "n": (0.0, 230.0), "s": (0.0, -230.0),
                   "e": (230.0, 0.0), "w": (-230.0, 0.0)},
            streets=(("r2", "n", 1), ("r6", "s", 1), ("r0", "e", 1), ("r4", "w", 1)),
            ring=tuple(f"r{k}" for k in range(8)), arm_veh_h=300.0,
        ),
        # 800 m of two-lane arterial, side streets crossing at two signalled junctions.
        MapScenario(
            name="arterial",
            nodes={"w": (-400.0, 0.0), "j1": (-150.0, 0.0), "j2": (150.0, 0.0),
                   "e": (400.0, 0.0), "n1": (-150.0, 180.0), "s1": (-150.0, -180.0),
                   "n2": (150.0, 180.0), "s2": (150.0, -180.0)},
            streets=(("w", "j1", 2), ("j1", "j2", 2), ("j2", "e", 2), ("j1", "n1", 1),
                     ("j1", "s1", 1), ("j2", "n2", 1), ("j2", "s2", 1)),
            signals=("j1", "j2"), arm_veh_h=220.0,
        ),
    )
}
