"""The Bus over Zenoh, peer to peer: one session per agent, no router.

    bus = ZenohBus(ZenohBusConfig.from_swarm(swarm, "uav2"))
    bus.set_buffer_provider(journal.answer)                       # answers resync queries
    bus.wait_for_peers(bus.config.neighbours, timeout_s=10.0)
    for upstream in bus.config.upstreams:
        bus.resync(upstream)                                       # replies land in the inbox
    inbox = bus.receive(now)

Each agent listens on its own endpoint and connects to each neighbour's (peers do not relay for
other peers), with multicast scouting off. It subscribes to the offers and claims addressed to it
and to the watermarks and tracks of its neighbours, declares the queryable ``<me>/buffer/*``
and, last, its liveliness token ``alive/<me>``: a neighbour that sees the token also has every
subscriber declared before it, so what it publishes from then on is delivered (a put made
before the remote subscriber is known is lost).

Zenoh callbacks run on Zenoh's threads and only enqueue: raw payloads with their key, and
``PeerState`` items from the liveliness subscriber, in one bounded, locked queue. ``receive``
decodes in the caller's thread; a payload that does not decode, or whose key names another
sender, topic or receiver than the message, is counted in ``stats.decode_errors``, kept for
``take_errors`` and dropped. A full queue drops the newest payload (``stats.dropped``).

What a neighbour can make us queue is bounded before anything is copied or decoded (the
``[network]`` limits of ``protocol.network.NetworkParams``): a payload over
``max_payload_bytes`` (up to Zenoh's own reassembly bound, ``ZENOH_RX_MAX_BYTES``, 16 MiB)
is a decode error, and each sender's payloads pass a token bucket
(``protocol.rate_limit``) whose excess is counted in ``stats.rate_limited`` and dropped, so a
flooding neighbour spends its own budget, not the others' or the loop's.

Offers and claims must arrive: their publishers block for room under congestion, but only for
``block_timeout_ms``; past it Zenoh closes the link to that neighbour (its liveliness goes)
rather than hold our loop until the lease. Nothing is lost for good by that: the offers stay
in the sender's journal, its buffer queryable answers the receiver's resync, the receiver
decides entries without a neighbour whose liveliness is gone (as after a crash), and claims
are idempotent. Watermarks and tracks are superseded by the next ones: they are dropped rather
than wait. Messages on different keys may arrive out of order (a watermark before the offer
sent just ahead of it); the engine's sequence numbers make that harmless.

The buffer queryable answers in Zenoh's thread through the provider the agent installs, which
must therefore be thread-safe: it returns the pending offers to one peer and, last, a
``ResyncFloor``, each sent as one reply. The asker checks every reply against the buffer key it
asked; the floor tells its engine which sequence numbers it need not wait for (those used
before it asked that were not in the answer: claimed or expired, as after its own restart).
The replies pass the answerer's rate budget (the asker asked for them); one its inbox refuses
(too large, no room) is counted there, and the floor is then withheld, so that the engine
waits for that offer instead of giving it up (``ReceiveInbox.accept_answer``).

Given a ``stamp_clock`` (wall time, unix s; only the agent reads clocks), the bus stamps every
put with its send time in an 8-byte attachment and keeps the put-to-receive time of every
stamped sample that arrives (``one_hop_latencies_s``): on one machine, or with synchronised
clocks, that is the one-hop latency. ``serve_clock`` answers the ``<me>/clock`` queryable with
the agent's data clock; ``probe_clock`` asks a neighbour's without blocking, and the
``(t_sent, t_peer, t_back)`` triples land in ``take_clock_probes`` for an NTP-style offset
estimate (``protocol.clock_offset``).

``SwarmListener`` is the passive side for monitors: it subscribes to every agent's
tracks and claims and to all liveliness tokens. A session that cannot be opened or configured
raises ``ZenohOpenError``. This is the only module that imports zenoh; its configuration lives
in ``protocol.network``.
"""

from __future__ import annotations

import json
import math
import struct
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable

import zenoh

from handover.messages import InboxItem, Offer, PeerState, ResyncFloor, WireMessage
from protocol import keys
from protocol.bus import BusStats
from protocol.codec import decode, encode
from protocol.errors import TRANSPORT, BusClosedError, DecodeError, EncodeError, reason
from protocol.keys import Topic
from protocol.inbox import KEPT_ERRORS, ReceiveInbox
from protocol.network import NetworkParams, ZenohBusConfig, check_endpoint
from protocol.registry import MESSAGES, Delivery, MessageKind

# Zenoh's reassembly bound per message: 256 of our largest payloads, a few MB of memory per
# link at worst. Only a payload larger than this leaves no count (Zenoh drops it inside).
ZENOH_RX_MAX_BYTES = 16 * 1024 * 1024
BufferProvider = Callable[[str], list[Offer | ResyncFloor]]


STAMP = struct.Struct("<d")  # the send-time attachment and the clock reply: one float64
_CONGESTION = {Delivery.MUST_ARRIVE: zenoh.CongestionControl.BLOCK,
               Delivery.LATEST_WINS: zenoh.CongestionControl.DROP}


class ZenohOpenError(RuntimeError):
    """The Zenoh session cannot be opened or configured (an endpoint in use, a bad TLS file or
    profile); the message says which and why."""


def zenoh_config(listen: Iterable[str], connect: Iterable[str], params: NetworkParams,
                 base_json5: str | None = None) -> zenoh.Config:
    """A peer-mode Zenoh config with explicit endpoints and multicast scouting off."""
    listen, connect = [check_endpoint(e) for e in listen], [check_endpoint(e) for e in connect]
    try:
        config = zenoh.Config.from_json5(base_json5) if base_json5 else zenoh.Config()
    except zenoh.ZError as exc:
        raise ZenohOpenError(f"zenoh config profile: {exc}") from None
    retry = {"period_init_ms": params.reconnect_ms, "period_max_ms": params.reconnect_max_ms,
             "period_increase_factor": 2}
    for path, value in (
        ("mode", "peer"), ("listen/endpoints", list(listen)),
        ("connect/endpoints", list(connect)), ("connect/retry", retry),
        ("scouting/multicast/enabled", False), ("transport/link/tx/lease", params.lease_ms),
        ("transport/link/tx/queue/congestion_control/block/wait_before_close",
         params.block_timeout_ms * 1000),  # in microseconds
        # Zenoh reassembles fragmented messages up to this size and drops larger ones
        # unseen; well above max_payload_bytes, so that an oversized payload reaches the
        # inbox, which counts it (as "oversized") before any copy.
        ("transport/link/rx/max_message_size", ZENOH_RX_MAX_BYTES),
        # No time spent discovering peers at open: the endpoints are explicit, and the agent
        # waits for its neighbours' liveliness tokens before relying on them.
        ("scouting/delay", 0),
    ):
        try:
            config.insert_json5(path, json.dumps(value))
        except zenoh.ZError as exc:
            raise ZenohOpenError(f"zenoh config {path} = {value!r}: {exc}") from None
    return config


class _Session:
    """A Zenoh session whose callbacks feed a ``ReceiveInbox``; shared by the bus and the
    listener."""

    def __init__(self, swarm: str, config: zenoh.Config, params: NetworkParams,
                 senders: frozenset[str] | None, clock: Callable[[], float],
                 stamp_clock: Callable[[], float] | None = None) -> None:
        self.swarm = swarm
        self.stamp_clock = stamp_clock
        self.inbox = ReceiveInbox(swarm, params, senders, clock)
        try:
            self.session = zenoh.open(config)
        except zenoh.ZError as exc:
            raise ZenohOpenError(f"cannot open the zenoh session: {exc}") from None
        self._closed = False
        self._lock = threading.Lock()

    def on_sample(self, sample: zenoh.Sample) -> None:
        try:
            if sample.kind == zenoh.SampleKind.PUT:
                self._stamp(sample.attachment)
                self.inbox.accept(str(sample.key_expr), sample.payload)
        except Exception as exc:  # noqa: BLE001 (a Zenoh callback must never raise)
            self.inbox.error(DecodeError(f"unreadable sample: {reason(exc)}", TRANSPORT))

    def _stamp(self, attachment: zenoh.ZBytes | None) -> None:
        if self.stamp_clock is None or attachment is None:
            return
        raw = attachment.to_bytes()
        if len(raw) == STAMP.size and math.isfinite(sent := STAMP.unpack(raw)[0]):
            self.inbox.latency(self.stamp_clock() - sent)

    def liveliness_handler(self, peers: frozenset[str] | None,
                           alive: set[str]) -> Callable[[zenoh.Sample], None]:
        def on_token(sample: zenoh.Sample) -> None:
            try:
                parts = keys.parse_key(str(sample.key_expr))
            except ValueError:
                return
            if parts.topic != Topic.ALIVE or (peers is not None and parts.agent not in peers):
                return
            up = sample.kind == zenoh.SampleKind.PUT
            with self._lock:
                (alive.add if up else alive.discard)(parts.agent)
            self.inbox.push_event(PeerState(parts.agent, up))
        return on_token

    def check_open(self, who: str) -> None:
        if self._closed:
            raise BusClosedError(f"zenoh endpoint of {who!r} is closed")

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.session.close()


class ZenohBus:
    """One agent's ``protocol.bus.Bus`` endpoint over Zenoh (see the module docstring)."""

    def __init__(self, config: ZenohBusConfig, buffer_provider: BufferProvider | None = None,
                 *, clock: Callable[[], float] = time.monotonic,
                 stamp_clock: Callable[[], float] | None = None) -> None:
        """``clock``: monotonic time (s) for the per-sender rate limits. ``stamp_clock``: wall
        time (unix s) for send stamps and one-hop latencies (None: off)."""
        self.config = config
        self._provider = buffer_provider
        self._alive: set[str] = set()
        self._core = _Session(config.swarm, zenoh_config(config.listen, config.connect,
                                                         config.params, config.base_json5),
                              config.params, config.neighbours, clock, stamp_clock)
        self._clock_probes: deque[tuple[str, float, float, float]] = deque(maxlen=KEPT_ERRORS)
        self._probe_lock = threading.Lock()
        self._publishers: dict[str, zenoh.Publisher] = {}
        s, me, session = config.swarm, config.agent, self._core.session
        on_sample = self._core.on_sample
        for key in keys.subscriptions(s, me, config.neighbours):
            session.declare_subscriber(key, on_sample)
        session.declare_queryable(f"{keys.ROOT}/{s}/{me}/{Topic.BUFFER}/*", self._on_query)
        session.liveliness().declare_subscriber(
            keys.all_alive_key(s), self._core.liveliness_handler(config.neighbours, self._alive),
            history=True)
        self._token = session.liveliness().declare_token(keys.alive_key(s, me))

    # -- the Bus protocol -------------------------------------------------------------------

    @property
    def agent(self) -> str:
        return self.config.agent

    @property
    def stats(self) -> BusStats:
        return self._core.inbox.stats()

    def publish(self, msg: WireMessage) -> None:
        self._core.check_open(self.agent)
        kind = MESSAGES.published_kind(msg)
        if msg.sender != self.agent:
            raise ValueError(f"endpoint of {self.agent!r} cannot publish a message from "
                             f"{msg.sender!r}")
        payload = encode(msg)  # EncodeError before anything is sent
        key = keys.key_for(self.config.swarm, msg)
        publisher = self._publishers.get(key) or self._declare_publisher(key, kind)
        self._core.inbox.count("sent")
        self._core.inbox.count("bytes_sent", len(payload))
        if not publisher.matching_status.matching:
            self._core.inbox.count("undeliverable")
        stamp_clock = self._core.stamp_clock
        if stamp_clock is None:
            publisher.put(payload)
        else:
            publisher.put(payload, attachment=STAMP.pack(stamp_clock()))

    def one_hop_latencies_s(self) -> list[float]:
        """Put-to-receive times (s) of the stamped samples received (the newest
        ``KEPT_LATENCIES``); empty without a stamp clock."""
        return self._core.inbox.latencies()

    def receive(self, now: float) -> list[InboxItem]:
        """Everything queued since the last call (``now`` is unused: this is a real network)."""
        self._core.check_open(self.agent)
        return self._core.inbox.decoded(self.agent)

    def take_errors(self) -> list[DecodeError]:
        return self._core.inbox.take_errors()

    def error_kinds(self) -> dict[str, int]:
        return self._core.inbox.error_kinds()

    def close(self) -> None:
        """Undeclare everything and leave; neighbours see the token go. Idempotent."""
        self._core.close()

    # -- liveliness and resync --------------------------------------------------------------

    @property
    def alive_peers(self) -> frozenset[str]:
        """Neighbours whose liveliness token is up now."""
        with self._core._lock:
            return frozenset(self._alive)

    def wait_for_peers(self, peers: Iterable[str], timeout_s: float,
                       poll_s: float = 0.02) -> bool:
        """Wait up to ``timeout_s`` (s) until every one of ``peers`` is alive."""
        wanted = frozenset(peers)
        waiter = threading.Event()
        for _ in range(max(1, math.ceil(timeout_s / poll_s))):
            if wanted <= self.alive_peers:
                return True
            waiter.wait(poll_s)
        return wanted <= self.alive_peers

    def set_buffer_provider(self, provider: BufferProvider) -> None:
        """``provider(peer)``: the pending offers to ``peer``, then their ``ResyncFloor``;
        called from Zenoh's threads."""
        self._provider = provider

    def resync(self, upstream: str, timeout_s: float | None = None) -> int:
        """Ask ``upstream`` for its pending offers to this agent, waiting up to ``timeout_s``
        (default ``params.resync_timeout_s``); they arrive through ``receive`` like any offer,
        then the answer's ``ResyncFloor``. Returns how many offers came back."""
        self._core.check_open(self.agent)
        key = keys.buffer_key(self.config.swarm, upstream, self.agent)
        replies = self._core.session.get(
            key, consolidation=zenoh.ConsolidationMode.NONE,
            timeout=timeout_s or self.config.params.resync_timeout_s)
        payloads = [reply.ok.payload for reply in replies if reply.ok is not None]
        floor = payloads.pop() if payloads and _is_floor(payloads[-1]) else None
        return self._core.inbox.accept_answer(key, payloads, floor)  # checked against the key

    # -- clock offset probes ----------------------------------------------------------------

    def serve_clock(self, read: Callable[[], float]) -> None:
        """Answer ``<me>/clock`` with ``read()``, this agent's data clock (s); called from
        Zenoh's threads."""
        def on_query(query: zenoh.Query) -> None:
            try:
                query.reply(query.key_expr, STAMP.pack(read()))
            finally:
                query.drop()

        self._core.session.declare_queryable(keys.clock_key(self.config.swarm, self.agent),
                                             on_query)

    def probe_clock(self, peer: str, read: Callable[[], float], timeout_s: float = 1.0) -> None:
        """Ask ``peer``'s clock without waiting: ``(peer, t_sent, t_peer, t_back)``, with
        ``t_sent``/``t_back`` from ``read`` (this agent's data clock), lands in
        ``take_clock_probes`` when the reply comes."""
        self._core.check_open(self.agent)
        t_sent = read()

        def on_reply(reply: zenoh.Reply) -> None:
            t_back = read()
            if reply.ok is None:
                return
            raw = reply.ok.payload.to_bytes()
            if len(raw) != STAMP.size or not math.isfinite(t_peer := STAMP.unpack(raw)[0]):
                self._core.inbox.error(DecodeError(f"clock reply of {peer!r}: {raw[:16]!r}",
                                                   TRANSPORT))
                return
            with self._probe_lock:
                self._clock_probes.append((peer, t_sent, t_peer, t_back))

        self._core.session.get(keys.clock_key(self.config.swarm, peer), on_reply,
                               timeout=timeout_s)

    def take_clock_probes(self) -> list[tuple[str, float, float, float]]:
        with self._probe_lock:
            taken = list(self._clock_probes)
            self._clock_probes.clear()
        return taken

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            parts = keys.parse_key(str(query.key_expr))
            provider = self._provider
            if provider is not None and parts.peer in self.config.downstreams:
                for offer in provider(parts.peer):
                    query.reply(query.key_expr, encode(offer))
        except (ValueError, EncodeError) as exc:
            self._core.inbox.error(DecodeError(f"buffer query {query.key_expr}: {reason(exc)}",
                                               TRANSPORT))
        finally:
            query.drop()

    def _declare_publisher(self, key: str, kind: MessageKind) -> zenoh.Publisher:
        publisher = self._core.session.declare_publisher(
            key, congestion_control=_CONGESTION[kind.delivery], express=True)
        self._publishers[key] = publisher
        return publisher


def _is_floor(payload: zenoh.ZBytes) -> bool:
    """Whether a resync's last reply is its floor (kept back if an offer was refused)."""
    try:
        return isinstance(decode(payload.to_bytes()), ResyncFloor)
    except DecodeError:
        return False


class SwarmListener:
    """A passive peer for monitors: every agent's tracks, claims, corrections and telemetry
    health, and all liveliness."""

    def __init__(self, swarm: str, connect: Iterable[str], *, listen: Iterable[str] = (),
                 params: NetworkParams | None = None, base_json5: str | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        keys.check_swarm(swarm)
        params = params or NetworkParams()
        self.alive: set[str] = set()
        self._core = _Session(swarm, zenoh_config(listen, connect, params, base_json5), params,
                              None, clock)
        session, on_sample = self._core.session, self._core.on_sample
        session.declare_subscriber(keys.all_tracks_key(swarm), on_sample)
        session.declare_subscriber(keys.all_telemetry_key(swarm), on_sample)
        session.declare_subscriber(f"{keys.ROOT}/{swarm}/*/{Topic.CLAIMS}/*", on_sample)
        session.declare_subscriber(f"{keys.ROOT}/{swarm}/*/{Topic.CORRECTIONS}", on_sample)
        session.liveliness().declare_subscriber(
            keys.all_alive_key(swarm), self._core.liveliness_handler(None, self.alive),
            history=True)

    @property
    def stats(self) -> BusStats:
        return self._core.inbox.stats()

    def poll(self) -> list[InboxItem]:
        """Tracks, claims, corrections, telemetry health and liveliness changes since the last
        call."""
        self._core.check_open("monitor")
        return self._core.inbox.decoded(None)

    def take_errors(self) -> list[DecodeError]:
        return self._core.inbox.take_errors()

    def error_kinds(self) -> dict[str, int]:
        return self._core.inbox.error_kinds()

    def close(self) -> None:
        self._core.close()
