"""A restarted downstream engine and its upstream's sequence numbers: the resync floor.

uav1's engine hands one car to a fresh uav2 engine with no delay. uav1 restarts from its
journal's outgoing state (``restored``): its numbers go on from a previous life of uav2
(1..seq_base went there and were claimed).
"""

from __future__ import annotations

import numpy as np

from handover.engine import HandoverEngine
from handover.records import Assignment, Observation
from handover.messages import Claim, Offer, PeerState, ResyncFloor, Watermark
from handover.outgoing import OutgoingState
from handover.params import HandoverParams
from sim_fleet.traffic.scripted import cruise, ideal_trackers

from corridor import EAST_LANES, FRAME_S, swarm

CAR = cruise(1, 0.0, -20.0, 520.0, EAST_LANES[0], 15.0)
BASE = 500


def run_pair(seq_base: int, floor: int | None, drop_seq: int | None = None
             ) -> tuple[list[Assignment], int]:
    """uav2's assignments and offers lost, given the floor of its resync answer (None: no
    answer) and an offer of uav1 lost on the way (``drop_seq``)."""
    topology, params = swarm(), HandoverParams()
    trackers = ideal_trackers(topology)
    up = HandoverEngine("uav1", topology, params, restored=OutgoingState({"uav2": seq_base}))
    down = HandoverEngine("uav2", topology, params)
    to_down: list = [PeerState("uav3", False)]  # only uav1 hands over here
    if floor is not None:
        to_down.append(ResyncFloor("uav1", "uav2", 0.0, floor))
    to_up: list = []
    for t in np.round(np.arange(0.0, 45.0, FRAME_S), 6):
        claims = down.step(trackers["uav2"].observe([CAR], t), to_down, t)
        sent = up.step(trackers["uav1"].observe([CAR], t), to_up, t)
        to_up = [m for m in claims if isinstance(m, Claim)]
        to_down = [m for m in sent if not (isinstance(m, Offer) and m.seq == drop_seq)]
    return down.take_assignments(), down.upstreams["uav1"].offers_lost


def handover(assignments: list[Assignment]) -> Assignment:
    (taken,) = [a for a in assignments if a.upstream is not None]
    return taken


def test_a_fresh_engine_with_the_floor_decides_at_once_and_counts_no_loss():
    never_restarted, _ = run_pair(0, None)
    floored, lost = run_pair(BASE, BASE)
    assert lost == 0
    # As if uav2 had never had a previous life: same ID, decided at the same moment.
    assert handover(floored) == handover(never_restarted)
    assert handover(floored).gid == "uav1-1"
    # Without the floor it waits longest_wait_s for the numbers of its previous life, then
    # counts them lost: the artefact the floor removes.
    unfloored, lost = run_pair(BASE, None)
    assert lost == BASE
    late = handover(unfloored)
    assert late.gid == "uav1-1"
    assert late.t_decided >= handover(floored).t_decided + HandoverParams().longest_wait_s - 1.0


def test_an_offer_numbered_after_the_floor_and_never_delivered_is_still_lost():
    floored, _ = run_pair(BASE, BASE)
    missing, lost = run_pair(BASE, BASE, drop_seq=BASE + 1)
    assert lost == 1
    assert handover(missing).t_decided > handover(floored).t_decided


def test_a_restored_offer_is_claimed_or_expires_by_the_engines_rule_and_is_retired_once():
    topology, params = swarm(), HandoverParams()
    pending = [Offer("uav1", "uav2", 7, "uav1-3", "eastbound", 1.0, t, 180.0, 0.2, 12.0, 0.0)
               for t in (1.0, 2.0)]
    gone = Offer("uav1", "uav0", 2, "uav1-4", "eastbound", 1.0, 1.0, 180.0, 0.2, 12.0, 0.0)
    state = OutgoingState({"uav2": 7}, (*pending, gone))
    claimed = HandoverEngine("uav1", topology, params, epoch=1, restored=state)
    assert claimed.take_retired() == [("uav0", "uav1-4")]  # uav0 is no neighbour any more
    claimed.step([], [Claim("uav2", "uav1", "uav1-3", 2.5, 11)], 3.0)
    assert claimed.take_retired() == [("uav2", "uav1-3")] and claimed.claims_unknown == 0
    claimed.step([], [Claim("uav2", "uav1", "uav1-3", 2.5, 11)], 3.1)  # a duplicate
    assert claimed.take_retired() == []
    expiring = HandoverEngine("uav1", topology, params, epoch=1, restored=state)
    expiring.take_retired()
    expires_after = params.ttl_s(12.0) + params.track_forget_s
    expiring.step([], [], 2.0 + expires_after - 0.1)
    assert expiring.take_retired() == []
    outbox = expiring.step([], [], 2.0 + expires_after + 0.1)
    assert expiring.take_retired() == [("uav2", "uav1-3")]
    # Numbers go on from the previous run's; nothing restored is published again.
    assert not [m for m in outbox if isinstance(m, Offer)]
    (watermark,) = [m for m in outbox if isinstance(m, Watermark)]
    assert watermark.last_seq == {"uav2": 7}


def test_an_offer_whose_track_changed_its_id_is_retired_under_the_old_one():
    # Track 2 continues track 1 in uav1's offer area and offers under its ID; track 1 comes
    # back, takes it, and track 2 gets a new one: the old ID's offer is pending no more.
    topology, params = swarm(), HandoverParams()
    engine = HandoverEngine("uav1", topology, params)
    y = EAST_LANES[0]
    for k in range(5):
        engine.step([Observation(1, 160.0 + 1.2 * k, y, 12.0, 0.0)], [], 10.0 + 0.1 * k)
    offered = engine.step([Observation(2, 166.0, y, 12.0, 0.0)], [], 10.6)
    offered += engine.step([Observation(2, 167.2, y, 12.0, 0.0)], [], 10.7)
    assert {(m.gid, m.t) for m in offered if isinstance(m, Offer)} >= {("uav1-1", 10.6)}
    assert engine.take_retired() == []
    engine.step([Observation(1, 175.0, y - 3.5, 12.0, 0.0), Observation(2, 168.4, y, 12.0, 0.0)],
                [], 10.8)
    assert engine.gid_of(1) == "uav1-1" and engine.gid_of(2) == "uav1-2"
    assert engine.take_retired() == [("uav2", "uav1-1")]
