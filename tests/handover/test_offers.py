from __future__ import annotations

import math

import numpy as np
from dataclasses import replace
from pathlib import Path

from agent.config import load_swarm_file
from handover.messages import Offer, Watermark
from handover.offers import OfferSample, UpstreamView
from handover.outgoing import OutgoingBuffers
from handover.params import HandoverParams


def offer(seq: int, gid: str = "uav1-1", t: float = 1.0) -> Offer:
    return Offer("uav1", "uav2", seq, gid, "eastbound", 1.0, t, 160.0, -0.125, 10.0, 0.0)


def view() -> UpstreamView:
    return UpstreamView("uav1", "uav2", max_offers=4, max_samples=3)


def test_watermark_counts_only_once_every_numbered_offer_arrived():
    v = view()
    v.ingest_watermark(Watermark("uav1", 5.0, {"uav2": 2}))
    assert not v.complete_until(5.0)  # offers 1 and 2 are still in flight
    v.ingest_offer(offer(2, "uav1-2"))
    assert not v.complete_until(5.0)
    v.ingest_offer(offer(1, "uav1-1"))
    assert v.complete_until(5.0)
    assert not v.complete_until(5.1)


def test_a_gone_upstream_is_complete_and_a_lost_offer_is_counted():
    v = view()
    v.ingest_watermark(Watermark("uav1", 5.0, {"uav2": 3}))
    v.ingest_offer(offer(3))
    v.give_up_missing()
    assert v.offers_lost == 2 and v.complete_until(5.0)
    w = view()
    w.alive = False
    assert w.complete_until(math.inf)


def test_duplicates_refreshes_and_claimed_ids():
    v = view()
    v.ingest_offer(offer(1, t=1.0))
    v.ingest_offer(offer(1, t=1.0))  # duplicate delivery
    v.ingest_offer(offer(2, t=2.0))  # refresh
    assert [s.t for s in v.offers["uav1-1"].samples] == [1.0, 2.0]
    v.take("uav1-1", now=3.0)
    v.ingest_offer(offer(3, t=3.0))  # late refresh of a taken vehicle
    assert "uav1-1" not in v.offers


def test_state_is_bounded():
    v = view()
    for seq in range(1, 10):
        v.ingest_offer(offer(seq, gid=f"uav1-{seq}"))
    assert len(v.offers) == 4 and "uav1-9" in v.offers
    for seq in range(10, 20):
        v.ingest_offer(offer(seq, gid="uav1-9", t=float(seq)))
    assert len(v.offers["uav1-9"].samples) == 3
    v.prune(now=100.0, keep_s=10.0)
    assert not v.offers


def test_a_resync_floor_ends_the_wait_whatever_order_its_offers_come_in():
    answer = [offer(497, "uav1-4", t=1.0), offer(499, "uav1-5", t=1.5)]
    for floor_first in (False, True):
        v = view()
        v.ingest_watermark(Watermark("uav1", 5.0, {"uav2": 500}))
        if floor_first:
            v.ingest_floor(500)
        for item in answer:
            v.ingest_offer(item)
        v.ingest_floor(500)
        v.ingest_offer(answer[0])  # the same offer again, published before the answer
        assert v.complete_until(5.0), floor_first
        assert {g: len(o.samples) for g, o in v.offers.items()} == {"uav1-4": 1, "uav1-5": 1}
        v.give_up_missing()
        assert v.offers_lost == 0


def test_numbers_above_the_floor_are_still_waited_for_and_counted():
    v = view()
    v.ingest_floor(500)
    v.ingest_floor(400)  # an older answer lowers nothing
    v.ingest_watermark(Watermark("uav1", 5.0, {"uav2": 503}))
    v.ingest_offer(offer(501))
    v.ingest_offer(offer(503, t=2.0))
    assert not v.complete_until(5.0)  # 502 is missing
    v.give_up_missing()
    assert v.offers_lost == 1 and v.complete_until(5.0)


def test_a_sample_sent_after_the_watermark_passed_it_counts_only_for_later_horizons():
    v = view()
    late = replace(offer(1, "uav1-7", t=2.0), published_after=6.0)  # its ID came after the hold
    v.ingest_offer(late)
    (inbound,) = v.offers.values()
    assert inbound.samples_until(6.0) == []  # a decision at 6 s could not have waited for it
    assert [s.t for s in inbound.samples_until(6.5)] == [2.0]


def test_a_vehicle_without_its_id_holds_the_watermark_back_for_max_hold_s_at_most():
    swarm = load_swarm_file(Path(__file__).resolve().parents[2] / "deploy" / "swarm-3.toml")
    params = HandoverParams(max_hold_s=2.5)
    out = OutgoingBuffers("uav1", swarm.downstream_edges("uav1"), params)
    (edge,) = swarm.downstream_edges("uav1")
    zone = edge.zones[0]

    def watermark(now: float) -> Watermark:
        (mark,) = [m for m in out.publish(now) if isinstance(m, Watermark)]
        return mark

    # First seen at 0.5 s, in the overlap from 1 s: held until 0.5 + 2.5 s, whatever happens.
    out.sample(3, None, zone, OfferSample(1.0, 160.0, -0.125, 10.0, 0.0), [True], 0.5)
    assert watermark(1.0).t < 1.0 and watermark(3.0).t < 1.0  # held while the ID is unknown
    assert watermark(3.1).t == 3.1  # then the watermark goes on without the vehicle
    out.set_gid(3, "uav0-9")
    (sent,) = [m for m in out.publish(3.2) if isinstance(m, Offer)]
    assert sent.gid == "uav0-9" and sent.t == 1.0 and sent.published_after == 3.1


def test_a_vehicle_without_its_id_holds_back_only_the_neighbour_it_is_offered_to():
    swarm = load_swarm_file(Path(__file__).resolve().parents[2] / "deploy" / "swarm-3.toml")
    edges = swarm.downstream_edges("uav2")
    out = OutgoingBuffers("uav2", edges, HandoverParams())
    east = next(e for e in edges if e.target == "uav3")
    out.sample(7, None, east.zones[0], OfferSample(1.0, 320.0, -0.125, 10.0, 0.0),
               [e is east for e in edges], 0.5)
    (mark,) = [m for m in out.publish(2.0) if isinstance(m, Watermark)]
    assert mark.t_for("uav3") < 1.0 and mark.t_for("uav1") == 2.0
    assert mark.t == mark.t_for("uav3")  # receivers that read only t stay safe
    view = UpstreamView("uav2", "uav1", max_offers=4, max_samples=3)
    view.ingest_watermark(mark)
    assert view.complete_until(2.0)


def test_a_claimed_vehicle_is_refreshed_until_claimed_samples_s_past_its_entry():
    swarm = load_swarm_file(Path(__file__).resolve().parents[2] / "deploy" / "swarm-3.toml")
    params = HandoverParams(claimed_samples_s=2.0)
    out = OutgoingBuffers("uav1", swarm.downstream_edges("uav1"), params)
    (edge,) = swarm.downstream_edges("uav1")

    def sent(t: float) -> list[float]:
        out.sample(3, "uav1-3", edge.zones[0], OfferSample(t, 150.0 + 10 * t, -0.125, 10.0, 0.0),
                   [True], 0.0)
        return [m.t for m in out.publish(t) if isinstance(m, Offer)]

    assert sent(0.0) == [0.0]
    # uav2 claims it for its entry at 0.5 s, early: refreshed until 0.5 + 2 s all the same,
    # so which samples its alignment gets does not depend on when the claim arrived.
    assert out.claim("uav2", "uav1-3", 0.5)
    assert [sent(t) for t in (1.0, 2.0, 3.0, 4.0)] == [[1.0], [2.0], [], []]
    assert not out.claim("uav2", "uav1-77", 0.5)  # never offered


def test_a_sample_sent_under_another_zone_joins_its_offer_in_that_zone_s_frame():
    """One ID offered by two local tracks of the upstream (the second continued the first
    after a turn), each in its own zone's frame: the downstream keeps one frame per offer."""
    from handover.road import RoadFrame
    from handover.road_network import Junction, RoadMap, RoadNetwork
    from handover.zones import Zone, ZoneSet

    east = RoadFrame(np.array([[0.0, 0.0], [200.0, 0.0]]), 14.0)
    north = RoadFrame(np.array([[100.0, -100.0], [100.0, 100.0]]), 14.0)
    zones = ZoneSet((Zone("east", 0, 1, "east"), Zone("north", 0, 1, "north")))
    network = RoadNetwork({"east": east, "north": north},
                          (Junction("turn", (("east", "north"),)),), frozenset(("east", "north")))
    roads = RoadMap(network, zones)
    v = UpstreamView("uav1", "uav2", max_offers=4, max_samples=8, roads=roads)
    # The vehicle at ground (90, 0) then (100, 5): on "east" (s 90, d 0), then on "north".
    (s1,), (d1,) = east.to_road(np.array([[90.0, 0.0]]))
    (s2,), (d2,) = north.to_road(np.array([[100.0, 5.0]]))
    v.ingest_offer(Offer("uav1", "uav2", 1, "uav1-1", "east", 1.0, 1.0, float(s1),
                         float(d1) / 14.0, 10.0, 0.0))
    v.ingest_offer(Offer("uav1", "uav2", 2, "uav1-1", "north", 1.0, 2.0, float(s2),
                         float(d2) / 14.0, 10.0, math.pi / 2))
    second = v.offers["uav1-1"].samples[1]
    assert v.offers["uav1-1"].zone == "east"
    ground = east.to_ground(np.array([second.s]), np.array([second.y_rel * 14.0]))
    assert np.allclose(ground, [[100.0, 5.0]], atol=1e-6)


def test_a_claim_of_an_id_its_offer_no_longer_carries_is_unknown_not_a_crash():
    # The crossroads, ten minutes: a track's offer was renamed, then dropped, and a late
    # claim of its old ID looked it up by that ID and stopped the run (KeyError).
    swarm = load_swarm_file(Path(__file__).resolve().parents[2] / "deploy" / "swarm-3.toml")
    params = HandoverParams()
    out = OutgoingBuffers("uav1", swarm.downstream_edges("uav1"), params)
    (edge,) = swarm.downstream_edges("uav1")
    out.sample(3, "uav1-3", edge.zones[0], OfferSample(0.0, 150.0, -0.125, 10.0, 0.0), [True],
               0.0)
    out.publish(0.0)
    out.set_gid(3, "uav0-9")  # renamed: it offers under the new ID
    out.prune(100.0, live_tracks=())  # expired, and its track gone
    assert not out.claim("uav2", "uav1-3", 0.5) and not out.claim("uav2", "uav0-9", 0.5)
