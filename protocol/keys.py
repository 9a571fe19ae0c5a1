"""Zenoh key expressions of a swarm, all in this one module.

Every key lives under ``skyrelay/<swarm>/``:

    <A>/offers/<B>      offers of A to its downstream neighbour B     (publisher A)
    <B>/claims/<A>      claims of B for gids that A offered            (publisher B)
    <A>/watermark       A's watermark, for every downstream neighbour  (publisher A)
    <A>/tracks          A's current tracks, for monitors               (publisher A)
    <A>/telemetry       A's telemetry health, for monitors (1 Hz)      (publisher A)
    <A>/buffer/<B>      queryable: A's pending offers to B (resync)    (A answers)
    <A>/clock           queryable: A's data clock now (offset probes)  (A answers)
    alive/<A>           liveliness token of A

The message keys follow the rows of ``protocol.registry`` (``key_for``, ``subscriptions``):
``<sender>/<topic>/<receiver>`` for a kind sent to its receiver alone, ``<sender>/<topic>`` for
one sent to every neighbour.

So the agent in a key's third chunk is always the one that publishes (or answers) on it. Swarm
and agent names follow the codec's id rule (1..64 chars of [A-Za-z0-9_.-]), which keeps Zenoh's
special characters ('/', '*', '$', '?', '#') out. Agent names may not be a topic word such as
"alive" or "tracks": ``skyrelay/s/*/tracks`` would match the liveliness token of an agent called
"tracks".
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

from handover.messages import WireMessage
from protocol.registry import MESSAGES, MessageRegistry
from protocol.topics import Topic
from protocol.wire_fields import is_valid_id

ROOT = "skyrelay"

_BUILT_IN_TOPICS = frozenset(topic.value for topic in Topic)
# No agent may be called like a topic (see the module docstring).
_TOPIC_NAMES = _BUILT_IN_TOPICS | MESSAGES.topics


class KeyParts(NamedTuple):
    """A parsed key: ``agent`` publishes on it; ``peer`` is the other end, when there is one.
    ``topic`` is a ``Topic`` for the built-in topics."""

    swarm: str
    agent: str
    topic: str
    peer: str | None


def check_swarm(swarm: str) -> str:
    if not is_valid_id(swarm):
        raise ValueError(f"swarm name must be 1..64 chars of [A-Za-z0-9_.-], got {swarm!r}")
    return swarm


def check_agent(agent: str) -> str:
    if not is_valid_id(agent) or agent in _TOPIC_NAMES:
        raise ValueError(
            f"agent name must be 1..64 chars of [A-Za-z0-9_.-] and not one of "
            f"{sorted(_TOPIC_NAMES)}, got {agent!r}"
        )
    return agent


def _key(swarm: str, *chunks: str) -> str:
    return "/".join((ROOT, check_swarm(swarm), *chunks))


def _pair_key(swarm: str, agent: str, topic: Topic, peer: str) -> str:
    if check_agent(agent) == check_agent(peer):
        raise ValueError(f"{topic} key needs two different agents, got {agent!r} twice")
    return _key(swarm, agent, topic, peer)


def offers_key(swarm: str, sender: str, receiver: str) -> str:
    return _pair_key(swarm, sender, Topic.OFFERS, receiver)


def claims_key(swarm: str, sender: str, receiver: str) -> str:
    """Claims of ``sender`` (downstream) for gids offered by ``receiver`` (upstream)."""
    return _pair_key(swarm, sender, Topic.CLAIMS, receiver)


def watermark_key(swarm: str, sender: str) -> str:
    return _key(swarm, check_agent(sender), Topic.WATERMARK)


def tracks_key(swarm: str, sender: str) -> str:
    return _key(swarm, check_agent(sender), Topic.TRACKS)


def telemetry_key(swarm: str, sender: str) -> str:
    return _key(swarm, check_agent(sender), Topic.TELEMETRY)


def buffer_key(swarm: str, owner: str, peer: str) -> str:
    """The queryable where ``owner`` answers with its pending offers to ``peer``."""
    return _pair_key(swarm, owner, Topic.BUFFER, peer)


def clock_key(swarm: str, owner: str) -> str:
    """The queryable where ``owner`` answers with its data clock (clock offset probes)."""
    return _key(swarm, check_agent(owner), Topic.CLOCK)


def alive_key(swarm: str, agent: str) -> str:
    return _key(swarm, Topic.ALIVE, check_agent(agent))


def offers_to_key(swarm: str, receiver: str) -> str:
    """Subscriber of ``receiver`` for the offers of every upstream neighbour."""
    return _key(swarm, "*", Topic.OFFERS, check_agent(receiver))


def claims_to_key(swarm: str, receiver: str) -> str:
    """Subscriber of ``receiver`` for the claims of every downstream neighbour."""
    return _key(swarm, "*", Topic.CLAIMS, check_agent(receiver))


def all_watermarks_key(swarm: str) -> str:
    return _key(swarm, "*", Topic.WATERMARK)


def all_tracks_key(swarm: str) -> str:
    return _key(swarm, "*", Topic.TRACKS)


def all_telemetry_key(swarm: str) -> str:
    return _key(swarm, "*", Topic.TELEMETRY)


def all_alive_key(swarm: str) -> str:
    return _key(swarm, Topic.ALIVE, "*")


def key_for(swarm: str, msg: WireMessage, registry: MessageRegistry = MESSAGES) -> str:
    """The key a wire message is published on."""
    kind = registry.kind_of(msg)
    if kind is None or kind.delivery is None:
        raise ValueError(f"not a wire message, it has no key: {msg!r}")
    if kind.addressed:
        return _pair_key(swarm, msg.sender, kind.topic, msg.receiver)  # type: ignore[union-attr]
    return _key(swarm, check_agent(msg.sender), kind.topic)


def subscriptions(swarm: str, receiver: str, neighbours: Iterable[str],
                  registry: MessageRegistry = MESSAGES) -> list[str]:
    """What ``receiver`` subscribes to: the messages of each published kind addressed to it,
    from anyone, and those its ``neighbours`` send to every neighbour."""
    wanted = []
    for kind in registry.published():
        if kind.addressed:
            wanted.append(_key(swarm, "*", kind.topic, check_agent(receiver)))
        else:
            wanted += [_key(swarm, check_agent(peer), kind.topic) for peer in sorted(neighbours)]
    return wanted


def parse_key(key: str, registry: MessageRegistry = MESSAGES) -> KeyParts:
    """The parts of a concrete key (no wildcards); ``ValueError`` naming the key otherwise."""
    if not isinstance(key, str):
        raise TypeError(f"a key is a str, got {key!r}")
    try:
        return _parse(key, registry)
    except ValueError as exc:
        raise ValueError(f"malformed skyrelay key {key!r}: {exc}") from None


def _parse(key: str, registry: MessageRegistry) -> KeyParts:
    chunks = key.split("/")
    if len(chunks) < 4 or chunks[0] != ROOT:
        raise ValueError(f"expected {ROOT}/<swarm>/... with at least 4 chunks")
    swarm = check_swarm(chunks[1])
    rest = chunks[2:]
    if rest[0] == Topic.ALIVE:
        if len(rest) != 2:
            raise ValueError("expected alive/<agent>")
        return KeyParts(swarm, check_agent(rest[1]), Topic.ALIVE, None)
    agent = check_agent(rest[0])
    if rest[1] not in _TOPIC_NAMES | registry.topics or rest[1] == Topic.ALIVE:
        raise ValueError(f"unknown topic {rest[1]!r}")
    topic = Topic(rest[1]) if rest[1] in _BUILT_IN_TOPICS else rest[1]
    if topic in registry.peer_topics:
        if len(rest) != 3:
            raise ValueError(f"expected <agent>/{topic}/<peer>")
        peer = check_agent(rest[2])
        if peer == agent:
            raise ValueError(f"peer must differ from agent {agent!r}")
        return KeyParts(swarm, agent, topic, peer)
    if len(rest) != 2:
        raise ValueError(f"expected <agent>/{topic}")
    return KeyParts(swarm, agent, topic, None)
