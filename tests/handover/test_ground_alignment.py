"""Alignment of an upstream's ground plane with a drone's own (handover/ground_alignment.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from handover.alignment import REESTIMATE_S
from handover.ground_alignment import GroundAlignment, GroundTransform, OfferShift, fit_transform
from handover.offer_table import OfferTable
from handover.offers import InboundOffer, OfferSample
from handover.params import HandoverParams
from handover.road import RoadFrame
from handover.road_network import RoadMap, RoadNetwork
from handover.zones import Zone, ZoneSet
from protocol.memory_bus import InMemoryNetwork
from sim_fleet.evaluation.inprocess import run_in_process
from sim_fleet.traffic.scripted import cruise, ideal_trackers

from corridor import EAST_LANES, FRAME_S, swarm, vehicle_gids

DRONE = np.array([40.0, 50.0])  # the compass bias turns the ground about the drone


def truth(angle_deg: float, shift: tuple[float, float]):
    """Own ground point of an upstream one: turned about ``DRONE``, then shifted."""
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    turn = np.array([[c, -s], [s, c]])
    return lambda p: (np.asarray(p) - DRONE) @ turn.T + DRONE + np.asarray(shift)


def traffic_of_any_shape(n_vehicles: int, rng: np.random.Generator):
    """Per vehicle: 4 positions (upstream frame) along a path of its own heading through an
    overlap around (100, 50), and that heading."""
    for v in range(n_vehicles):
        heading = rng.uniform(-math.pi, math.pi)
        start = np.array([100.0, 50.0]) - 20.0 * np.array([math.cos(heading), math.sin(heading)])
        yield v, heading, [start + 12.0 * k * np.array([math.cos(heading), math.sin(heading)])
                           + rng.normal(0.0, 0.5, 2) for k in range(4)]


def pairs_of(angle_deg: float, shift: tuple[float, float], rng: np.random.Generator
             ) -> np.ndarray:
    """Rows t, upstream x, y, own x, y, vehicle: 10 vehicles 4 times each, each sample also
    paired with the car 7 m ahead in its queue (8 of them) and with two strangers."""
    to_own = truth(angle_deg, shift)
    rows = []
    for v, heading, positions in traffic_of_any_shape(10, rng):
        ahead = 7.0 * np.array([math.cos(heading), math.sin(heading)])
        for k, up in enumerate(positions):
            own = to_own(up) + rng.normal(0.0, 0.1, 2)
            rows.append((v + k, *up, *own, v))
            if v < 8:
                rows.append((v + k, *up, *(own + ahead + rng.normal(0.0, 0.3, 2)), v))
            for _ in range(2):
                rows.append((v + k, *up, *(up + rng.uniform(-12, 12, 2)), v))
    return np.array(rows)


def worst_miss(transform: GroundTransform, to_own) -> float:
    """The largest distance (m) between estimated and true own points over the overlap."""
    grid = np.array([(x, y) for x in range(75, 126, 5) for y in range(25, 76, 5)], dtype=float)
    return float(np.hypot(*(transform.apply(grid) - to_own(grid)).T).max())


@pytest.mark.parametrize("angle_deg, shift", [(3.0, (2.0, -1.5)), (-3.0, (-1.0, 2.5)),
                                              (5.0, (0.5, 0.5)), (0.0, (0.0, 0.0))])
def test_a_known_turn_and_shift_is_recovered_among_queue_gaps_and_strangers(angle_deg, shift):
    transform = fit_transform(pairs_of(angle_deg, shift, np.random.default_rng(7)))
    assert transform is not None and transform.vehicles == 10
    assert math.degrees(transform.angle) == pytest.approx(angle_deg, abs=0.3)
    assert worst_miss(transform, truth(angle_deg, shift)) < 0.3


def test_no_estimate_from_too_little_evidence():
    rng = np.random.default_rng(1)
    up = rng.uniform(80, 120, (6, 2))
    strangers = np.column_stack([np.arange(6.0), up, up + rng.uniform(-12, 12, (6, 2)),
                                 np.arange(6)])
    assert fit_transform(strangers) is None  # pairs that agree on nothing
    assert fit_transform(strangers[:1]) is None  # one pair
    one_vehicle = pairs_of(3.0, (2.0, -1.5), rng)
    assert fit_transform(one_vehicle[one_vehicle[:, 5] == 0]) is None  # agreeing with itself
    assert GroundAlignment().at(100.0) is None  # nothing learnt


def samples_of(angle_deg: float, shift: tuple[float, float], seed: int):
    """Own frames and offer samples (gid, t, published_after, x, y, heading) of 6 vehicles
    crossing an overlap 3 s apart, 1 s between samples; vehicles 4 and 5 got their IDs late
    (their samples were published after the watermark had passed 20.5 s)."""
    to_own = truth(angle_deg, shift)
    rng = np.random.default_rng(seed)
    own: dict[float, list] = {}
    offers = []
    for v, heading, positions in traffic_of_any_shape(6, rng):
        for k, up in enumerate(positions):
            t = round(3.0 * v + k, 1)
            x, y = to_own(up)
            own.setdefault(t, []).append((float(x), float(y), heading))
            after = 20.5 if v >= 4 else -math.inf
            offers.append((f"uav1-{v}", t, after, float(up[0]), float(up[1]), heading))
    return own, offers


def learnt(own, offers, order: list[int], ask_every_frame: bool) -> list:
    """The estimates at every horizon of a run fed ``offers`` in ``order``, all before the
    last frame's watermark; learnt at every frame or only when asked."""
    edge = GroundAlignment()
    for i in order:
        edge.offer(*offers[i])
        edge.offer(*offers[i])  # delivered twice: counts once
    estimates = []
    for t in sorted(own):
        edge.observe(t, own[t])
        if ask_every_frame:
            edge.learn_until(t)
    for horizon in np.arange(0.0, 40.0, 0.5):
        estimates.append(edge.at(float(horizon)))
    return estimates


def test_estimates_depend_on_data_time_only_not_on_arrival_order():
    own, offers = samples_of(3.0, (2.0, -1.5), seed=3)
    forward = learnt(own, offers, list(range(len(offers))), ask_every_frame=True)
    shuffled = np.random.default_rng(0).permutation(len(offers)).tolist()
    assert learnt(own, offers, shuffled, ask_every_frame=False) == forward
    assert learnt(own, offers, shuffled[::-1], ask_every_frame=True) == forward
    # It learns: nothing before two agreeing pairs, the truth once vehicles have crossed.
    assert forward[0] is None and forward[-1] is not None
    assert worst_miss(forward[-1], truth(3.0, (2.0, -1.5))) < 0.5


def test_a_late_sample_counts_only_from_the_quantum_after_its_watermark():
    own, offers = samples_of(0.0, (3.0, 0.0), seed=3)
    late = [o for o in offers if o[0] in ("uav1-4", "uav1-5")]
    edge = GroundAlignment()
    for t in sorted(own):
        edge.observe(t, own[t] if t >= 12.0 else [])  # only vehicles 4 and 5 are seen
    for o in late:
        edge.offer(*o)
    first_counted = (math.floor(late[0][2] / REESTIMATE_S) + 1) * REESTIMATE_S
    assert edge.at(first_counted - 0.1) is None
    assert edge.at(first_counted) is not None


def one_road_map() -> RoadMap:
    road = RoadFrame(np.array([[0.0, 0.0], [200.0, 0.0]]), 14.0)
    zones = ZoneSet((Zone("east", -1, 1, "main"), Zone("west", 1, -1, "main")))
    return RoadMap(RoadNetwork({"main": road}), zones)


def test_offers_are_moved_into_the_own_frame_and_a_move_under_the_deadband_is_not():
    roads = one_road_map()
    table = OfferTable()
    offer = InboundOffer("uav1-1", "east", 10.0)
    table.add_offer(offer)
    for t, s in ((10.0, 100.0), (11.0, 110.0)):
        table.add_sample("uav1-1", OfferSample(t, s, -0.25, 10.0, 0.0))
    samples = table.samples(20.0, np.array([True]))
    shifted = GroundTransform(0.0, (2.0, 1.4), (100.0, 0.0), 10, 3)
    moved = OfferShift(roads, {"uav1": shifted}).apply("uav1", table, samples)
    scale = roads.frame(0).lateral_scale_m
    assert moved.fields[1].tolist() == pytest.approx([102.0, 112.0])
    assert moved.fields[2].tolist() == pytest.approx([-0.25 + 1.4 / scale] * 2)
    tiny = GroundTransform(0.0, (0.2, 0.1), (100.0, 0.0), 10, 3)
    kept = OfferShift(roads, {"uav1": tiny}).apply("uav1", table, samples)
    assert np.array_equal(kept.fields, samples.fields)
    assert OfferShift(roads, {}).apply("uav1", table, samples) is samples


def two_road_swarm():
    """deploy/'s corridor with a second road far from every view: a map of several roads,
    where the ground alignment stands in for the road-frame one."""
    corridor = swarm()
    spur = RoadFrame(np.array([[0.0, 400.0], [100.0, 400.0]]), 14.0)
    zones = ZoneSet((*corridor.zones.zones, Zone("spur-e", -1, 1, "spur"),
                     Zone("spur-w", 1, -1, "spur")),
                    corridor.zones.lateral_deadband_m, corridor.zones.cos_min)
    roads = RoadNetwork({**corridor.roads.segments, "spur": spur})
    return replace(corridor, roads=roads, zones=zones)


def biased_run(params: HandoverParams, network: InMemoryNetwork | None = None):
    """An eastbound platoon on the outer lane; uav2 sees the ground turned 2 degrees about
    itself and shifted (2 m, -1 m): 2.6 m sideways 75 m out, past the lateral gate."""
    topology = two_road_swarm()
    trackers = ideal_trackers(topology)
    cars = [cruise(i, 0.0, -20.0 - 25.0 * i, 520.0, EAST_LANES[1], 12.0) for i in range(6)]
    pose = topology.agents["uav2"].pose
    centre = np.array([pose.x, pose.y])
    c, s = math.cos(math.radians(2.0)), math.sin(math.radians(2.0))

    def observe(agent, t):
        seen = trackers[agent].observe(cars, t)
        if agent != "uav2":
            return seen
        moved = []
        for o in seen:
            x, y = o.x - centre[0], o.y - centre[1]
            moved.append(replace(o, x=centre[0] + c * x - s * y + 2.0,
                                 y=centre[1] + s * x + c * y - 1.0,
                                 heading=o.heading + math.radians(2.0)))
        return moved

    times = np.round(np.arange(0.0, 75.0, FRAME_S), 6)
    run = run_in_process(topology, params, times, observe, network)
    return vehicle_gids(run, {a: tr.truth for a, tr in trackers.items()})


def test_on_a_map_of_roads_a_turned_drone_keeps_every_id_whatever_the_network_does():
    aligned = biased_run(HandoverParams())
    assert all(len(ids) == 1 for ids in aligned.values()), aligned
    plain = biased_run(HandoverParams(mode="paper"))
    assert sum(len(ids) > 1 for ids in plain.values()) >= 5, plain
    network = InMemoryNetwork(delay_s=0.4, jitter_s=0.6, duplicate_prob=0.2, reorder=True,
                              rng=np.random.default_rng(11))
    assert biased_run(HandoverParams(), network) == aligned


def test_a_false_lock_gives_way_where_more_vehicles_meet_where_they_were_measured():
    # A queue at a crossroads with exact poses: three cars offered where this drone sees
    # only the car ahead of each, 11 m on, agree on that gap, and the estimate locks on it.
    edge = GroundAlignment()

    def drive(t0: float, t1: float, starts: list[tuple[float, float]], ahead_m: float) -> None:
        for t in np.arange(t0, t1, 0.5).round(6).tolist():
            own = []
            for k, (x0, y0) in enumerate(starts):
                x = x0 + 10.0 * (t - t0)
                edge.offer(f"v{x0:.0f}-{y0:.0f}", t, -math.inf, x, y0, 0.0)
                own.append((x + ahead_m, y0, 0.0))
            edge.observe(t, own)
            edge.learn_until(t)

    drive(0.0, 8.0, [(0.0, 0.0), (40.0, 0.0), (80.0, 0.0)], ahead_m=11.0)
    assert edge.transform is not None and edge.transform.shift[0] == pytest.approx(11.0, abs=0.5)
    # Then five cars are each seen where they were offered: the poses agree after all.
    drive(8.0, 20.0, [(0.0, 60.0), (40.0, 60.0), (80.0, 60.0), (120.0, 60.0), (160.0, 60.0)],
          ahead_m=0.0)
    assert edge.transform is not None and edge.transform.vehicles == 5
    assert np.hypot(*edge.transform.shift) < 0.5 and edge.transform.angle == 0.0
