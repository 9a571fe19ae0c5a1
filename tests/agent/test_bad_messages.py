"""Bad-message reporting: a line each for the first few, then summaries per kind, every
dropped payload counted, never an empty reason (over the in-memory bus and the real inbox)."""

from __future__ import annotations

import msgpack

from agent.bad_messages import BadMessageReport
from protocol.codec import encode
from protocol.inbox import ReceiveInbox
from protocol.memory_bus import InMemoryNetwork
from protocol.network import NetworkParams
from handover.messages import Claim

KEY = "skyrelay/corridor/uav1/claims/uav2"


class StepClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_the_first_lines_then_a_summary_per_kind_at_intervals():
    net = InMemoryNetwork(delay_s=0.0)
    bus = net.endpoint("uav2")
    lines: list[str] = []
    clock = StepClock()
    report = BadMessageReport(lines.append, clock, first_lines=3, every_s=10.0)
    for _ in range(5):
        net.inject("uav2", b"\xc1")  # msgpack's unused byte: its exception has no message
    net.inject("uav2", msgpack.packb({"v": 9, "k": "claim"}))
    bus.receive(0.0)
    report.poll(bus)
    assert len(lines) == 3  # one by one, with the exception's type for its empty message
    assert all(line == "dropped a bad message (not msgpack): malformed msgpack payload "
                       "(1 bytes): FormatError" for line in lines)
    for _ in range(100):
        net.inject("uav2", b"\xc1")
    bus.receive(0.0)
    clock.t = 9.0
    report.poll(bus)
    assert len(lines) == 3  # the first summary is due 10 s on
    clock.t = 10.0
    report.poll(bus)
    assert lines[-1] == ("bad messages since the last summary: 105 not msgpack, 1 wrong "
                         "version; 106 dropped in all, 3 logged one by one")
    for _ in range(7):
        net.inject("uav2", b"\xc1")
    bus.receive(0.0)
    clock.t = 15.0
    report.poll(bus)
    assert len(lines) == 4  # the next is due 10 s after that one
    clock.t = 20.5
    report.poll(bus)
    assert lines[-1] == ("bad messages since the last summary: 7 not msgpack; 113 dropped in "
                         "all, 3 logged one by one")
    report.close(bus)
    assert len(lines) == 5  # nothing new: no line
    net.inject("uav2", b"\xc1")
    bus.receive(0.0)
    report.close(bus)
    assert lines[-1].startswith("bad messages since the last summary: 1 not msgpack; 114")
    assert report.counts(bus) == {"not msgpack": 113, "wrong version": 1}
    assert sum(report.counts(bus).values()) == bus.stats.decode_errors


def test_the_inbox_counts_every_refused_payload_by_kind_beyond_the_errors_it_keeps():
    params = NetworkParams(max_payload_bytes=1024, inbox_capacity=2,
                           sender_burst_bytes=10**6)  # no byte budget in the way
    inbox = ReceiveInbox("corridor", params, frozenset({"uav1"}), clock=lambda: 0.0)
    good = encode(Claim("uav1", "uav2", "uav1-1", 1.0, 3))
    for _ in range(100):
        inbox.accept(KEY, b"\x00" * 2000)  # oversized: refused before any copy
    inbox.accept(KEY, good)
    inbox.accept(KEY.replace("uav1/claims", "uav3/claims"), good)  # a sender not its key's
    inbox.accept(KEY, good)  # the queue holds 2: dropped
    assert len(inbox.decoded("uav2")) == 1
    assert inbox.error_kinds() == {"oversized": 100, "wrong key": 1}
    stats = inbox.stats()
    assert stats.decode_errors == 101 and stats.dropped == 1 and stats.delivered == 1
    assert len(inbox.take_errors()) == 64  # the log keeps a few; the counts keep all
