"""Vehicles two drones of a grid first see at once (in view at the start, out of an
occlusion): where edges carry a zone both ways (motion frames), each drone asks the other,
and the earlier drone of the swarm file mints while the later one waits for its ID
(``handover/wait_order.py``)."""

from __future__ import annotations

import numpy as np
import shapely

from handover.params import HandoverParams
from handover.swarm_file import parse_swarm
from sim_fleet.drones.grid_layout import build_grid_swarm_mapping, layout_grid
from sim_fleet.evaluation.inprocess import run_in_process
from sim_fleet.traffic.real_roads import fit_motion_frames
from sim_fleet.traffic.scripted import ScriptedVehicle, ideal_trackers
from sim_fleet.traffic.trajectories import TrajectoryTable

from corridor import FRAME_S, vehicle_gids


def _row_of_three():
    """Three drones in a row along x over traffic of every heading (motion frames)."""
    n = 8
    angles = np.arange(n) * 2 * np.pi / n
    spread = TrajectoryTable.from_unsorted(
        t=np.zeros(n), vehicle_id=np.arange(n), x=150 + 50 * np.cos(angles),
        y=50 * np.sin(angles), heading=angles, speed=np.full(n, 10.0),
        length=np.full(n, 4.5), width=np.full(n, 1.8), vehicle_class=np.full(n, "car"),
        lane=np.zeros(n, dtype=int), colour=np.zeros((n, 3), dtype=np.uint8))
    roads, zones = fit_motion_frames(spread)
    points = np.column_stack([np.linspace(0.0, 300.0, 60), np.zeros(60)])
    layout = layout_grid(points, np.array([1.0, 0.0]), 3, 40.0)
    return parse_swarm(build_grid_swarm_mapping(roads, zones, layout, base_port=None))


def _overlap_x(grid, a: str, b: str) -> float:
    return float(grid.footprint(a).intersection(grid.footprint(b)).centroid.x)


def test_cars_in_view_of_two_drones_at_the_start_get_one_id_each_within_two_seconds():
    grid = _row_of_three()
    # Northbound cars standing in each overlap at the start, then driving off: both
    # drones of the overlap see each from the first frame.
    cars = [ScriptedVehicle(i + 1, ((0.0, x, -20.0 + 8 * i), (20.0, x, 180.0 + 8 * i)))
            for i, x in enumerate([_overlap_x(grid, "uav1", "uav2")] * 2
                                  + [_overlap_x(grid, "uav2", "uav3")] * 2)]
    assert all(len([a for a in grid.agents if shapely.contains_xy(grid.footprint(a), *c.state(
        0.0)[:2])]) == 2 for c in cars)
    trackers = ideal_trackers(grid)
    times = np.round(np.arange(0.0, 12.0, FRAME_S), 6)
    run = run_in_process(grid, HandoverParams(), times,
                         lambda agent, t: trackers[agent].observe(cars, t))
    gids = vehicle_gids(run, {agent: tracker.truth for agent, tracker in trackers.items()})
    assert all(len(gids[c.vehicle_id]) == 1 for c in cars), gids
    # The earlier drone of each pair minted the ID, the later one took it.
    assert [gids[c.vehicle_id][0].split("-")[0] for c in cars] == ["uav1"] * 2 + ["uav2"] * 2
    waits = [a.t_decided - a.t_entry for items in run.assignments.values() for a in items]
    assert waits and max(waits) <= 2.0, waits


def test_the_rules_apply_where_edges_carry_a_zone_both_ways_and_nowhere_else():
    from corridor import swarm
    from handover.wait_order import WaitOrder

    grid = _row_of_three()
    zone = grid.zones.ids[0]
    middle = WaitOrder(grid, "uav2")
    assert middle.both_ways("uav1", zone) and middle.both_ways("uav3", None)
    assert middle.mints_before("uav3", zone) and not middle.mints_before("uav1", zone)
    assert middle.never_waited_for(("uav1", "uav3"), zone) == ("uav1",)
    assert middle.earlier_feeders(zone) == ("uav1",) and middle.mints_first(("uav1",), zone)
    corridor = WaitOrder(swarm(), "uav2")  # eastbound from uav1, westbound from uav3
    for upstream, zone in (("uav1", "eastbound"), ("uav3", "westbound")):
        assert not corridor.both_ways(upstream, zone) and not corridor.mints_before(upstream,
                                                                                  zone)
        assert corridor.never_waited_for((upstream,), zone) == (upstream,)
        assert not corridor.mints_first((upstream,), zone)
