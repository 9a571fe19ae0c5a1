"""Identity where roads meet: drones that see a vehicle at once agree on its ID
(``handover/agreement.py``), and a track of no zone yet (no heading on a map's road, whose
zone is either side of it) continues or re-enters as on a corridor."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from handover.engine import HandoverEngine
from handover.records import Observation
from handover.messages import Claim, Offer, Watermark
from handover.params import HandoverParams
from handover.swarm_file import parse_swarm
from sim_fleet.evaluation.inprocess import run_in_process
from sim_fleet.traffic.scripted import ScriptedVehicle, ideal_trackers

from corridor import EAST_LANES, FRAME_S, swarm, vehicle_gids

Y = EAST_LANES[0]
SPEED = 5.0


def uav2_with_a_late_offer(params: HandoverParams, uav1_first_t: float
                           ) -> tuple[str | None, list[Claim]]:
    """uav2 follows a car east through the uav1 -> uav2 overlap (x 150..200) from t = 2 s.
    uav1 had no ID for it in time: its watermark moved on without the car, and uav2 minted
    one at the entry's second horizon (9.5 s). From t = 10 s uav1 offers the car (first
    sighted in the overlap at ``uav1_first_t``), its samples published after the watermark
    had passed them.
    Returns the car's ID at uav2 at the end, and uav2's claims."""
    engine = HandoverEngine("uav2", swarm(), params)
    claims, sent, announced = [], 0, None
    for k in range(20, 160):
        now = round(FRAME_S * k, 6)
        x = 150.0 + SPEED * (now - 2.0)
        inbox: list = []
        if 10.0 <= now <= 11.0 and k % 10 == 0:  # a sample a second, its ID known at 10 s
            for t in ([2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0] if now == 10.0 else []) + [now]:
                sent += 1
                inbox.append(Offer("uav1", "uav2", sent, "uav1-4", "eastbound", uav1_first_t,
                                   t, 150.0 + SPEED * (t - 2.0), Y / 14.0, SPEED, 0.0,
                                   announced))
        inbox.append(Watermark("uav1", now, {"uav2": sent}))
        announced = now
        outbox = engine.step([Observation(1, x, Y, SPEED, 0.0)], inbox, now)
        claims += [m for m in outbox if isinstance(m, Claim)]
    return engine.gid_of(1), claims


def test_an_id_minted_before_the_upstreams_offer_came_gives_way_to_it():
    # uav1 saw the car in the overlap (t 1.5) before uav2 did (t 2): its ID wins.
    gid, claims = uav2_with_a_late_offer(HandoverParams(), uav1_first_t=1.5)
    assert gid == "uav1-4"
    assert [(c.receiver, c.gid, c.local_id) for c in claims] == [("uav1", "uav1-4", 1)]


def test_an_offer_sighted_after_the_own_id_does_not_replace_it():
    gid, claims = uav2_with_a_late_offer(HandoverParams(), uav1_first_t=2.5)
    assert gid == "uav2-1" and claims == []


def test_without_agreement_checks_the_minted_id_stays():
    params = HandoverParams(agreement_interval_s=0.0)
    assert uav2_with_a_late_offer(params, uav1_first_t=1.5) == ("uav2-1", [])


def test_the_paper_mode_never_checks():
    params = HandoverParams(mode="paper")
    assert uav2_with_a_late_offer(params, uav1_first_t=1.5)[0] != "uav1-4"


def map_road_swarm():
    """A map's one-way road (one zone on either side of its centreline, as ``plan --roads``
    writes them): uav1 over x 0..170, uav2 over x 130..300."""
    return parse_swarm({
        "swarm": {"name": "street"},
        "defaults": {"camera": {"width_px": 3840, "height_px": 2160, "hfov_deg": 84.0}},
        "roads": [{"id": "main", "centreline": [[0.0, 0.0], [300.0, 0.0]], "width_m": 7.0}],
        "zones": [{"id": "main_east", "side": 0, "direction": 1, "road": "main"}],
        "agents": [{"id": "uav1", "pose": {"x": 85.0, "y": 0.0, "altitude_m": 94.0}},
                   {"id": "uav2", "pose": {"x": 215.0, "y": 0.0, "altitude_m": 94.0}}],
        "edges": [{"from": "uav1", "to": "uav2", "zones": ["main_east"],
                   "polygon": [[131.0, -18.0], [169.0, -18.0], [169.0, 18.0],
                               [131.0, 18.0]]}],
    })


def run_on_the_map(vehicle: ScriptedVehicle, duration_s: float) -> list[str]:
    """The car's IDs through both drones, with trackers that, as real ones, know neither
    speed nor heading on a track's first frame."""
    topology = map_road_swarm()
    trackers = ideal_trackers(topology)
    known: dict[str, set[int]] = {agent: set() for agent in trackers}

    def observe(agent: str, t: float) -> list[Observation]:
        observations = trackers[agent].observe([vehicle], t)
        fresh = {o.local_id for o in observations} - known[agent]
        known[agent] |= fresh
        return [replace(o, speed=0.0, heading=0.0, heading_known=False)
                if o.local_id in fresh else o for o in observations]

    times = np.round(np.arange(0.0, duration_s, FRAME_S), 6)
    run = run_in_process(topology, HandoverParams(), times, observe)
    return vehicle_gids(run, {agent: tr.truth for agent, tr in trackers.items()})[1]


def test_a_standing_car_in_a_queue_that_reappears_keeps_its_id():
    # It stands at a signal from 5 s to 25 s; uav1 loses it for 8 s (longer than
    # continuation_window_s and track_forget_s) and finds it standing: no heading, no zone.
    car = ScriptedVehicle(1, ((0.0, 10.0, -1.6), (5.0, 60.0, -1.6), (25.0, 60.0, -1.6),
                              (35.0, 160.0, -1.6), (45.0, 260.0, -1.6)),
                          hidden=(("uav1", 8.0, 16.0),))
    assert run_on_the_map(car, 50.0) == ["uav1-1"]
