"""Zenoh key expressions of a swarm, all in this one module.

Every key lives under ``skyrelay/<swarm>/``:

    <A>/offers/<B>      offers of A to its downstream neighbour B     (publisher A)
    <B>/claims/<A>      claims of B for gids that A offered            (publisher B)
    <A>/watermark       A's watermark, for every downstream neighbour  (publisher A)
    <A>/tracks          A's current tracks, for monitors               (publisher A)
    <A>/telemetry       A's pose and health, for monitors              (publisher A)
    <A>/buffer/<B>      queryable: A's pending offers to B (resync)    (A answers)
    <A>/clock           queryable: A's data clock now (offset probes)  (A answers)
    alive/<A>           liveliness token of A

So the agent in a key's third chunk is always the one that publishes (or answers) on it. Swarm
and agent names follow the codec's id rule (1..64 chars of [A-Za-z0-9_.-]), which keeps Zenoh's
special characters ('/', '*', '$', '?', '#') out. Agent names may not be a topic word such as
"alive" or "tracks": ``skyrelay/s/*/tracks`` would match the liveliness token of an agent called
"tracks".
"""

from __future__ import annotations

from enum import StrEnum
from typing import NamedTuple

from handover.messages import Claim, Offer, TrackUpdate, Watermark, WireMessage
from protocol.codec import is_valid_id

ROOT = "skyrelay"


class Topic(StrEnum):
    """The chunk that names what a key carries."""

    OFFERS = "offers"
    CLAIMS = "claims"
    WATERMARK = "watermark"
    TRACKS = "tracks"
    TELEMETRY = "telemetry"
    BUFFER = "buffer"
    CLOCK = "clock"
    ALIVE = "alive"


# Keys <A>/<topic>/<B>; the other agent topics are <A>/<topic>.
_PEER_TOPICS = frozenset({Topic.OFFERS, Topic.CLAIMS, Topic.BUFFER})
_TOPIC_NAMES = frozenset(topic.value for topic in Topic)


class KeyParts(NamedTuple):
    """A parsed key: ``agent`` publishes on it; ``peer`` is the other end, when there is one."""

    swarm: str
    agent: str
    topic: Topic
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


def key_for(swarm: str, msg: WireMessage) -> str:
    """The key a wire message is published on."""
    if isinstance(msg, Offer):
        return offers_key(swarm, msg.sender, msg.receiver)
    if isinstance(msg, Claim):
        return claims_key(swarm, msg.sender, msg.receiver)
    if isinstance(msg, Watermark):
        return watermark_key(swarm, msg.sender)
    if isinstance(msg, TrackUpdate):
        return tracks_key(swarm, msg.sender)
    raise ValueError(f"not a wire message, it has no key: {msg!r}")


def parse_key(key: str) -> KeyParts:
    """The parts of a concrete key (no wildcards); ``ValueError`` naming the key otherwise."""
    if not isinstance(key, str):
        raise TypeError(f"a key is a str, got {key!r}")
    try:
        return _parse(key)
    except ValueError as exc:
        raise ValueError(f"malformed skyrelay key {key!r}: {exc}") from None


def _parse(key: str) -> KeyParts:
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
    if rest[1] not in _TOPIC_NAMES or rest[1] == Topic.ALIVE:
        raise ValueError(f"unknown topic {rest[1]!r}")
    topic = Topic(rest[1])
    if topic in _PEER_TOPICS:
        if len(rest) != 3:
            raise ValueError(f"expected <agent>/{topic}/<peer>")
        peer = check_agent(rest[2])
        if peer == agent:
            raise ValueError(f"peer must differ from agent {agent!r}")
        return KeyParts(swarm, agent, topic, peer)
    if len(rest) != 2:
        raise ValueError(f"expected <agent>/{topic}")
    return KeyParts(swarm, agent, topic, None)
