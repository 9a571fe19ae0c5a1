"""Global trajectories and the GeoJSON of a swarm over a road network: each sighting measured on
the road it lies on, lanes per road, and every road's zones drawn."""

from __future__ import annotations

import math

import numpy as np

from analysis.geojson import swarm_geojson
from analysis.global_tracks import TrackRows, global_trajectories
from handover.swarm_file import parse_swarm

JUNCTION = {
    "swarm": {"name": "junction"},
    "defaults": {"camera": {"width_px": 3840, "height_px": 2160, "hfov_deg": 84.0}},
    "roads": [{"id": "main", "centreline": [[0.0, 0.0], [300.0, 0.0]], "width_m": 14.0},
              {"id": "side", "centreline": [[150.0, 0.0], [150.0, 200.0]], "width_m": 7.0}],
    "zones": [{"id": "main_east", "side": -1, "direction": 1, "road": "main"},
              {"id": "side_north", "side": -1, "direction": 1, "road": "side"}],
    "junctions": [{"id": "j1", "movements": [["main_east", "side_north"]]}],
    "agents": [{"id": "uav1", "pose": {"x": 85.0, "y": 0.0, "altitude_m": 94.0}},
               {"id": "uav2", "pose": {"x": 150.0, "y": 30.0, "altitude_m": 94.0}}],
    "edges": [{"from": "uav1", "to": "uav2", "zones": ["main_east", "side_north"],
               "polygon": [[65.0, -18.0], [170.0, -18.0], [170.0, 47.0], [65.0, 47.0]]}],
}


def test_a_turning_vehicle_is_measured_on_each_road_it_drives():
    swarm = parse_swarm(JUNCTION)
    # East in the main road's inner lane (1.75 m right of its centre), then north in the
    # side road's only lane (1.75 m right of its centre).
    rows = TrackRows(np.array(["uav1", "uav2"]), np.array([0.0, 1.0]), np.array([1, 1]),
                     np.array(["g", "g"]), np.array([100.0, 151.75]), np.array([-1.75, 80.0]),
                     np.full(2, 10.0), np.array([0.0, math.pi / 2]), np.ones(2, bool))
    traj = global_trajectories(rows, swarm)
    assert traj.s.tolist() == [100.0, 80.0]
    assert traj.d.tolist() == [-1.75, -1.75]
    assert traj.lane.tolist() == [1, 0]  # 0 is the lane by the kerb: the side road's only one
    zones = {f["properties"]["zone"] for f in swarm_geojson(swarm, traj)["features"]
             if f["properties"]["kind"] == "zone"}
    assert zones == {"main_east", "side_north"}
