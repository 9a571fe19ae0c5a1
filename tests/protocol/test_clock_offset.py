import math

from dataclasses import replace

import pytest

from handover.messages import Claim, Offer, PeerState, ResyncFloor, TrackUpdate, Watermark
from protocol.clock_offset import OffsetEstimator, to_local_time


def test_the_estimate_is_the_offset_of_the_probe_with_the_shortest_round_trip():
    est = OffsetEstimator(window=3)
    assert est.offset_s == 0.0 and est.error_bound_s == math.inf
    # Their clock is 0.25 s ahead; the slow probes lie about it (asymmetric queues).
    est.add(10.0, 10.25 + 0.040, 10.050)  # rtt 50 ms, 30 ms out and 20 back: +15 ms error
    est.add(11.0, 11.25 + 0.001, 11.002)  # rtt 2 ms, symmetric
    est.add(12.0, 12.25 + 0.090, 12.100)  # rtt 100 ms
    assert est.offset_s == pytest.approx(0.25, abs=1e-9)
    assert est.error_bound_s == pytest.approx(0.001)
    est.add(13.0, 13.25 + 0.02, 13.03)
    est.add(14.0, 14.25 + 0.02, 14.03)
    est.add(15.0, 15.25 + 0.03, 15.04)  # the 2 ms probe has left the window
    assert est.offset_s == pytest.approx(0.25 + 0.005)


@pytest.mark.parametrize("probe", [(1.0, 2.0, 0.5), (math.nan, 1.0, 2.0), (1.0, math.inf, 2.0)])
def test_a_probe_that_comes_back_before_it_left_or_is_not_finite_is_counted_and_dropped(probe):
    est = OffsetEstimator()
    est.add(*probe)
    assert est.samples == 0 and est.rejected == 1 and est.offset_s == 0.0


def test_a_bad_window_is_refused_by_name():
    with pytest.raises(ValueError, match="window"):
        OffsetEstimator(window=0)


def test_every_time_of_a_neighbours_message_moves_onto_our_clock():
    offer = Offer("uav1", "uav2", 3, "uav1-7", "eastbound", 10.0, 12.0, 150.0, -0.2, 12.0, 0.0)
    moved = to_local_time(offer, 0.3)
    assert (moved.t_first, moved.t) == (pytest.approx(9.7), pytest.approx(11.7))
    assert moved.seq == 3 and moved.s == 150.0 and moved.published_after is None
    # The watermark a sample came after, and each receiver's own watermark, are times too.
    assert to_local_time(replace(offer, published_after=11.0), 0.3).published_after == \
        pytest.approx(10.7)
    watermark = to_local_time(Watermark("uav1", 5.0, {"uav2": 3}, {"uav2": 5.5}), -0.2)
    assert watermark.t == pytest.approx(5.2) and watermark.target_t == {"uav2": pytest.approx(5.7)}
    assert to_local_time(Watermark("uav1", 5.0, {"uav2": 3}), -0.2).target_t is None
    assert to_local_time(Claim("uav2", "uav1", "g", 4.0, 1), 1.0).t == 3.0
    assert to_local_time(TrackUpdate("uav1", 2.0), 0.5).t == 1.5
    assert to_local_time(ResyncFloor("uav1", "uav2", 2.0, 9), 0.5) == ResyncFloor(
        "uav1", "uav2", 1.5, 9)
    assert to_local_time(offer, 0.0) is offer
    with pytest.raises(ValueError, match="not a wire message"):
        to_local_time(PeerState("uav1", True), 0.1)
