from __future__ import annotations

import math

import pytest

from handover.matching import Candidate, Entry, assign, pair_cost
from handover.offers import InboundOffer, OfferSample
from handover.params import HandoverParams


def entry(local_id=1, t=10.0, s=160.0, y_rel=-0.125, zone="eastbound", heading=0.0):
    return Entry(local_id, t, s, y_rel, zone, heading, 10.0, 1, ("uav1",))


def candidate(gid="uav1-1", t=9.8, s=158.0, y_rel=-0.125, speed=10.0, heading=0.0,
              zone="eastbound", refreshes=()):
    samples = [OfferSample(t, s, y_rel, speed, heading), *refreshes]
    return Candidate("uav1", InboundOffer(gid, zone, t, samples))


SKY, PAPER, FIFO = (HandoverParams(mode=m) for m in ("skyrelay", "paper", "fifo"))


@pytest.mark.parametrize("params", [SKY, PAPER])
def test_gates_reject_wrong_zone_direction_lateral_and_time(params):
    horizon = 13.0
    assert math.isfinite(pair_cost(entry(), candidate(), params, horizon))
    assert math.isinf(pair_cost(entry(zone="westbound"), candidate(), params, horizon))
    assert math.isinf(pair_cost(entry(heading=math.pi), candidate(), params, horizon))
    assert math.isinf(pair_cost(entry(y_rel=0.2), candidate(), params, horizon))
    assert math.isinf(pair_cost(entry(t=20.0), candidate(t=9.8), params, 23.0))


def test_samples_after_the_horizon_are_not_used():
    assert math.isinf(pair_cost(entry(), candidate(t=9.8), SKY, horizon=9.0))


def test_lateral_cost_is_the_paper_cost():
    assert pair_cost(entry(y_rel=-0.1), candidate(y_rel=-0.15), PAPER, 13.0) == pytest.approx(0.05)


def test_longitudinal_term_prefers_the_vehicle_that_should_be_there():
    near = pair_cost(entry(s=160.0), candidate(s=158.0), SKY, 13.0)
    behind = pair_cost(entry(s=160.0), candidate(s=150.0), SKY, 13.0)
    assert near < behind


def test_the_next_car_of_a_queue_is_no_candidate_for_an_entry_whose_car_was_taken():
    # Stop-and-go at 2 m/s: the entry's own offer is gone (an earlier wrong decision took it);
    # the car behind it, 7 m back in the same lane, must not be taken in its place, or every
    # later car of the queue would shift onto its follower's ID.
    follower = candidate("uav1-2", t=9.8, s=152.6, speed=2.0)
    (match,) = assign([entry(s=160.0)], [follower], SKY, 13.0)
    assert match.candidate is None
    (match,) = assign([entry(s=153.0)], [follower], SKY, 13.0)
    assert match.candidate is follower


def test_refreshed_offer_outlives_the_static_ttl_only_in_skyrelay_mode():
    refreshes = tuple(OfferSample(t, 170.0, -0.125, 0.0, 0.0) for t in range(11, 41))
    stopped = candidate(t=10.0, s=170.0, speed=0.0, refreshes=refreshes)
    late = entry(t=40.0, s=170.0)
    assert math.isfinite(pair_cost(late, stopped, SKY, 43.0))
    assert math.isinf(pair_cost(late, stopped, PAPER, 43.0))


def test_joint_assignment_beats_greedy_on_a_crossed_pair():
    # Entry 1 alone prefers A, but A fits entry 2 far better: jointly, 1 takes B and 2 takes A.
    a = candidate("A", y_rel=-0.10)
    b = candidate("B", y_rel=-0.20)
    e1, e2 = entry(1, y_rel=-0.12), entry(2, t=10.0, y_rel=-0.05)
    joint = {m.entry.local_id: m.candidate.offer.gid for m in assign([e1, e2], [a, b], SKY, 13.0)}
    greedy = assign([e1, e2], [a, b], PAPER, 13.0)
    assert joint == {1: "B", 2: "A"}
    assert greedy[0].candidate.offer.gid == "A" and greedy[1].candidate is None


def test_fifo_takes_the_oldest_live_offer_of_the_zone():
    old, new = candidate("old", t=5.0, y_rel=0.0), candidate("new", t=9.0, y_rel=-0.125)
    (match,) = assign([entry()], [new, old], FIFO, 13.0)
    assert match.candidate.offer.gid == "old"
