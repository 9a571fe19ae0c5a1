"""Per-sender admission and the receive inbox's accounting and key checks."""

from __future__ import annotations

import pytest

from handover.messages import Offer, PeerState, ResyncFloor
from protocol.codec import encode
from protocol.inbox import ReceiveInbox
from protocol.network import NetworkParams
from protocol.rate_limit import SenderLimits, TokenBucket

KEY = "skyrelay/t/uav1/offers/uav2"


def offer(seq: int) -> Offer:
    return Offer("uav1", "uav2", seq, "uav1-3", "eastbound", 1.0, 1.5, 170.0, -0.3, 12.0, 0.0)


def test_a_bucket_gives_its_burst_then_its_rate():
    bucket = TokenBucket(rate_per_s=10.0, burst=3)
    assert [bucket.take(0.0) for _ in range(4)] == [True, True, True, False]
    assert not bucket.take(0.05)  # half a token
    assert bucket.take(0.1) and not bucket.take(0.1)
    assert [bucket.take(100.0) for _ in range(4)] == [True, True, True, False]  # capped at burst
    assert not bucket.take(50.0)  # a clock step back refills nothing
    with pytest.raises(ValueError, match="rate_per_s > 0"):
        TokenBucket(0.0, 1)


def test_a_flooding_sender_spends_only_its_own_budget():
    limits = SenderLimits(rate_per_s=1.0, burst=2, known={"uav1", "uav3"})
    assert [limits.admit("uav3", 0.0) for _ in range(3)] == [True, True, False]
    assert limits.admit("uav1", 0.0)  # a neighbour's own bucket
    # Made-up names share one bucket: they cannot grow the table or each get a budget.
    assert [limits.admit(f"x{i}", 0.0) for i in range(3)] == [True, True, False]
    learning = SenderLimits(rate_per_s=1.0, burst=1, known=None, max_senders=2)
    assert learning.admit("a", 0.0) and learning.admit("b", 0.0)
    assert learning.admit("c", 0.0) and not learning.admit("d", 0.0)  # c, d share the rest


def test_every_payload_ends_in_exactly_one_counter():
    clock = [0.0]
    params = NetworkParams(inbox_capacity=3, sender_rate_msgs_per_s=1.0, sender_burst_msgs=5,
                           max_payload_bytes=1024)
    inbox = ReceiveInbox("t", params, frozenset({"uav1"}), lambda: clock[0])
    for seq in range(1, 5):
        inbox.accept(KEY, encode(offer(seq)))  # 3 queued, the 4th finds the inbox full
    inbox.accept(KEY, b"\x00" * 2000)  # over max_payload_bytes: refused before any copy
    inbox.accept(KEY, b"later")  # the 6th within the same instant: over the burst of 5
    inbox.push_event(PeerState("uav1", False))
    items = inbox.decoded("uav2")
    assert items == [offer(1), offer(2), offer(3), PeerState("uav1", False)]
    stats = inbox.stats()
    assert (stats.delivered, stats.dropped, stats.decode_errors, stats.rate_limited) == (3, 1, 1, 1)
    assert "2000 bytes, over max_payload_bytes=1024" in str(inbox.take_errors()[0])
    clock[0] = 1.0  # one token back
    inbox.accept(KEY, b"\xc1")
    assert inbox.decoded("uav2") == [] and inbox.stats().decode_errors == 2


def test_a_resync_answer_is_checked_against_the_buffer_key_it_came_on():
    inbox = ReceiveInbox("t", NetworkParams(), frozenset({"uav1"}), lambda: 0.0)
    buffer = "skyrelay/t/uav1/buffer/uav2"
    floor = ResyncFloor("uav1", "uav2", 2.0, 9)
    inbox.accept(buffer, encode(offer(8)))  # an answer's offer
    inbox.accept(buffer, encode(floor))  # and its floor
    inbox.accept(KEY, encode(floor))  # a floor is never published
    inbox.accept("skyrelay/t/uav1/buffer/uav3", encode(floor))  # an answer to another agent
    inbox.accept(buffer, encode(ResyncFloor("uav1", "uav3", 2.0, 9)))  # ... or for one
    assert inbox.decoded("uav2") == [offer(8), floor]
    errors = [str(e) for e in inbox.take_errors()]
    assert len(errors) == 3 and inbox.stats().decode_errors == 3
    assert "the key must be t/uav1/buffer" in errors[0]
    assert all("ResyncFloor" in e for e in errors)


def test_the_limits_are_named_checked_parameters_of_the_network_table():
    params = NetworkParams.from_mapping({"max_payload_bytes": 4096, "sender_burst_msgs": 50,
                                         "sender_rate_msgs_per_s": 20.5, "block_timeout_ms": 100})
    assert params.sender_rate_msgs_per_s == 20.5 and params.block_timeout_ms == 100
    for bad, match in (
        ({"max_payload_bytes": 70_000}, "max_payload_bytes must be <= the codec's"),
        ({"max_payload_bytes": 0}, "max_payload_bytes must be a positive integer, got 0"),
        ({"sender_rate_msgs_per_s": float("nan")}, "sender_rate_msgs_per_s must be > 0"),
        ({"sender_burst_msgs": 2.5}, "sender_burst_msgs must be a positive integer, got 2.5"),
        ({"block_timeout_ms": 10_000}, "block_timeout_ms .10000. must be < lease_ms"),
        ({"sender_rate": 1}, "unknown network parameter.*sender_rate"),
    ):
        with pytest.raises(ValueError, match=match):
            NetworkParams.from_mapping(bad)


def test_a_bad_limit_in_the_swarm_file_stops_before_anything_starts():
    import tomllib
    from pathlib import Path

    from agent.config import ConfigError, swarm_from_mapping

    mapping = tomllib.loads((Path(__file__).resolve().parents[2] / "deploy" / "swarm-3.toml")
                            .read_text())
    mapping["network"] = {"sender_burst_bytes": 1000}
    with pytest.raises(ConfigError, match=r"swarm-3.toml: \[network\] network sender_burst_bytes "
                                          r"\(1000\) must be >= max_payload_bytes"):
        swarm_from_mapping(mapping, "swarm-3.toml")
    mapping["network"] = {}
    mapping["handover"] = {"max_samples_per_offer": 2.5}
    with pytest.raises(ConfigError, match="max_samples_per_offer must be an integer >= 1"):
        swarm_from_mapping(mapping, "swarm-3.toml")


BUFFER = "skyrelay/t/uav1/buffer/uav2"


def test_a_resync_answer_passes_the_senders_budget():
    # A jam's answer is larger than the sender's burst: the asker asked for every reply.
    params = NetworkParams(sender_rate_msgs_per_s=1.0, sender_burst_msgs=5)
    inbox = ReceiveInbox("t", params, frozenset({"uav1"}), lambda: 0.0)
    floor = ResyncFloor("uav1", "uav2", 2.0, 12)
    offers = [encode(offer(seq)) for seq in range(1, 13)]
    assert inbox.accept_answer(BUFFER, offers, encode(floor)) == 12
    assert inbox.decoded("uav2") == [*(offer(seq) for seq in range(1, 13)), floor]
    assert inbox.stats().rate_limited == 0


def test_a_resync_answer_cut_short_keeps_its_floor_back():
    # Room for 3: the 4th offer is dropped, so the floor must not say it is not coming.
    params = NetworkParams(inbox_capacity=3)
    inbox = ReceiveInbox("t", params, frozenset({"uav1"}), lambda: 0.0)
    offers = [encode(offer(seq)) for seq in range(1, 5)]
    assert inbox.accept_answer(BUFFER, offers, encode(ResyncFloor("uav1", "uav2", 2.0, 4))) == 3
    assert inbox.decoded("uav2") == [offer(1), offer(2), offer(3)]
    assert inbox.stats().dropped == 1
