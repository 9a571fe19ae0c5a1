"""The Zenoh bus on loopback: routing, bad payloads, resync, liveliness of a killed peer."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from net_ports import ports
from handover.messages import (
    Claim,
    Offer,
    PeerState,
    ResyncFloor,
    TrackState,
    TrackUpdate,
    Watermark,
)
from protocol.codec import MAX_PAYLOAD_BYTES, encode
from protocol.errors import BusClosedError, EncodeError
from protocol.zenoh_bus import (
    NetworkParams,
    SwarmListener,
    ZenohBus,
    ZenohBusConfig,
    zenoh_config,
)

SWARM = "t"
WAIT_S = 5.0


def chain(endpoints: list[str]) -> list[ZenohBusConfig]:
    """uav1 <-> uav2 <-> uav3, both directions, each listening on its own endpoint."""
    names = [f"uav{i + 1}" for i in range(len(endpoints))]
    configs = []
    for i, name in enumerate(names):
        peers = [j for j in (i - 1, i + 1) if 0 <= j < len(names)]
        configs.append(ZenohBusConfig(
            SWARM, name, frozenset(names[j] for j in peers), frozenset(names[j] for j in peers),
            (endpoints[i],), tuple(endpoints[j] for j in peers)))
    return configs


def offer(seq: int = 1, gid: str = "uav1-3", sender: str = "uav1", receiver: str = "uav2"):
    return Offer(sender, receiver, seq, gid, "eastbound", 1.0, 1.5, 170.0, -0.3, 12.0, 0.0)


def drain(bus, want: int, timeout_s: float = WAIT_S) -> list:
    """Items received until ``want`` wire messages came (or the timeout)."""
    items: list = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        items += bus.receive(0.0)
        if sum(not isinstance(i, PeerState) for i in items) >= want:
            break
        time.sleep(0.01)
    return items


def wire(items: list) -> list:
    return [i for i in items if not isinstance(i, PeerState)]


@pytest.fixture
def buses():
    opened = [ZenohBus(c) for c in chain(ports(3))]
    try:
        for bus in opened:
            assert bus.wait_for_peers(bus.config.neighbours, WAIT_S), bus.agent
        yield opened
    finally:
        for bus in opened:
            bus.close()


def test_messages_reach_only_their_receivers_and_liveliness_comes_with_them(buses):
    uav1, uav2, uav3 = buses
    uav1.publish(offer())
    uav1.publish(Watermark("uav1", 1.5, {"uav2": 1}))
    uav2.publish(Claim("uav2", "uav1", "uav1-3", 2.0, 7))
    uav3.publish(TrackUpdate("uav3", 2.0, (TrackState(4, None, 1.0, 2.0, 3.0, 0.5, True),)))
    got2, got1 = drain(uav2, 3), drain(uav1, 1)
    # No order across keys (the engine's sequence numbers cover that), all of them once.
    from_uav1 = sorted((m for m in wire(got2) if m.sender == "uav1"), key=repr)
    assert from_uav1 == [offer(), Watermark("uav1", 1.5, {"uav2": 1})]
    assert [m for m in wire(got2) if m.sender == "uav3"] == [
        TrackUpdate("uav3", 2.0, (TrackState(4, None, 1.0, 2.0, 3.0, 0.5, True),))]
    assert {i.agent for i in got2 if isinstance(i, PeerState) and i.alive} == {"uav1", "uav3"}
    assert wire(got1) == [Claim("uav2", "uav1", "uav1-3", 2.0, 7)]
    time.sleep(0.2)
    assert wire(uav3.receive(0.0)) == []  # uav1 is no neighbour of uav3; the offer was uav2's
    assert uav2.stats.delivered == 3 and uav1.stats.sent == 2
    uav3.close()
    # A closed session's token goes at once; a loaded machine may take a while to tell.
    deadline, gone = time.monotonic() + WAIT_S, []
    while PeerState("uav3", False) not in gone and time.monotonic() < deadline:
        gone += uav2.receive(0.0)
        time.sleep(0.02)
    assert PeerState("uav3", False) in gone


def test_malformed_and_misaddressed_payloads_are_counted_and_dropped(buses):
    uav1, uav2, _ = buses
    raw = zenoh.open(zenoh_config([], [uav2.config.listen[0]], NetworkParams()))
    try:
        key = f"skyrelay/{SWARM}/uav1/offers/uav2"
        payloads = [
            (key, b"\xc1 not msgpack"),
            (key, msgpack.packb({"v": 1, "k": "offer", "from": "uav1"})),  # fields missing
            (key, encode(offer(sender="uav3"))),  # a sender that is not the key's
            (f"skyrelay/{SWARM}/uav1/claims/uav2", encode(offer())),  # an offer on claims
            (key, b"\x00" * (MAX_PAYLOAD_BYTES + 1)),
        ]
        publishers = [(raw.declare_publisher(k, congestion_control=zenoh.CongestionControl.BLOCK),
                       data) for k, data in payloads]
        deadline = time.monotonic() + WAIT_S
        while not all(p.matching_status.matching for p, _ in publishers):
            assert time.monotonic() < deadline, "uav2's subscribers never reached the raw peer"
            time.sleep(0.01)
        for publisher, data in publishers:
            publisher.put(data)
        uav1.publish(offer(seq=2))
        got = drain(uav2, 1)
        while uav2.stats.decode_errors < 5 and time.monotonic() < deadline:
            got += uav2.receive(0.0)
            time.sleep(0.01)
    finally:
        raw.close()
    assert wire(got) == [offer(seq=2)]
    assert uav2.stats.decode_errors == 5
    errors = uav2.take_errors()
    assert len(errors) == 5 and uav2.take_errors() == []
    assert any("malformed msgpack" in str(e) for e in errors)
    assert any("uav3" in str(e) and "key" in str(e) for e in errors)
    assert any("over max_payload_bytes=65536" in str(e) for e in errors)


def test_payloads_far_over_the_limit_are_counted_as_oversized_not_lost_in_zenoh(buses):
    _, uav2, _ = buses
    raw = zenoh.open(zenoh_config([], [uav2.config.listen[0]], NetworkParams()))
    try:
        publisher = raw.declare_publisher(f"skyrelay/{SWARM}/uav1/offers/uav2",
                                          congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.monotonic() + WAIT_S
        while not publisher.matching_status.matching:
            assert time.monotonic() < deadline, "uav2's subscriber never reached the raw peer"
            time.sleep(0.01)
        # Over the codec's limit by a little, by far (more than a sender's byte budget),
        # and by a factor of 30: before, Zenoh dropped all three unseen.
        for size in (MAX_PAYLOAD_BYTES + 5000, 300_000, 2_000_000):
            publisher.put(b"\x00" * size)
        while uav2.error_kinds().get("oversized", 0) < 3 and time.monotonic() < deadline:
            uav2.receive(0.0)
            time.sleep(0.02)
    finally:
        raw.close()
    assert uav2.error_kinds() == {"oversized": 3}
    assert uav2.stats.decode_errors == 3 and uav2.stats.delivered == 0


def test_resync_returns_the_upstream_buffer_and_its_floor_through_the_inbox(buses):
    uav1, uav2, _ = buses
    pending = [offer(seq=4, gid="uav1-8"), offer(seq=5, gid="uav1-8"), offer(seq=6, gid="uav1-9")]
    floor = ResyncFloor("uav1", "uav2", 1.5, 9)  # 7..9 were claimed: not in the answer
    uav1.set_buffer_provider(lambda peer: [*pending, floor] if peer == "uav2" else [])
    assert uav2.resync("uav1") == 3  # offers; the floor is no offer
    assert wire(drain(uav2, 4)) == [*pending, floor]  # in the order of the answer
    assert uav1.resync("uav2") == 0  # uav1 is downstream of uav2 too: its buffer there is empty
    assert uav2.stats.decode_errors == 0


def test_publish_refuses_foreign_senders_bad_fields_and_a_closed_bus(buses):
    uav1 = buses[0]
    with pytest.raises(ValueError, match="cannot publish a message from 'uav2'"):
        uav1.publish(offer(sender="uav2", receiver="uav1"))
    with pytest.raises(EncodeError):
        uav1.publish(Offer("uav1", "uav2", 1, "g", "z", 1.0, 1.0, 0.0, 0.0, float("nan"), 0.0))
    with pytest.raises(EncodeError, match="not a wire message"):
        uav1.publish(PeerState("uav1", True))
    uav1.close()
    uav1.close()  # idempotent
    with pytest.raises(BusClosedError):
        uav1.publish(offer())
    with pytest.raises(BusClosedError):
        uav1.receive(0.0)


def test_one_way_latency_on_loopback_is_well_under_a_frame(buses):
    uav1, uav2, _ = buses
    drain(uav2, 0, timeout_s=0.1)
    delays = []
    for i in range(300):
        sent = time.perf_counter()
        uav1.publish(Watermark("uav1", float(i), {"uav2": 0}))
        while not wire(uav2.receive(0.0)):
            time.sleep(0)  # let Zenoh's callback thread take the GIL
        delays.append(time.perf_counter() - sent)
    p50, p99 = np.percentile(delays, [50, 99]) * 1e3
    print(f"\none-way latency uav1 -> uav2 (same process, two sessions): "
          f"p50 {p50:.3f} ms, p99 {p99:.3f} ms")
    assert p50 < 20.0


def test_a_killed_peer_is_reported_gone_within_a_second():
    e1, e2 = ports(2)
    config = ZenohBusConfig(SWARM, "uav2", frozenset({"uav1"}), frozenset(), (e2,), (e1,))
    code = textwrap.dedent(f"""
        import time
        from protocol.zenoh_bus import ZenohBus, ZenohBusConfig
        bus = ZenohBus(ZenohBusConfig({SWARM!r}, "uav1", frozenset(), frozenset({{"uav2"}}),
                                      ({e1!r},), ({e2!r},)))
        print("up", flush=True)
        time.sleep(60)
    """)
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    bus = ZenohBus(config)
    try:
        assert child.stdout.readline().strip() == "up"
        assert bus.wait_for_peers({"uav1"}, 10.0)
        killed = time.monotonic()
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=5)
        gone = None
        while gone is None and time.monotonic() - killed < 5.0:
            if PeerState("uav1", False) in bus.receive(0.0):
                gone = time.monotonic() - killed
            time.sleep(0.002)
        print(f"\nkill -9 seen through liveliness after {gone * 1e3:.1f} ms")
        assert gone is not None and gone < 1.0
        assert "uav1" not in bus.alive_peers
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        bus.close()


def test_a_swarm_listener_sees_tracks_claims_and_drones(buses):
    uav1, uav2, uav3 = buses
    listener = SwarmListener(SWARM, [b.config.listen[0] for b in buses])
    try:
        deadline = time.monotonic() + WAIT_S
        items = []
        while time.monotonic() < deadline and len({i.agent for i in items
                                                   if isinstance(i, PeerState)}) < 3:
            items += listener.poll()
            time.sleep(0.02)
        time.sleep(0.3)  # the listener's subscribers reach the agents
        uav2.publish(Claim("uav2", "uav1", "uav1-3", 2.0, 7))
        uav3.publish(TrackUpdate("uav3", 2.0, ()))
        uav1.publish(offer())  # offers are not the monitor's
        while time.monotonic() < deadline and len(wire(items)) < 2:
            items += listener.poll()
            time.sleep(0.02)
        time.sleep(0.1)
        items += listener.poll()
    finally:
        listener.close()
    assert {i.agent for i in items if isinstance(i, PeerState)} == {"uav1", "uav2", "uav3"}
    assert sorted(wire(items), key=repr) == [Claim("uav2", "uav1", "uav1-3", 2.0, 7),
                                             TrackUpdate("uav3", 2.0, ())]


def test_configuration_is_checked_and_comes_from_the_swarm():
    from agent.config import load_swarm_file

    swarm = load_swarm_file(Path(__file__).resolve().parents[2] / "deploy" / "swarm-3.toml")
    config = ZenohBusConfig.from_swarm(swarm, "uav2")
    assert config.listen == ("tcp/127.0.0.1:7448",)
    assert set(config.connect) == {"tcp/127.0.0.1:7447", "tcp/127.0.0.1:7449"}
    assert config.upstreams == config.downstreams == frozenset({"uav1", "uav3"})
    with pytest.raises(ValueError, match="unknown network parameter.*lease"):
        NetworkParams.from_mapping({"lease": 5})
    with pytest.raises(ValueError, match="lease_ms must be a positive integer, got 0"):
        NetworkParams(lease_ms=0)
    with pytest.raises(ValueError, match="endpoint must look like"):
        ZenohBusConfig(SWARM, "uav1", listen=("localhost",))
    with pytest.raises(ValueError, match="own neighbour"):
        ZenohBusConfig(SWARM, "uav1", upstreams=frozenset({"uav1"}))


def test_the_deploy_profiles_are_valid_zenoh_configs():
    deploy = Path(__file__).resolve().parents[2] / "deploy"
    peer = zenoh_config(["tcp/127.0.0.1:0"], [], NetworkParams(lease_ms=3000),
                        (deploy / "zenoh-peer.json5").read_text())
    assert json.loads(peer.get_json("transport/link/tx/lease")) == 3000  # ours go over it
    assert json.loads(peer.get_json("scouting/multicast/enabled")) is False
    acl = zenoh.Config.from_json5((deploy / "zenoh-tls-acl.json5").read_text())
    assert json.loads(acl.get_json("access_control/default_permission")) == "deny"
    assert json.loads(acl.get_json("transport/link/tls/enable_mtls")) is True


def test_the_monitor_command_prints_handovers_and_vehicles_as_json(buses, capsys):
    import argparse
    import threading

    from agent import monitor

    uav1, uav2, uav3 = buses
    parser = argparse.ArgumentParser()
    monitor.add_arguments(parser)
    args = parser.parse_args(["--swarm", SWARM, "--duration", "1.5", "--json",
                              *(f"--connect={b.config.listen[0]}" for b in buses)])

    def traffic() -> None:
        time.sleep(0.7)  # the monitor's subscribers reach the agents
        uav2.publish(Claim("uav2", "uav1", "uav1-3", 2.0, 7))
        uav2.publish(TrackUpdate("uav2", 2.0, (TrackState(7, "uav1-3", 1.0, 2.0, 10.0, 0.0,
                                                          True),)))

    thread = threading.Thread(target=traffic)
    thread.start()
    assert monitor.run(args) == 0
    thread.join()
    events = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert {"event": "handover", "t": 2.0, "gid": "uav1-3", "from": "uav1", "to": "uav2",
            "local_id": 7} in events
    (tracks,) = [e for e in events if e["event"] == "tracks"]
    assert tracks["vehicles"] == [{"gid": "uav1-3", "provisional": False, "local_id": 7,
                                   "x": 1.0, "y": 2.0,
                                   "speed_kmh": 36.0, "heading_deg": 90.0, "moving": True}]
    assert {e["agent"] for e in events if e["event"] == "peer"} == {"uav1", "uav2", "uav3"}


FLOODER = textwrap.dedent("""
    import sys, time, zenoh
    from handover.messages import TrackState, TrackUpdate
    from protocol.codec import encode
    from protocol.zenoh_bus import NetworkParams, zenoh_config
    connect, swarm, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    session = zenoh.open(zenoh_config([], [connect], NetworkParams()))
    publisher = session.declare_publisher(f"skyrelay/{swarm}/uav3/tracks",
                                          congestion_control=zenoh.CongestionControl.BLOCK)
    deadline = time.monotonic() + 10.0
    while not publisher.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.01)
    tracks = tuple(TrackState(i, None, 1.0, 2.0, 3.0, 0.5, True) for i in range(900))
    big = encode(TrackUpdate("uav3", 1.0, tracks))
    print(len(big), flush=True)
    sent, end = 0, time.monotonic() + seconds
    while time.monotonic() < end:
        publisher.put(big if sent % 2 else b"\\xc1 junk")
        sent += 1
    print(sent, flush=True)
    session.close()
""")


def test_a_flooding_neighbour_is_rate_limited_and_does_not_stall_the_loop():
    e1, e2 = ports(2)
    params = NetworkParams(sender_rate_msgs_per_s=200.0, sender_burst_msgs=100)
    victim = ZenohBus(ZenohBusConfig(SWARM, "uav2", frozenset({"uav1", "uav3"}), frozenset(),
                                     (e2,), (e1,), params))
    uav1 = ZenohBus(ZenohBusConfig(SWARM, "uav1", frozenset(), frozenset({"uav2"}), (e1,), (e2,)))
    flooder = subprocess.Popen([sys.executable, "-c", FLOODER, e2, SWARM, "2.0"],
                               stdout=subprocess.PIPE, text=True)
    try:
        assert victim.wait_for_peers({"uav1"}, WAIT_S)
        size = int(flooder.stdout.readline())  # the flood starts now
        steps, got, sent_offer = [], [], False
        started = time.monotonic()
        while time.monotonic() - started < 2.5:
            if not sent_offer and time.monotonic() - started > 1.0:
                uav1.publish(offer(seq=1))  # a well-behaved neighbour, in the middle of it
                sent_offer = True
            t0 = time.perf_counter()
            got += wire(victim.receive(0.0))
            victim.take_errors()
            steps.append(time.perf_counter() - t0)
            time.sleep(0.02)  # the rest of a 50 Hz loop's step
        sent = int(flooder.stdout.readline())
        assert flooder.wait(timeout=10) == 0
        got += wire(drain(victim, 0, timeout_s=0.3))
    finally:
        if flooder.poll() is None:
            flooder.kill()
            flooder.wait()
        uav1.close()
        victim.close()
    stats = victim.stats
    print(f"\nflood of {sent} payloads ({size} bytes every other one) in 2 s: "
          f"{stats.rate_limited} rate-limited, {stats.decode_errors} bad, "
          f"{stats.delivered} delivered; slowest receive() {max(steps) * 1e3:.1f} ms "
          f"over {len(steps)} steps")
    assert size > 30_000 and sent > 2 * params.sender_burst_msgs
    assert offer(seq=1) in got  # uav1's budget is its own
    # What got through is bounded by the bucket: its burst plus its rate over the flood.
    admitted = stats.delivered + stats.decode_errors + stats.dropped
    assert stats.rate_limited > 0 and admitted <= params.sender_burst_msgs + 200.0 * 3.0 + 1
    assert stats.rate_limited + admitted >= sent * 0.5  # Zenoh delivered most; all counted
    # The loop is never held: each step decodes at most the buckets' worth (under a load
    # average of 30, the slowest step measured 0.22 s, all of them together under 1 s).
    assert max(steps) < 1.0 and sum(steps) < 1.25
