import math

import numpy as np

from sim_fleet.traffic.real_roads import fit_road
from sim_fleet.traffic.trajectories import TrajectoryTable


def two_way_table(samples_per_lane: dict[float, int]) -> TrajectoryTable:
    """Straight two-way traffic along x, lanes at the given y (eastbound at y < 0)."""
    t, vid, x, y, heading = [], [], [], [], []
    for k, (lane_y, n) in enumerate(samples_per_lane.items()):
        east = lane_y < 0
        xs = np.linspace(0.0, 1000.0, n)
        t.append(np.arange(n) * 0.1)
        vid.append(np.full(n, k + 1))
        x.append(xs if east else xs[::-1])
        y.append(np.full(n, lane_y))
        heading.append(np.full(n, 0.0 if east else math.pi))
    cat = np.concatenate
    n = sum(samples_per_lane.values())
    return TrajectoryTable.from_unsorted(
        t=cat(t), vehicle_id=cat(vid), x=cat(x), y=cat(y), heading=cat(heading),
        speed=np.full(n, 12.0), length=np.full(n, 4.5), width=np.full(n, 1.8),
        vehicle_class=np.full(n, "car"), lane=np.zeros(n, np.int64),
        colour=np.zeros((n, 3), np.uint8))


def test_the_centreline_runs_between_the_streams_however_their_lanes_are_used():
    # The busiest eastbound lane is the inner one, the busiest westbound lane the outer one:
    # the midpoint of the two streams' medians would lie in the westbound inner lane (1.75 m).
    table = two_way_table({-5.25: 300, -1.75: 400, 1.75: 300, 5.25: 400})
    road, zones = fit_road(table)
    _, d = road.to_road(np.array([[500.0, 0.0]]))
    assert abs(d[0]) < 0.5
    for lane_y, side in ((-5.25, -1), (-1.75, -1), (1.75, 1), (5.25, 1)):
        _, d = road.to_road(np.array([[500.0, lane_y]]))
        assert np.sign(d[0]) == side and abs(d[0]) > 1.0, (lane_y, d)
    assert {zones.side_of(z) for z in zones.ids} == {-1, 1}
