"""An ID minted while an upstream was not heard (gone, or its link cut) is checked against
that upstream's offers once they come, with the entry as it was (``AgreementChecks.minted``).

uav1 hands one eastbound car to uav2 on the corridor; uav2 hears nothing of uav1 from 8 s
to ``heal_s`` (uav1 gone, its messages held back), and the car enters uav2 meanwhile.
"""

from __future__ import annotations

import numpy as np

from handover.engine import HandoverEngine
from handover.messages import Claim, PeerState
from handover.params import HandoverParams
from handover.records import Assignment
from sim_fleet.traffic.scripted import cruise, ideal_trackers

from corridor import EAST_LANES, FRAME_S, swarm

CAR = cruise(1, 0.0, -20.0, 520.0, EAST_LANES[0], 15.0)  # in uav1's overlap with uav2 from 11 s
CUT_S = 8.0


def through_an_outage(heal_s: float) -> list[Assignment]:
    """uav2's assignments of the car."""
    topology, params = swarm(), HandoverParams()
    trackers = ideal_trackers(topology)
    up, down = HandoverEngine("uav1", topology, params), HandoverEngine("uav2", topology, params)
    to_down: list = [PeerState("uav3", False)]  # only uav1 hands over here
    to_up: list = []
    held: list = []
    for t in np.round(np.arange(0.0, 40.0, FRAME_S), 6):
        if t == CUT_S:
            to_down.append(PeerState("uav1", False))
        if t == heal_s:
            to_down += [PeerState("uav1", True), *held]
        claims = down.step(trackers["uav2"].observe([CAR], t), to_down, t)
        sent = up.step(trackers["uav1"].observe([CAR], t), to_up, t)
        to_up = [m for m in claims if isinstance(m, Claim)] if not CUT_S <= t < heal_s else []
        to_down = [] if CUT_S <= t < heal_s else sent
        held += sent if CUT_S <= t < heal_s else []
    return down.take_assignments()


def test_an_id_minted_while_the_upstream_was_gone_takes_its_offer_once_it_is_heard():
    assignments = through_an_outage(heal_s=18.0)
    minted, *later = assignments
    assert minted.upstream is None and minted.gid.startswith("uav2-")  # decided in the cut
    # After the heal, the late offer of the entry's time names the car: renamed.
    assert [(a.gid, a.upstream) for a in later] == [("uav1-1", "uav1")]
    assert later[0].t_decided >= 18.0


def test_a_car_never_heard_of_again_keeps_its_minted_id():
    # The outage outlasts the car's view: the late check finds its track gone.
    (minted,) = through_an_outage(heal_s=39.0)
    assert minted.upstream is None
