"""Scripted scenarios through three engines on the in-memory bus (deploy/swarm-3.toml)."""

from __future__ import annotations

from handover.params import HandoverParams
from sim_fleet.traffic.scripted import ScriptedVehicle, cruise

from corridor import EAST_LANES, WEST_LANES, run_script


def test_one_car_keeps_one_id_across_the_chain():
    gids = run_script([cruise(1, 0.0, -20.0, 520.0, EAST_LANES[0], 15.0)], duration_s=40.0)
    assert gids == {1: ["uav1-1"]}


def test_two_cars_side_by_side_overtaking_in_the_overlap_keep_their_ids():
    # Lane 1 car overtakes lane 0 car right inside the uav1->uav2 overlap (x 150..200).
    slow = cruise(1, 0.0, -20.0, 520.0, EAST_LANES[0], 13.0)
    fast = cruise(2, 0.0, -40.0, 520.0, EAST_LANES[1], 15.0)
    for params in (HandoverParams(mode="paper"), HandoverParams()):
        gids = run_script([slow, fast], duration_s=45.0, params=params)
        assert gids[1] == [gids[1][0]] and gids[2] == [gids[2][0]], params.mode
        assert gids[1] != gids[2]


def test_same_lane_platoon_8m_apart_keeps_its_ids():
    platoon = [cruise(i, 0.0, -20.0 - 8.0 * i, 520.0, EAST_LANES[0], 12.0) for i in range(6)]
    gids = run_script(platoon, duration_s=60.0)
    assert all(len(ids) == 1 for ids in gids.values()), gids
    assert len({ids[0] for ids in gids.values()}) == 6


def test_side_road_vehicle_at_uav3_overlap_edge_gets_a_new_id():
    mainline = cruise(1, 0.0, -20.0, 520.0, EAST_LANES[0], 15.0)
    # Comes up the south side road, beyond uav2's view, and turns into the corridor right at the
    # edge of uav3's entry area while the mainline car crosses the uav2->uav3 overlap.
    side = ScriptedVehicle(
        2, ((20.0, 356.0, -40.0), (23.0, 356.0, -5.25), (30.0, 440.0, -5.25)),
        hidden=(("uav3", 0.0, 22.5),),
    )
    gids = run_script([mainline, side], duration_s=45.0)
    assert gids[1] == ["uav1-1"]
    assert len(gids[2]) == 1 and gids[2][0].startswith("uav3-")


def _queue_stopped_in_overlap(stop_s: float) -> list[ScriptedVehicle]:
    """Three cars stop inside the uav1->uav2 overlap, half out of uav2's frame, for ``stop_s``."""
    cars = []
    for i, x_stop in enumerate((176.0, 168.0, 160.0)):
        t_arrive = (x_stop - 60.0) / 10.0
        t_go = 12.0 + stop_s + 0.8 * i  # the queue starts from its head
        cars.append(ScriptedVehicle(
            i, ((0.0, 60.0, EAST_LANES[0]), (t_arrive, x_stop, EAST_LANES[0]),
                (t_go, x_stop, EAST_LANES[0]),
                (t_go + (520.0 - x_stop) / 10.0, 520.0, EAST_LANES[0])),
            hidden=(("uav2", 0.0, t_go),),
        ))
    return cars


def test_queue_stopped_longer_than_static_ttl_keeps_ids_only_with_adaptive_ttl():
    cars = _queue_stopped_in_overlap(stop_s=30.0)  # static TTL is 10 s
    adaptive = run_script(cars, duration_s=90.0)
    assert all(len(ids) == 1 for ids in adaptive.values()), adaptive
    paper = run_script(cars, duration_s=90.0, params=HandoverParams(mode="paper"))
    assert all(len(ids) == 2 for ids in paper.values()), paper


def test_opposing_traffic_never_swaps_zones():
    vehicles = [
        cruise(1, 0.0, -20.0, 520.0, EAST_LANES[0], 15.0),
        cruise(2, 0.0, 520.0, -20.0, WEST_LANES[0], 15.0),
        cruise(3, 2.0, -20.0, 520.0, EAST_LANES[1], 15.0),
        cruise(4, 2.0, 520.0, -20.0, WEST_LANES[1], 15.0),
    ]
    for mode in ("fifo", "paper", "skyrelay"):
        gids = run_script(vehicles, duration_s=45.0, params=HandoverParams(mode=mode))
        assert all(len(ids) == 1 for ids in gids.values()), (mode, gids)
        assert gids[1][0].startswith("uav1-") and gids[3][0].startswith("uav1-")
        assert gids[2][0].startswith("uav3-") and gids[4][0].startswith("uav3-")
