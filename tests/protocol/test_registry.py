"""The message registry: one row per message class, and a new kind needs only its row."""

from __future__ import annotations

import dataclasses
import inspect
import typing
from dataclasses import dataclass

import pytest

import handover.messages as messages
from handover.messages import PeerState, TrackState
from protocol import keys
from protocol.clock_offset import to_local_time
from protocol.codec import decode, encode, from_wire, to_wire
from protocol.errors import DecodeError
from protocol.inbox import checked_message
from protocol.memory_bus import InMemoryNetwork
from protocol.registry import MESSAGES, Delivery, MessageKind, MessageRegistry
from protocol.wire_fields import Field, Fields

NOT_MESSAGES = {TrackState: "a record inside a TrackUpdate",
                PeerState: "a local event, never on the wire"}


def test_every_message_class_has_exactly_one_row() -> None:
    classes = [cls for _, cls in inspect.getmembers(messages, dataclasses.is_dataclass)
               if cls.__module__ == messages.__name__ and cls not in NOT_MESSAGES]
    rows = [kind.cls for kind in MESSAGES.kinds]
    assert set(rows) == set(classes)
    assert len(rows) == len(set(rows))


def test_the_message_unions_are_the_registrys() -> None:
    published = {kind.cls for kind in MESSAGES.published()}
    assert set(typing.get_args(messages.WireMessage)) == published
    assert set(typing.get_args(messages.InboxItem)) == {kind.cls for kind in MESSAGES.kinds} | {
        PeerState}


@dataclass(frozen=True)
class Ping:
    """A test-only message: sent to one neighbour, stamped with two data times."""

    sender: str
    receiver: str
    t: float
    t_asked: float
    nonce: int


@dataclass(frozen=True)
class Beacon:
    """A test-only message: sent to every neighbour."""

    sender: str
    t: float
    label: str | None = None


PING = MessageKind(Ping, "ping", (
    Field("receiver", "to", Fields.receiver),
    Field("t_asked", "ta", Fields.time_until_t),
    Field("nonce", "n", Fields.count),
), "pings", addressed=True, delivery=Delivery.MUST_ARRIVE, data_times=("t_asked", "t"))
BEACON = MessageKind(Beacon, "beacon", (Field("label", "l", Fields.ident, optional=True),),
                     "beacons", addressed=False, delivery=Delivery.LATEST_WINS)
REGISTRY = MessageRegistry((*MESSAGES.kinds, PING, BEACON))


def test_a_new_kind_needs_only_a_dataclass_and_a_row() -> None:
    ping, beacon = Ping("uav1", "uav2", 2.0, 1.5, 7), Beacon("uav1", 2.0, "hello")
    for msg in (ping, beacon, Beacon("uav2", 3.0)):
        assert decode(encode(msg, REGISTRY), REGISTRY) == msg
    with pytest.raises(DecodeError, match="message.k must be one of"):
        decode(encode(ping, REGISTRY))  # the built-in registry does not know it
    with pytest.raises(DecodeError, match=r"ping.ta must be <= t"):
        from_wire({**to_wire(ping, REGISTRY), "ta": 3.0}, REGISTRY)  # the row's checks apply

    key = keys.key_for("s", ping, REGISTRY)
    assert key == "skyrelay/s/uav1/pings/uav2"
    assert keys.parse_key(key, REGISTRY) == keys.KeyParts("s", "uav1", "pings", "uav2")
    assert keys.key_for("s", beacon, REGISTRY) == "skyrelay/s/uav1/beacons"
    assert checked_message("s", key, encode(ping, REGISTRY), "uav2", REGISTRY) == ping
    with pytest.raises(DecodeError, match="on key"):
        checked_message("s", "skyrelay/s/uav1/beacons", encode(ping, REGISTRY), None, REGISTRY)
    assert {"skyrelay/s/*/pings/uav2", "skyrelay/s/uav1/beacons", "skyrelay/s/uav3/beacons"} <= set(
        keys.subscriptions("s", "uav2", {"uav1", "uav3"}, REGISTRY))

    assert to_local_time(ping, 0.5, REGISTRY) == Ping("uav1", "uav2", 1.5, 1.0, 7)
    assert to_local_time(beacon, 0.5, REGISTRY) == Beacon("uav1", 1.5, "hello")


def test_a_new_kind_is_routed_by_its_row_on_the_in_memory_bus() -> None:
    net = InMemoryNetwork(registry=REGISTRY)
    a = net.endpoint("uav1", {"uav2", "uav3"})
    b, c = net.endpoint("uav2", {"uav1"}), net.endpoint("uav3", {"uav1"})
    ping, beacon = Ping("uav1", "uav2", 2.0, 1.5, 7), Beacon("uav1", 2.0)
    a.publish(ping)
    a.publish(beacon)
    assert [i for i in b.receive(0.0) if not isinstance(i, PeerState)] == [ping, beacon]
    assert [i for i in c.receive(0.0) if not isinstance(i, PeerState)] == [beacon]


def test_a_row_must_fit_its_class_and_be_the_only_one_of_its_class_and_tag() -> None:
    with pytest.raises(ValueError, match="Beacon has no receiver, zone"):
        MessageKind(Beacon, "beacon", (Field("zone", "z", Fields.ident),), "beacons",
                    addressed=True, delivery=Delivery.MUST_ARRIVE)
    with pytest.raises(ValueError, match="one row per class and per tag"):
        MessageRegistry((BEACON, dataclasses.replace(PING, tag="beacon")))
    with pytest.raises(ValueError, match="one row per class and per tag"):
        MessageRegistry((BEACON, dataclasses.replace(BEACON, tag="beacon2")))
