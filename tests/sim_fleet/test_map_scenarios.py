"""Road-network scenarios in SUMO: the crossroads, the roundabout and the arterial, their
trips, their networks read back as the agents' roads, and their traffic."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_fleet.traffic.map_scenarios import MAP_SCENARIOS, build_map_network, plan_trips
from sim_fleet.traffic.net_import import import_roads
from sim_fleet.traffic.sumo import run_map_traffic


@pytest.mark.parametrize("name", sorted(MAP_SCENARIOS))
def test_trips_leave_by_another_arm_from_every_arm(name):
    scenario = MAP_SCENARIOS[name]
    plan = plan_trips(scenario, 3600.0, np.random.default_rng(0))
    pairs = [tuple(p.route.split()) for p in plan]
    origins = {a.split("_")[0] for a, _ in pairs}
    destinations = {b.split("_")[1] for _, b in pairs}
    assert origins == destinations == set(scenario.arms())
    assert all(a.split("_")[0] != b.split("_")[1] for a, b in pairs)  # no U-turns
    expected = scenario.arm_veh_h * len(scenario.arms())
    assert abs(len(plan) - expected) < 4 * math.sqrt(expected)  # Poisson, four sigma


def test_the_crossroads_network_has_every_turn_as_a_movement(tmp_path):
    roads = import_roads(build_map_network(MAP_SCENARIOS["intersection"], tmp_path))
    movements = {m for j in roads.network.junctions for m in j.movements}
    for arm in "nsew":
        exits = {b for a, b in movements if a == f"{arm}_c"}
        assert exits == {f"c_{other}" for other in "nsew" if other != arm}
    assert roads.network.frame("w_c").width_m == pytest.approx(6.4)  # two lanes of 3.2 m


def test_the_roundabout_ring_is_one_way_and_joined_to_its_arms(tmp_path):
    roads = import_roads(build_map_network(MAP_SCENARIOS["roundabout"], tmp_path))
    movements = {m for j in roads.network.junctions for m in j.movements}
    assert ("r0_r1", "r1_r2") in movements and ("r1_r0", "r0_r7") not in movements
    assert ("e_r0", "r0_r1") in movements  # entering the ring the way it turns


def test_traffic_turns_and_repeats_for_a_seed(tmp_path):
    first, net = run_map_traffic(MAP_SCENARIOS["intersection"], 60.0, 3, work_dir=tmp_path)
    again, _ = run_map_traffic(MAP_SCENARIOS["intersection"], 60.0, 3, work_dir=tmp_path)
    assert np.array_equal(first.x, again.x) and np.array_equal(first.vehicle_id,
                                                               again.vehicle_id)
    turned = 0
    for vehicle in first.vehicle_ids():
        rows = first.vehicle_id == vehicle
        heading = first.heading[rows]
        change = abs(math.remainder(float(heading[-1] - heading[0]), 2.0 * math.pi))
        turned += change > math.radians(60.0)
    assert turned >= 3
    # Every vehicle stays on the map's roads: within a carriageway of some road.
    roads = import_roads(net)
    xy = np.column_stack([first.x, first.y])
    near = np.full(len(xy), np.inf)
    for frame in roads.network.segments.values():
        s, d = frame.to_road(xy)
        beyond = np.maximum(np.maximum(-s, s - frame.length_m), 0.0)
        near = np.minimum(near, np.hypot(beyond, np.abs(d)))
    assert np.percentile(near, 99) < 12.0
