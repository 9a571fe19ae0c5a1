"""Identity where roads meet: drones that see a vehicle at once agree on its ID
(``handover/agreement.py``), and a track of no zone yet (no heading on a map's road, whose
zone is either side of it) continues or re-enters as on a corridor."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np

from handover.agreement import AgreementChecks, Check, IdOrigin
from handover.engine import HandoverEngine
from handover.records import Observation
from handover.messages import Claim, Offer, Rename, Watermark
from handover.offers import InboundOffer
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


def test_a_car_flickering_over_one_frame_tracks_at_the_entry_keeps_its_id():
    # A map's one-way road carries one zone of either side, and a car on it a lane left of
    # the centreline. Driving into uav2 (from 10.9 s) it is lost three times, and each
    # track of one frame has no heading: its zone is the road's, or the next track could
    # continue none of them, and took a new ID where the upstream's offer was taken.
    car = ScriptedVehicle(1, ((0.0, 0.0, 1.6), (25.0, 300.0, 1.6)),
                          hidden=(("uav2", 11.2, 11.5), ("uav2", 11.6, 11.9),
                                  ("uav2", 12.0, 12.3)))
    assert run_on_the_map(car, 25.0) == ["uav1-1"]


def test_two_neighbours_that_feed_each_other_agree_which_id_stays():
    # UAVDT M0209: a car standing in the overlap from the start. uav2 saw it at 0.03 s but
    # offered it to uav1 only at 18.7 s (no heading, so no zone, until it moved); uav1 saw
    # it at 1.5 s and offered it at 1.6 s. Each checks its own ID against the other's offer.
    at_uav2 = AgreementChecks("uav2", (), HandoverParams())
    at_uav2.record("uav2-5", IdOrigin(0.03))
    at_uav1 = AgreementChecks("uav1", (), HandoverParams())
    at_uav1.record("uav1-14", IdOrigin(1.53))
    from_uav1, from_uav2 = InboundOffer("uav1-14", "z", 1.63), InboundOffer("uav2-5", "z", 18.73)
    entry = SimpleNamespace(t=20.0)  # the checks' state: when, and where (unused here)
    uav2_check = Check(5, "uav2-5", "uav1", entry)
    uav1_check = Check(14, "uav1-14", "uav2", entry)
    # By each ID's first sighting at home, each kept its own for 30 s: two IDs, one car.
    assert not at_uav2.wins(uav2_check, from_uav1) and not at_uav1.wins(uav1_check, from_uav2)
    # By when each offered it to the other (what both hold), exactly one gives way.
    assert at_uav2.wins(uav2_check, from_uav1, offered_back=18.73)
    assert not at_uav1.wins(uav1_check, from_uav2, offered_back=1.63)


def test_an_agreement_check_never_takes_an_id_another_track_here_shows():
    # Two cars enter uav2 side by side at t = 2 s; uav1 offers neither in time, and uav2
    # mints both. From 10 s uav1 offers uav2's own ID of the first car (it took it back,
    # say) with the second car's path, sighted earlier: the check of the second car must
    # not take it while the first car's track still shows it.
    engine = HandoverEngine("uav2", swarm(), HandoverParams())
    sent, announced, lane = 0, None, EAST_LANES[1]
    for k in range(20, 160):
        now = round(FRAME_S * k, 6)
        x = 150.0 + SPEED * (now - 2.0)
        inbox: list = []
        if 10.0 <= now <= 11.0 and k % 10 == 0:
            first_gid = engine.gid_of(1)
            for t in ([2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0] if now == 10.0 else []) + [now]:
                sent += 1
                inbox.append(Offer("uav1", "uav2", sent, first_gid, "eastbound", 1.5, t,
                                   150.0 + SPEED * (t - 2.0), lane / 14.0, SPEED, 0.0,
                                   announced))
        inbox.append(Watermark("uav1", now, {"uav2": sent}))
        announced = now
        engine.step([Observation(1, x, Y, SPEED, 0.0), Observation(2, x, lane, SPEED, 0.0)],
                    inbox, now)
    assert (engine.gid_of(1), engine.gid_of(2)) == ("uav2-1", "uav2-2")


def uav2_renamed_by(rename: Rename) -> tuple[str | None, list[Rename]]:
    """uav2 takes uav1's ID ``uav1-4`` for a car entering at t = 2 s, offered in time; at
    12 s ``rename`` arrives. Returns the car's ID at uav2 at the end, and the renames uav2
    sent on."""
    engine = HandoverEngine("uav2", swarm(), HandoverParams())
    sent, announced, renames = 0, None, []
    for k in range(20, 160):
        now = round(FRAME_S * k, 6)
        inbox: list = []
        if k % 10 == 0 and now <= 8.0:
            sent += 1
            inbox.append(Offer("uav1", "uav2", sent, "uav1-4", "eastbound", 1.5, now,
                               150.0 + SPEED * (now - 2.0), Y / 14.0, SPEED, 0.0, announced))
        inbox.append(Watermark("uav1", now, {"uav2": sent}))
        announced = now
        if now == 12.0:
            inbox.append(rename)
        outbox = engine.step([Observation(1, 150.0 + SPEED * (now - 2.0), Y, SPEED, 0.0)],
                             inbox, now)
        renames += [m for m in outbox if isinstance(m, Rename)]
    return engine.gid_of(1), renames


def test_a_track_follows_its_upstreams_rename_of_the_id_it_took_and_passes_it_on():
    gid, sent_on = uav2_renamed_by(Rename("uav1", "uav2", 11.9, "uav1-4", "uav3-9"))
    assert gid == "uav3-9"
    # To each downstream: uav3, and uav1 too (the corridor's westbound traffic).
    assert sorted((r.receiver, r.old_gid, r.new_gid) for r in sent_on) == [
        ("uav1", "uav1-4", "uav3-9"), ("uav3", "uav1-4", "uav3-9")]


def test_a_rename_of_an_id_not_taken_from_its_sender_or_for_another_receiver_is_ignored():
    assert uav2_renamed_by(Rename("uav3", "uav2", 11.9, "uav1-4", "uav3-9")) == ("uav1-4", [])
    assert uav2_renamed_by(Rename("uav1", "uav3", 11.9, "uav1-4", "uav3-9")) == ("uav1-4", [])
    assert uav2_renamed_by(Rename("uav1", "uav2", 11.9, "uav1-5", "uav3-9")) == ("uav1-4", [])
