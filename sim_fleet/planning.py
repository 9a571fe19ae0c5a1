"""Drones over roads or traffic: the layout that covers them, and the swarm.

``plan_swarm`` is what ``build_world`` lays over the traffic it simulates and what ``skyrelay
plan`` writes as a swarm file for real drones: a corridor gets drones along its road
(``CORRIDOR_*`` by default); a road map (a network of several roads) a view over each
stretch of its roads (``sim_fleet.drones.road_cover``); traffic fitted with motion frames, a
grid over it (both ``GRID_*``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from handover.camera import CameraSpec
from handover.road import RoadFrame
from handover.road_network import RoadNetwork
from handover.zones import ZoneSet
from sim_fleet.drones.grid_layout import GridLayout, build_grid_swarm_mapping, layout_grid
from sim_fleet.drones.road_cover import RoadCoverLayout, layout_over_roads
from sim_fleet.drones.swarm_layout import (
    DEFAULT_CAMERA,
    CorridorLayout,
    build_swarm_mapping,
    layout_corridor,
)
from sim_fleet.traffic.real_roads import fit_road, principal_axis
from sim_fleet.traffic.trajectories import TrajectoryTable

CORRIDOR_DRONES, CORRIDOR_OVERLAP_M = 3, 50.0  # the defaults along a corridor
GRID_DRONES, GRID_OVERLAP_M = 4, 30.0  # over traffic of any other shape (a 2x2 grid)


@dataclass(frozen=True, eq=False)
class SwarmPlan:
    """The layout, its swarm-file mapping, and the one road the traffic runs along (a
    network's principal axis stands in where no road is known: the simulator's scene)."""

    layout: CorridorLayout | GridLayout | RoadCoverLayout
    mapping: dict[str, Any]
    main_road: RoadFrame


def plan_swarm(traffic: TrajectoryTable | None, roads: RoadNetwork, zones: ZoneSet,
               drones: int | None = None, overlap_m: float | None = None,
               misalign_m: float = 0.0, rng: np.random.Generator | None = None,
               camera: CameraSpec = DEFAULT_CAMERA, **mapping_kwargs: Any) -> SwarmPlan:
    """Drones over ``traffic`` on ``roads`` (``traffic`` None: over the roads themselves); a
    ``ValueError`` names what does not fit. ``mapping_kwargs`` go to the mapping builder
    (``name``, ``base_port``, ``origin``, ...)."""
    if roads.single is not None:
        road = roads.single
        layout = layout_corridor(road, drones or CORRIDOR_DRONES,
                                 overlap_m or CORRIDOR_OVERLAP_M, camera)
        mapping = build_swarm_mapping(zones, layout, misalign_m, rng, **mapping_kwargs)
        return SwarmPlan(layout, mapping, road)
    if traffic is None:
        points = road_points(roads)
        main_road = max(roads.segments.values(), key=lambda frame: frame.length_m)
    else:
        points = np.column_stack([traffic.x, traffic.y])
        main_road = fit_road(traffic)[0]
    drones, overlap_m = drones or GRID_DRONES, overlap_m or GRID_OVERLAP_M
    if roads.unbounded:  # motion frames: no road to follow, a grid over the traffic
        layout = layout_grid(points, principal_axis(traffic)[1], drones, overlap_m, camera)
    else:
        layout = layout_over_roads(points, drones, overlap_m, camera)
    mapping = build_grid_swarm_mapping(roads, zones, layout, misalign_m, rng, **mapping_kwargs)
    return SwarmPlan(layout, mapping, main_road)


def road_points(roads: RoadNetwork, spacing_m: float = 5.0) -> np.ndarray:
    """Points about ``spacing_m`` apart along every carriageway: the area a map's drones
    cover (an unbounded frame has no extent of its own)."""
    chunks = []
    for road_id, frame in roads.segments.items():
        if road_id not in roads.unbounded:
            s = np.linspace(0.0, frame.length_m, max(2, int(frame.length_m / spacing_m) + 1))
            chunks.append(frame.to_ground(s, 0.0))
    if not chunks:
        raise ValueError("the roads have no carriageway to lay drones over")
    return np.concatenate(chunks)
