"""The Bus: one agent's endpoint on the swarm network.

The agent loop owns all mutable state; the bus only moves messages. Transports deliver into a
per-endpoint inbox as messages arrive, and the loop drains it once per step::

    inbox = bus.receive(now)                     # every item that has arrived by ``now``
    for msg in engine.step(tracks, inbox, now):
        bus.publish(msg)

Routing follows the message's row in ``protocol.registry``: an Offer or a Claim goes to its
``receiver`` only; a Watermark or a TrackUpdate goes to every endpoint that lists the sender as a
neighbour. Liveliness changes of a
neighbour arrive as ``PeerState`` items in the same inbox. Bytes that do not decode are counted
(``stats.decode_errors``), kept for the agent to log (``take_errors``) and never delivered.

Implementations: ``protocol.memory_bus`` (simulated network, for tests and the in-process run)
and ``protocol.zenoh_bus``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from handover.messages import InboxItem, WireMessage
from protocol.errors import DecodeError


@dataclass(frozen=True)
class BusStats:
    """Message counters of an endpoint or a whole network, counted since it was made.

    sent:          messages accepted by ``publish`` (one per call, whatever the fan-out)
    delivered:     wire messages handed out by ``receive`` (PeerState items not counted)
    dropped:       copies lost in transit (simulated loss)
    duplicated:    extra copies made in transit (simulated duplication)
    decode_errors: received payloads that failed to decode, discarded
    undeliverable: messages or copies that found no live receiver, or left a down sender
    bytes_sent:     payload bytes of the messages published (0 where a transport does not count)
    bytes_received: payload bytes that arrived, good or bad (0 where a transport does not count)
    rate_limited:   received payloads over their sender's rate budget, discarded undecoded
    """

    sent: int = 0
    delivered: int = 0
    dropped: int = 0
    duplicated: int = 0
    decode_errors: int = 0
    undeliverable: int = 0
    bytes_sent: int = 0
    bytes_received: int = 0
    rate_limited: int = 0


@runtime_checkable
class Bus(Protocol):
    """One agent's endpoint. Not thread-safe for the caller: one loop publishes and receives."""

    @property
    def agent(self) -> str:
        """The agent this endpoint speaks for; every message it publishes has this sender."""
        ...

    @property
    def stats(self) -> BusStats:
        """A snapshot of this endpoint's counters."""
        ...

    def publish(self, msg: WireMessage) -> None:
        """Send ``msg``, routed by its type.

        Raises ``EncodeError`` for a message peers would reject (nothing is sent),
        ``ValueError`` if ``msg.sender`` is not this endpoint's agent, and ``BusClosedError``
        after ``close()``.
        """
        ...

    def receive(self, now: float) -> list[InboxItem]:
        """Every item that has arrived by ``now`` (swarm clock, s), oldest first, each once.

        A simulated transport uses ``now`` to decide what has arrived; a real one returns
        everything queued. Raises ``BusClosedError`` after ``close()``.
        """
        ...

    def take_errors(self) -> list[DecodeError]:
        """The decode errors since the last call (the latest few; ``stats`` counts all)."""
        ...

    def error_kinds(self) -> dict[str, int]:
        """Every decode error since the endpoint was made, counted by ``DecodeError.kind``."""
        ...

    def close(self) -> None:
        """Leave the network: neighbours see this agent go away. Idempotent."""
        ...
