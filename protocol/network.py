"""Where an agent sits on the swarm's network: its endpoints, its neighbours, the transport's
settings. Plain validated configuration; ``protocol.zenoh_bus`` turns it into a Zenoh session.

    config = ZenohBusConfig.from_swarm(swarm, "uav2")   # listen on uav2's endpoint, connect
                                                         # to uav1's and uav3's
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from handover.topology import Swarm
from protocol import keys
from protocol.codec import MAX_PAYLOAD_BYTES


def check_endpoint(endpoint: object) -> str:
    if not isinstance(endpoint, str) or "/" not in endpoint:
        raise ValueError(f"zenoh endpoint must look like tcp/HOST:PORT, got {endpoint!r}")
    return endpoint


@dataclass(frozen=True)
class NetworkParams:
    """Transport settings, from the swarm file's ``[network]`` table.

    lease_ms: a peer silent this long (ms) is gone; its liveliness token drops with it.
    inbox_capacity: payloads queued between two ``receive`` calls before new ones are dropped.
    resync_timeout_s: how long ``resync`` waits for the upstream's buffer (s).
    reconnect_ms / reconnect_max_ms: first and longest retry period (ms) of a connect endpoint
    whose peer is down, so a restarted neighbour is reached again within about the latter.
    max_payload_bytes: a received payload larger than this (bytes) is counted and dropped
    before it is copied or decoded; at most the codec's MAX_PAYLOAD_BYTES. Zenoh itself drops
    messages over ``protocol.zenoh_bus.ZENOH_RX_MAX_BYTES`` (16 MiB) unseen, so uncounted.
    sender_rate_msgs_per_s / sender_burst_msgs, sender_rate_bytes_per_s / sender_burst_bytes:
    each neighbour's payloads are admitted by two token buckets, of this rate (messages/s,
    bytes/s) and depth (messages, bytes; the bytes' at least ``max_payload_bytes``); the excess
    is counted in ``stats.rate_limited`` and dropped. Senders that are not neighbours share
    one pair. Decoding costs about a payload's size, so the bytes bound the loop's work.
    block_timeout_ms: how long (ms) publishing an offer or a claim may wait for room in a
    neighbour's send queue; past it Zenoh closes that link (the neighbour's liveliness goes,
    as if it had left) instead of stalling this agent's loop until the lease.
    """

    lease_ms: int = 10_000
    inbox_capacity: int = 10_000
    resync_timeout_s: float = 2.0
    reconnect_ms: int = 100
    reconnect_max_ms: int = 1_000
    max_payload_bytes: int = MAX_PAYLOAD_BYTES
    sender_rate_msgs_per_s: float = 1_000.0
    sender_burst_msgs: int = 2_000
    sender_rate_bytes_per_s: float = 262_144.0
    sender_burst_bytes: int = 131_072
    block_timeout_ms: int = 250

    def __post_init__(self) -> None:
        for name in ("lease_ms", "inbox_capacity", "reconnect_ms", "reconnect_max_ms",
                     "max_payload_bytes", "sender_burst_msgs", "sender_burst_bytes",
                     "block_timeout_ms"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"network {name} must be a positive integer, got {value!r}")
        for name, unit in (("resync_timeout_s", "s"), ("sender_rate_msgs_per_s", "messages/s"),
                           ("sender_rate_bytes_per_s", "bytes/s")):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not (
                    math.isfinite(value) and value > 0):
                raise ValueError(f"network {name} must be > 0 {unit}, got {value!r}")
        if self.max_payload_bytes > MAX_PAYLOAD_BYTES:
            raise ValueError(f"network max_payload_bytes must be <= the codec's "
                             f"MAX_PAYLOAD_BYTES={MAX_PAYLOAD_BYTES}, got "
                             f"{self.max_payload_bytes!r}")
        if self.sender_burst_bytes < self.max_payload_bytes:
            raise ValueError(f"network sender_burst_bytes ({self.sender_burst_bytes!r}) must be "
                             f">= max_payload_bytes ({self.max_payload_bytes!r}), or a payload "
                             f"of the largest size would never pass")
        if self.block_timeout_ms >= self.lease_ms:
            raise ValueError(f"network block_timeout_ms ({self.block_timeout_ms!r}) must be < "
                             f"lease_ms ({self.lease_ms!r}): past the lease the link is gone "
                             f"anyway")
        if self.reconnect_max_ms < self.reconnect_ms:
            raise ValueError(f"network reconnect_max_ms ({self.reconnect_max_ms!r}) must be >= "
                             f"reconnect_ms ({self.reconnect_ms!r})")

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any]) -> NetworkParams:
        """Build from the ``[network]`` table, rejecting unknown keys by name."""
        if not isinstance(mapping, Mapping):
            raise ValueError(f"network must be a table, got {mapping!r}")
        unknown = sorted(set(map(str, mapping)) - {f.name for f in fields(cls)})
        if unknown:
            raise ValueError(f"unknown network parameter(s): {', '.join(unknown)}")
        return cls(**mapping)


@dataclass(frozen=True)
class ZenohBusConfig:
    """One agent's place on the network. ``base_json5``: a Zenoh config document (e.g. the
    TLS + access-control profile of deploy/) that mode, endpoints, scouting and lease go over."""

    swarm: str
    agent: str
    upstreams: frozenset[str] = frozenset()
    downstreams: frozenset[str] = frozenset()
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    params: NetworkParams = field(default_factory=NetworkParams)
    base_json5: str | None = None

    def __post_init__(self) -> None:
        keys.check_swarm(self.swarm)
        keys.check_agent(self.agent)
        for peer in self.neighbours:
            keys.check_agent(peer)
        if self.agent in self.neighbours:
            raise ValueError(f"agent {self.agent!r} cannot be its own neighbour")
        for endpoint in (*self.listen, *self.connect):
            check_endpoint(endpoint)

    @property
    def neighbours(self) -> frozenset[str]:
        return self.upstreams | self.downstreams

    @classmethod
    def from_swarm(cls, swarm: Swarm, agent: str, *, base_json5: str | None = None,
                   params: NetworkParams | None = None) -> ZenohBusConfig:
        """Listen on the agent's endpoint, connect to each neighbour's; ``[network]`` params."""
        if agent not in swarm.agents:
            raise ValueError(f"agent {agent!r} is not in swarm {swarm.name!r}")
        upstreams = frozenset(e.source for e in swarm.upstream_edges(agent))
        downstreams = frozenset(e.target for e in swarm.downstream_edges(agent))
        own = swarm.agents[agent].endpoint
        connect = tuple(
            endpoint for peer in sorted(upstreams | downstreams)
            if (endpoint := swarm.agents[peer].endpoint) is not None
        )
        params = params or NetworkParams.from_mapping(swarm.network)
        return cls(swarm.name, agent, upstreams, downstreams, (own,) if own else (), connect,
                   params, base_json5)
