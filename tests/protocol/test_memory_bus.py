"""The in-memory network: timing, routing, loss, duplication, reordering and liveliness."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from handover.messages import Claim, Offer, PeerState, TrackState, TrackUpdate, Watermark
from protocol import Bus, BusClosedError, EncodeError, InMemoryNetwork, encode
from protocol.memory_bus import LinkConditions


def offer(seq: int, sender: str = "uav1", receiver: str = "uav2") -> Offer:
    return Offer(sender, receiver, seq, f"{sender}-{seq}", "north", 0.0, 1.0, 10.0, 0.1, 12.0, 0.0)


def wire_items(items: list) -> list:
    return [item for item in items if not isinstance(item, PeerState)]


def chain(net: InMemoryNetwork):
    """uav1 -> uav2 -> uav3, each listing its chain neighbours; a monitor listing everyone."""
    return (net.endpoint("uav1", {"uav2"}), net.endpoint("uav2", {"uav1", "uav3"}),
            net.endpoint("uav3", {"uav2"}), net.endpoint("monitor", {"uav1", "uav2", "uav3"}))


def test_endpoints_are_buses() -> None:
    assert isinstance(InMemoryNetwork().endpoint("uav1"), Bus)


def test_delivery_waits_for_the_delay_and_keeps_send_order_on_ties() -> None:
    net = InMemoryNetwork(delay_s=0.2)
    a, b = net.endpoint("uav1", {"uav2"}), net.endpoint("uav2", {"uav1"})
    assert b.receive(0.2) == [PeerState("uav1", True)]
    net.advance(0.1)
    a.publish(offer(0))
    a.publish(offer(1))
    net.advance(0.2)
    a.publish(offer(2))
    assert b.receive(0.29) == []
    assert b.receive(0.3) == [offer(0), offer(1)]  # 0.1 + 0.2 is not 0.3 in floats: tolerated
    assert b.receive(0.39) == []
    assert b.receive(0.4) == [offer(2)]
    assert b.receive(10.0) == []
    assert net.stats.sent == 3 and net.stats.delivered == 3


def test_deliveries_go_through_the_codec() -> None:
    net = InMemoryNetwork()
    a, b = net.endpoint("uav1"), net.endpoint("uav2")
    sent = TrackUpdate("uav1", 1.0, (TrackState(np.int64(1), None, 1.0, 2.0, 3.0, 0.0, True),))
    b2 = net.endpoint("uav3", {"uav1"})
    a.publish(sent)
    (got,) = b2.receive(0.0)[1:]
    assert got == sent and got is not sent
    assert type(got.tracks[0].local_id) is int  # it was encoded and decoded, not passed along
    bad = Offer("uav1", "uav2", 0, "g", "z", 0.0, 1.0, 0.0, math.nan, 1.0, 0.0)
    with pytest.raises(EncodeError, match="yrel"):
        a.publish(bad)
    assert net.stats.sent == 1
    assert b.receive(1.0) == []


def test_passing_objects_skips_the_codec() -> None:
    net = InMemoryNetwork(through_codec=False)
    a, b = net.endpoint("uav1"), net.endpoint("uav2")
    msg = offer(0)
    a.publish(msg)
    assert b.receive(0.0)[0] is msg


def test_routing_follows_the_message() -> None:
    net = InMemoryNetwork()
    u1, u2, u3, monitor = chain(net)
    for bus in (u1, u2, u3, monitor):
        bus.receive(0.0)  # the liveliness greetings
    u1.publish(offer(0))
    u2.publish(Claim("uav2", "uav1", "uav1-0", 0.0, 4))
    u2.publish(Watermark("uav2", 0.0, {"uav3": 0}))
    u3.publish(TrackUpdate("uav3", 0.0))
    # uav1 lists uav2 as a neighbour, so it hears uav2's watermark too
    assert u1.receive(0.0) == [Claim("uav2", "uav1", "uav1-0", 0.0, 4),
                               Watermark("uav2", 0.0, {"uav3": 0})]
    assert u2.receive(0.0) == [offer(0), TrackUpdate("uav3", 0.0)]  # nothing of its own
    assert u3.receive(0.0) == [Watermark("uav2", 0.0, {"uav3": 0})]
    assert monitor.receive(0.0) == [Watermark("uav2", 0.0, {"uav3": 0}), TrackUpdate("uav3", 0.0)]
    u1.publish(offer(1, receiver="uav9"))
    assert net.stats.undeliverable == 1
    assert u1.stats.undeliverable == 1 and u1.stats.sent == 2


def test_publish_checks_the_sender_and_the_type() -> None:
    net = InMemoryNetwork()
    a = net.endpoint("uav1")
    net.endpoint("uav2")
    with pytest.raises(ValueError, match="cannot publish a message from 'uav2'"):
        a.publish(offer(0, sender="uav2", receiver="uav1"))
    with pytest.raises(EncodeError, match="not a wire message"):
        a.publish(PeerState("uav1", True))  # type: ignore[arg-type]
    assert net.stats.sent == 0


def run_watermarks(seed: int, n: int, **conditions) -> tuple[list, object]:
    net = InMemoryNetwork(rng=np.random.default_rng(seed), **conditions)
    a, b = net.endpoint("uav1"), net.endpoint("uav2", {"uav1"})
    received = []
    for i in range(n):
        net.advance(i * 0.1)
        a.publish(Watermark("uav1", i * 0.1, {"uav2": i}))
        received += wire_items(b.receive(net.now))
    received += wire_items(b.receive(net.now + 100.0))
    return [m.last_seq["uav2"] for m in received], net.stats


def test_loss_is_counted_and_seeded() -> None:
    seqs, stats = run_watermarks(3, 1000, drop_prob=0.3)
    assert 240 <= stats.dropped <= 360  # binomial(1000, 0.3): mean 300, sd 14.5
    assert stats.delivered == len(seqs) == 1000 - stats.dropped
    assert seqs == sorted(set(seqs))  # no jitter: what arrives, arrives in order
    assert run_watermarks(3, 1000, drop_prob=0.3) == (seqs, stats)
    assert run_watermarks(4, 1000, drop_prob=0.3)[0] != seqs


def test_duplicates_are_counted() -> None:
    seqs, stats = run_watermarks(5, 1000, duplicate_prob=0.2)
    assert 150 <= stats.duplicated <= 250  # binomial(1000, 0.2): mean 200, sd 12.6
    assert stats.delivered == len(seqs) == 1000 + stats.duplicated
    assert len(set(seqs)) == 1000 and stats.dropped == 0


def test_jitter_reorders_only_when_allowed() -> None:
    jittery = {"delay_s": 0.05, "jitter_s": 0.5}
    seqs, _ = run_watermarks(6, 200, reorder=True, **jittery)
    overtaken = sum(later < earlier for earlier, later in itertools.pairwise(seqs))
    assert sorted(seqs) == list(range(200)) and overtaken > 20
    fifo, _ = run_watermarks(6, 200, reorder=False, **jittery)
    assert fifo == list(range(200))


def test_delays_stay_within_max_delay() -> None:
    net = InMemoryNetwork(delay_s=0.1, jitter_s=0.3, rng=np.random.default_rng(1))
    a, b = net.endpoint("uav1"), net.endpoint("uav2")
    a.publish(offer(0))
    assert net.max_delay_s == pytest.approx(0.4)
    assert wire_items(b.receive(0.0999)) == []
    assert b.receive(net.max_delay_s) == [offer(0)]


def test_undecodable_bytes_are_counted_and_kept_for_the_log() -> None:
    net = InMemoryNetwork(delay_s=0.1)
    b = net.endpoint("uav2")
    net.inject("uav2", b"\xc1garbage")
    net.inject("uav2", encode(offer(0)))
    assert b.receive(0.05) == []
    assert b.receive(0.1) == [offer(0)]
    assert b.stats.decode_errors == 1 and b.stats.delivered == 1
    (error,) = b.take_errors()
    assert "malformed msgpack" in str(error)
    assert b.take_errors() == []


def test_liveliness_reaches_neighbours_and_cuts_the_agent_off() -> None:
    net = InMemoryNetwork(delay_s=0.1)
    u1, u2, u3, monitor = chain(net)
    assert u2.receive(0.1) == [PeerState("uav1", True), PeerState("uav3", True)]
    assert u1.receive(0.1) == [PeerState("uav2", True)]
    monitor.receive(0.1)
    u3.receive(0.1)
    net.advance(1.0)
    u1.publish(offer(0))
    net.set_alive("uav2", False)  # the offer in flight to uav2 is lost with it
    net.set_alive("uav2", False)  # idempotent
    assert u1.receive(1.1) == [PeerState("uav2", False)]
    assert u3.receive(1.1) == [PeerState("uav2", False)]
    assert monitor.receive(1.1) == [PeerState("uav2", False)]
    u1.publish(offer(1))
    u2.publish(Watermark("uav2", 1.0))
    assert u2.receive(5.0) == [] and monitor.receive(5.0) == []
    assert net.stats.undeliverable == 3
    net.advance(2.0)
    net.set_alive("uav2", True)
    assert u1.receive(2.1) == [PeerState("uav2", True)]
    assert u2.receive(2.1) == [PeerState("uav1", True), PeerState("uav3", True)]


def test_liveliness_keeps_link_order_without_reorder() -> None:
    net = InMemoryNetwork(delay_s=0.1, jitter_s=0.5, reorder=False, rng=np.random.default_rng(2))
    a, b = net.endpoint("uav1"), net.endpoint("uav2", {"uav1"})
    b.receive(0.1)
    for i in range(10):
        a.publish(Watermark("uav1", 0.0, {"uav2": i}))
    net.set_alive("uav1", False)
    items = b.receive(10.0)
    assert items[-1] == PeerState("uav1", False) and len(items) == 11


def test_close_leaves_the_network_and_frees_the_name() -> None:
    net = InMemoryNetwork()
    a, b = net.endpoint("uav1", {"uav2"}), net.endpoint("uav2", {"uav1"})
    a.receive(0.0)
    b.close()
    b.close()
    assert a.receive(0.0) == [PeerState("uav2", False)]
    with pytest.raises(BusClosedError):
        b.publish(offer(0, "uav2", "uav1"))
    with pytest.raises(BusClosedError):
        b.receive(0.0)
    with pytest.raises(ValueError, match="already has an open endpoint"):
        net.endpoint("uav1")
    restarted = net.endpoint("uav2", {"uav1"})
    assert a.receive(0.0) == [PeerState("uav2", True)]
    assert restarted.receive(0.0) == [PeerState("uav1", True)]


def test_an_endpoint_may_start_down_and_announce_later() -> None:
    net = InMemoryNetwork()
    a = net.endpoint("uav1", {"uav2"})
    b = net.endpoint("uav2", {"uav1"}, alive=False)
    assert a.receive(0.0) == [] and not b.alive
    net.set_alive("uav2", True)
    assert a.receive(0.0) == [PeerState("uav2", True)]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"delay_s": -1.0}, "delay_s"), ({"jitter_s": math.inf}, "jitter_s"),
        ({"drop_prob": 1.5}, "drop_prob"), ({"duplicate_prob": -0.1}, "duplicate_prob"),
        ({"drop_prob": 0.1}, "needs an rng"), ({"start_s": math.nan}, "start_s"),
    ],
)
def test_bad_conditions_are_refused(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        InMemoryNetwork(**kwargs)


def test_bad_names_and_clock_are_refused() -> None:
    net = InMemoryNetwork(start_s=5.0)
    with pytest.raises(ValueError, match="agent name"):
        net.endpoint("uav/1")
    with pytest.raises(ValueError, match="its own neighbour"):
        net.endpoint("uav1", {"uav1"})
    with pytest.raises(ValueError, match="move forward"):
        net.advance(4.0)
    with pytest.raises(ValueError, match="no open endpoint"):
        net.set_alive("uav7", False)
    with pytest.raises(TypeError, match="reorder"):
        LinkConditions(reorder=1)  # type: ignore[arg-type]
