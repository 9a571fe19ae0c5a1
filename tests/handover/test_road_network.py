"""Road networks: the swarm file's [[roads]] and [[junctions]], locating vehicles on them, and a
vehicle that turns inside an overlap keeping its ID through a junction movement."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from handover.params import HandoverParams
from handover.road import MIN_LATERAL_SCALE_M, RoadFrame
from handover.road_network import Junction, RoadMap, RoadNetwork
from handover.topology import TopologyError, parse_swarm
from handover.zones import Zone, ZoneSet
from sim_fleet.evaluation.inprocess import run_in_process
from sim_fleet.traffic.scripted import ScriptedVehicle, ideal_trackers
from corridor import vehicle_gids

# A main road east from x = 0 to 300 and a side road north from the junction at x = 150.
# uav1 watches the main road west of the junction, uav2 the junction and the side road.
LANE = -1.75  # the right-hand lane of each road, m


def network_file(with_junction: bool = True) -> dict:
    mapping = {
        "swarm": {"name": "junction"},
        "defaults": {"camera": {"width_px": 3840, "height_px": 2160, "hfov_deg": 84.0}},
        "roads": [
            {"id": "main", "centreline": [[0.0, 0.0], [300.0, 0.0]], "width_m": 7.0},
            {"id": "side", "centreline": [[150.0, 0.0], [150.0, 200.0]], "width_m": 7.0},
        ],
        "zones": [
            {"id": "main_east", "side": -1, "direction": 1, "road": "main"},
            {"id": "side_north", "side": -1, "direction": 1, "road": "side"},
        ],
        "agents": [
            {"id": "uav1", "pose": {"x": 85.0, "y": 0.0, "altitude_m": 94.0}},
            {"id": "uav2", "pose": {"x": 150.0, "y": 30.0, "altitude_m": 94.0}},
        ],
        "edges": [{"from": "uav1", "to": "uav2", "zones": ["main_east", "side_north"],
                   "polygon": [[65.0, -18.0], [170.0, -18.0], [170.0, 47.0], [65.0, 47.0]]}],
    }
    if with_junction:
        mapping["junctions"] = [{"id": "j1", "movements": [["main_east", "side_north"]]}]
    return mapping


def turning_car() -> ScriptedVehicle:
    """East on the main road, north onto the side road at the junction; a building on the
    corner hides it from uav2 until it has turned."""
    x_turn = 150.0 - LANE
    return ScriptedVehicle(1, ((0.0, 0.0, LANE), (x_turn / 12.0, x_turn, LANE),
                               (x_turn / 12.0 + 150.0 / 12.0, x_turn, 150.0)),
                           hidden=(("uav2", 0.0, x_turn / 12.0 + 2.0),))


def run(mapping: dict, vehicle: ScriptedVehicle) -> list[str]:
    swarm = parse_swarm(mapping)
    trackers = ideal_trackers(swarm)
    times = np.round(np.arange(0.0, 30.0, 0.1), 6)
    result = run_in_process(swarm, HandoverParams(), times,
                            lambda agent, t: trackers[agent].observe([vehicle], t))
    return vehicle_gids(result, {a: tr.truth for a, tr in trackers.items()})[1]


def test_a_car_turning_in_the_overlap_keeps_its_id_through_the_junction_movement():
    assert run(network_file(), turning_car()) == ["uav1-1"]


def test_without_the_movement_the_turned_car_gets_a_new_id():
    # The offer is of the main road's zone, the entry of the side road's: only a movement
    # joins them.
    assert run(network_file(with_junction=False), turning_car()) == ["uav1-1", "uav2-1"]


def test_locate_puts_each_vehicle_on_its_own_road_and_measures_it_there():
    swarm = parse_swarm(network_file())
    xy = np.array([[50.0, LANE], [150.0 - LANE, 80.0], [150.0 - LANE, 2.0], [50.0, -30.0]])
    heading = np.array([0.0, math.pi / 2, math.pi / 2, 0.0])
    where = swarm.map.locate(xy, heading, np.ones(4, dtype=bool))
    ids = [swarm.zones.ids[z] if z >= 0 else None for z in where.zone]
    # At the junction the heading picks the road; 30 m off the main road is still its zone
    # (no other road there), measured on it.
    assert ids == ["main_east", "side_north", "side_north", "main_east"]
    assert where.s.tolist() == pytest.approx([50.0, 80.0, 2.0, 50.0])
    assert where.d.tolist() == pytest.approx([LANE, LANE, LANE, -30.0])
    # y_rel is a share of the lateral scale: the 7 m roads' width, at least 14 m.
    scale = MIN_LATERAL_SCALE_M
    assert where.y_rel.tolist() == pytest.approx([LANE / scale] * 3 + [-30 / scale])


def test_a_vehicle_of_no_heading_joins_a_carriageway_s_one_zone_on_either_side():
    one_way = RoadFrame(np.array([[0.0, 0.0], [100.0, 0.0]]), 7.0)
    zone = Zone("east", 0, 1, "road")
    xy = np.array([[50.0, 1.6], [50.0, -1.6]])
    untrusted = np.zeros(2, dtype=bool)
    heading = np.zeros(2)
    road = RoadMap(RoadNetwork({"road": one_way}), ZoneSet((zone,)))
    assert road.locate(xy, heading, untrusted).zone.tolist() == [0, 0]
    assert road.zone_on_side(0, 1.6) == road.zone_on_side(0, -1.6) == "east"
    # A motion frame is no road: a standing vehicle on it need not be of its stream.
    frame = RoadMap(RoadNetwork({"road": one_way}, unbounded=frozenset({"road"})),
                    ZoneSet((zone,)))
    assert frame.locate(xy, heading, untrusted).zone.tolist() == [-1, -1]


def test_reframe_carries_road_coordinates_through_the_ground():
    roads = parse_swarm(network_file()).map
    main, side = roads.segment_index("main_east"), roads.segment_index("side_north")
    scale = MIN_LATERAL_SCALE_M
    s, y_rel = roads.reframe([main], [151.75], [10.0 / scale], side)
    assert (s[0], y_rel[0] * scale) == pytest.approx((10.0, LANE))


def test_a_corridor_file_is_a_network_of_one_road():
    mapping = network_file()
    mapping["road"] = {"centreline": [[0.0, 0.0], [300.0, 0.0]], "width_m": 7.0}
    for key in ("roads", "junctions"):
        del mapping[key]
    for zone in mapping["zones"]:
        zone.pop("road")
    mapping["zones"][1].update(side=1, direction=-1)
    mapping["edges"][0]["zones"] = ["main_east"]
    swarm = parse_swarm(mapping)
    assert list(swarm.roads.segments) == ["road"] and swarm.road.length_m == 300.0


def _set(path, value):
    def mutate(m):
        target = m
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value
    return mutate


@pytest.mark.parametrize("mutate, message", [
    (_set(["roads", 1, "centreline"], [[150.0, 0.0], [150.0, 0.0]]),
     "roads[1]: road centreline segment 0 has zero length"),
    (_set(["junctions", 0, "movements"], []), "junctions[0]: junction 'j1' has no movements"),
    (_set(["junctions", 0, "movements"], [["main_east", "nowhere"]]),
     "junction 'j1' movement 0: unknown zone 'nowhere'"),
    (_set(["junctions", 0, "movements"], [["main_east", "main_east"]]),
     "movement 0 joins zone 'main_east' to itself"),
    (_set(["zones", 1], {"id": "main_west", "side": 1, "direction": -1, "road": "main"}),
     "road 'side' carries no zone: a dangling road segment"),
    (_set(["zones", 1, "road"], "ring"), "zone 'side_north' lies on unknown road 'ring'"),
    (_set(["roads", 1, "id"], "main"), "roads[1].id 'main' is already a road"),
    (_set(["roads", 1, "bounded"], "no"), "roads[1].bounded must be true or false"),
    (_set(["road"], {"centreline": [[0.0, 0.0], [1.0, 0.0]], "width_m": 7.0}),
     "both [road] and [[roads]]"),
])
def test_every_bad_road_network_is_named_in_one_line(mutate, message):
    mapping = copy.deepcopy(network_file())
    mutate(mapping)
    with pytest.raises(TopologyError) as err:
        parse_swarm(mapping)
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_movements_decide_which_zones_an_entry_accepts():
    roads = RoadNetwork({"a": RoadFrame(np.array([[0.0, 0.0], [10.0, 0.0]]), 7.0),
                         "b": RoadFrame(np.array([[0.0, 0.0], [0.0, 10.0]]), 7.0)},
                        (Junction("j", (("a_east", "b_north"),)),))
    zones = ZoneSet((Zone("a_east", -1, 1, "a"), Zone("b_north", -1, 1, "b")))
    roadmap = RoadMap(roads, zones)
    assert roadmap.accepts("b_north") == {"a_east", "b_north"}
    assert roadmap.accepts("a_east") == {"a_east"}  # movements have a direction
    assert roadmap.accepts(None) == {"a_east", "b_north"}  # no zone: its heading is unknown
