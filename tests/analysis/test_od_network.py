"""OD on a road network: gates where the roads cross the edge of the coverage, trips between
them, lanes of one-way roads, and no lane change counted for a turn."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.global_tracks import TrackRows, global_trajectories, one_way_lane_of
from analysis.network_gates import arm_gates, gate_near
from analysis.od import od_gates, od_summary, trips
from handover.topology import parse_swarm

ARMS = {"w_c": [[-200.0, 0.0], [-10.0, 0.0]], "c_e": [[10.0, 0.0], [200.0, 0.0]],
        "s_c": [[0.0, -200.0], [0.0, -10.0]], "c_n": [[0.0, 10.0], [0.0, 200.0]]}


def crossroads(movements=(("w_c", "c_e"), ("w_c", "c_n"), ("s_c", "c_e"), ("s_c", "c_n"))):
    """One-way arms into and out of a junction at the origin, two drones over it."""
    return parse_swarm({
        "swarm": {"name": "cross"},
        "defaults": {"camera": {"width_px": 3840, "height_px": 2160, "hfov_deg": 84.0}},
        "roads": [{"id": r, "centreline": line, "width_m": 6.4} for r, line in ARMS.items()],
        "zones": [{"id": r, "side": 0, "direction": 1, "road": r} for r in ARMS],
        "junctions": [{"id": "c", "movements": [list(m) for m in movements]}],
        "agents": [{"id": "uav1", "pose": {"x": -40.0, "y": 0.0, "altitude_m": 94.0}},
                   {"id": "uav2", "pose": {"x": 40.0, "y": 20.0, "altitude_m": 94.0}}],
        "edges": [{"from": "uav1", "to": "uav2", "zones": list(ARMS),
                   "polygon": [[-40.0, -20.0], [40.0, -20.0], [40.0, 40.0], [-40.0, 40.0]]}],
    })


def test_each_arm_is_a_gate_where_it_crosses_the_edge_of_the_coverage():
    gates = arm_gates(crossroads())
    assert [g.name for g in gates] == ["north arm", "east arm", "south arm", "west arm"]
    west = gates[-1]
    assert west.y == pytest.approx(0.0) and -140.0 < west.x < -110.0  # uav1's west edge
    assert gate_near(west.x + 20.0, 0.0, gates, 30.0) == "west arm"
    assert gate_near(0.0, 0.0, gates, 30.0) is None  # the junction itself is no gate


def test_a_road_end_inside_the_coverage_with_no_movement_is_a_gate():
    # Without movements out of s_c, its end at the junction is where vehicles leave the map.
    gates = arm_gates(crossroads(movements=(("w_c", "c_e"), ("w_c", "c_n"))))
    names = [g.name for g in gates]
    assert len(names) == 5 and sum(n.startswith("south arm") for n in names) == 2
    assert gate_near(0.0, -12.0, gates, 5.0) is not None


def rows_of(path: list[tuple[float, float]], gid: str, drone: str = "uav1") -> TrackRows:
    xy = np.array(path)
    step = np.diff(xy, axis=0, append=xy[-1:] + (xy[-1:] - xy[-2:-1]))
    n = len(xy)
    return TrackRows(np.full(n, drone), np.arange(n) * 0.1, np.ones(n, dtype=np.int64),
                     np.full(n, gid), xy[:, 0], xy[:, 1], np.full(n, 10.0),
                     np.arctan2(step[:, 1], step[:, 0]), np.ones(n, dtype=bool))


def test_a_car_turning_from_the_west_arm_to_the_north_arm_is_one_trip_without_lane_change():
    swarm = crossroads()
    # In the left lane of w_c (d = +1.6), turning into the right lane of c_n (d = -1.6).
    west = [(x, 1.6) for x in np.arange(-120.0, -10.0, 1.0)]
    north = [(1.6, y) for y in np.arange(10.0, 60.0, 1.0)]
    tr = global_trajectories(rows_of(west + north, "g1"), swarm)
    assert set(tr.road.tolist()) == {"w_c", "c_n"}
    assert tr.lane[0] == 1 and tr.lane[-1] == 0  # counted from each road's right edge
    gates = od_gates(tr, swarm)
    (trip,) = trips(tr, swarm, gates)
    assert (trip.origin, trip.destination, trip.lane_changes) == ("west arm", "north arm", 0)
    assert od_summary([trip], gates)["matrix"]["west arm"]["north arm"] == 1


def test_a_lane_change_on_one_road_still_counts():
    swarm = crossroads()
    path = [(x, -1.6 if x < -60.0 else 1.6) for x in np.arange(-120.0, 120.0, 1.0)]
    tr = global_trajectories(rows_of(path, "g2"), swarm)
    (trip,) = trips(tr, swarm, od_gates(tr, swarm))
    assert (trip.origin, trip.destination, trip.lane_changes) == ("west arm", "east arm", 1)


def test_one_way_lanes_span_the_whole_road_from_its_right_edge():
    d = np.array([-2.4, -0.8, 0.8, 2.4, 9.0])
    assert one_way_lane_of(d, 6.4, 1).tolist() == [0, 0, 1, 1, -1]
    assert one_way_lane_of(d, 6.4, -1).tolist() == [1, 1, 0, 0, -1]
    assert one_way_lane_of(d, 3.2, 1).tolist() == [0, 0, 0, 0, -1]
    with pytest.raises(ValueError, match="lane width"):
        one_way_lane_of(d, 6.4, 1, lane_width_m=0.0)
