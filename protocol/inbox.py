"""The receiving side of a real transport: what its threads hand to the agent loop.

    inbox = ReceiveInbox("corridor", params, senders={"uav1", "uav3"}, clock=time.monotonic)
    inbox.accept(key, payload)           # transport thread: admit, size-check, queue
    inbox.push_event(PeerState("uav1", True))
    items = inbox.decoded("uav2")        # loop thread: decode and check each payload

``accept`` runs the cheap checks before anything is copied or decoded: the sender's token
buckets of messages and bytes (``protocol.rate_limit``; excess counted in ``rate_limited``), and
``max_payload_bytes`` (a decode error of kind ``oversized``, whatever the buckets said: a
payload too large for the byte bucket is still reported as too large, and still spends the
sender's budget), then the queue's capacity (``dropped``). ``decoded``
decodes in the caller's thread and checks each message against its key
(``checked_message``); a failure is counted in ``decode_errors``, kept for ``take_errors``
and dropped. So every payload offered to ``accept`` ends in exactly one of ``delivered``,
``decode_errors``, ``rate_limited`` and ``dropped``. Thread-safe; no I/O of its own.
"""

from __future__ import annotations

import threading
from collections import Counter, deque
from collections.abc import Callable, Sized
from dataclasses import fields

from handover.messages import InboxItem, PeerState, ResyncFloor, WireMessage
from protocol import keys
from protocol.bus import BusStats
from protocol.codec import decode
from protocol.errors import OVERSIZED, WRONG_KEY, DecodeError
from protocol.network import NetworkParams
from protocol.rate_limit import SenderLimits
from protocol.registry import MESSAGES, MessageRegistry

KEPT_ERRORS = 64  # decode errors kept for take_errors(); stats count all of them
KEPT_LATENCIES = 100_000  # one-hop latencies kept (the newest); a run's worth at 10 Hz


def checked_message(swarm: str, key: str, payload: bytes, receiver: str | None,
                    registry: MessageRegistry = MESSAGES) -> WireMessage | ResyncFloor:
    """The message in ``payload`` if its key agrees with it: same swarm, the sender's own key,
    a topic of its kind and, for a kind sent to its receiver alone, ``receiver`` (when given)
    as the peer."""
    msg = decode(payload, registry)
    try:
        parts = keys.parse_key(key, registry)
    except ValueError as exc:
        raise DecodeError(str(exc), WRONG_KEY) from None
    kind = registry.kind_of(msg)  # decode gives only registered kinds
    topics = kind.topics
    if parts.swarm != swarm or parts.agent != msg.sender or parts.topic not in topics:
        raise DecodeError(f"{type(msg).__name__} from {msg.sender!r} on key {key!r}: the key "
                          f"must be {swarm}/{msg.sender}/{' or '.join(topics)}", WRONG_KEY)
    if kind.addressed and (
            parts.peer != msg.receiver or receiver is not None and msg.receiver != receiver):
        raise DecodeError(f"{type(msg).__name__} to {msg.receiver!r} on key {key!r}",
                          WRONG_KEY)
    return msg


def sender_of(key: str) -> str:
    """The agent segment of ``skyrelay/<swarm>/<agent>/...`` ("" when there is none)."""
    parts = key.split("/", 3)
    return parts[2] if len(parts) == 4 else ""


class ReceiveInbox:
    """``(key, payload)`` pairs and local events, bounded, between a transport and the loop.

    ``senders``: the neighbours, each with its own token bucket (None: learn names, for a
    monitor). ``clock``: monotonic time (s) for the buckets. ``payload`` may be any sized
    object with ``to_bytes()`` (a Zenoh ZBytes) or bytes: it is copied only once admitted.
    """

    def __init__(self, swarm: str, params: NetworkParams, senders: frozenset[str] | None,
                 clock: Callable[[], float]) -> None:
        self.swarm = swarm
        self._capacity = params.inbox_capacity
        self._max_payload = params.max_payload_bytes
        self._limits = SenderLimits(params.sender_rate_msgs_per_s, params.sender_burst_msgs,
                                    senders, bytes_per_s=params.sender_rate_bytes_per_s,
                                    burst_bytes=params.sender_burst_bytes)
        self._clock = clock
        self._lock = threading.Lock()
        self._items: deque[tuple[str, bytes] | PeerState] = deque()
        self._payloads = 0
        self.counters = dict.fromkeys((f.name for f in fields(BusStats)), 0)
        self.errors: deque[DecodeError] = deque(maxlen=KEPT_ERRORS)
        self.kinds: Counter[str] = Counter()  # every decode error, by DecodeError.kind
        self._latencies: deque[float] = deque(maxlen=KEPT_LATENCIES)

    def accept(self, key: str, payload: Sized, asked: bool = False) -> bool:
        """Queue one received payload, if its sender's budget, its size and the room allow;
        whether it was queued. ``asked``: a reply to this endpoint's own query, which its
        sender's budget does not hold back (it did not choose to send it)."""
        size = len(payload)
        with self._lock:
            self.counters["bytes_received"] += size  # good or bad, admitted or not
            admitted = self._limits.admit(sender_of(key), self._clock(), size) or asked
            if size > self._max_payload:  # refused before any copy, named for what it is
                self._error(DecodeError(f"payload on {key} is {size} bytes, over "
                                        f"max_payload_bytes={self._max_payload}", OVERSIZED))
                return False
            if not admitted:
                self.counters["rate_limited"] += 1
                return False
            if self._payloads >= self._capacity:
                self.counters["dropped"] += 1
                return False
            self._payloads += 1
        data = payload if isinstance(payload, bytes) else payload.to_bytes()  # type: ignore
        with self._lock:
            self._items.append((key, data))
        return True

    def accept_answer(self, key: str, offers: list[Sized], floor: Sized | None) -> int:
        """A resync's answer (``offers``, then its ``floor``), asked for by this endpoint;
        how many offers were queued. The floor tells the engine which offers it need not wait
        for, so it is queued only if every offer was: an offer refused (too large, no room;
        counted there) is then waited for, not silently given up."""
        queued = sum(self.accept(key, payload, asked=True) for payload in offers)
        if floor is not None and queued == len(offers):
            self.accept(key, floor, asked=True)
        return queued

    def push_event(self, event: PeerState) -> None:
        with self._lock:
            self._items.append(event)  # liveliness changes are rare and never dropped

    def error(self, exc: DecodeError) -> None:
        with self._lock:
            self._error(exc)

    def _error(self, exc: DecodeError) -> None:
        self.counters["decode_errors"] += 1
        self.kinds[exc.kind] += 1
        self.errors.append(exc)

    def count(self, name: str, n: int = 1) -> None:
        with self._lock:
            self.counters[name] += n

    def latency(self, seconds: float) -> None:
        with self._lock:
            self._latencies.append(seconds)

    def latencies(self) -> list[float]:
        with self._lock:
            return list(self._latencies)

    def decoded(self, receiver: str | None) -> list[InboxItem]:
        """Everything queued, oldest first: events as they are, payloads decoded and checked
        against their key and ``receiver`` (None: any receiver)."""
        with self._lock:
            queued = list(self._items)
            self._items.clear()
            self._payloads = 0
        items: list[InboxItem] = []
        delivered = 0
        for item in queued:
            if isinstance(item, PeerState):
                items.append(item)
                continue
            key, payload = item
            try:
                items.append(checked_message(self.swarm, key, payload, receiver))
            except DecodeError as exc:
                self.error(exc)
                continue
            delivered += 1
        with self._lock:
            self.counters["delivered"] += delivered
        return items

    def take_errors(self) -> list[DecodeError]:
        with self._lock:
            taken = list(self.errors)
            self.errors.clear()
        return taken

    def stats(self) -> BusStats:
        with self._lock:
            return BusStats(**self.counters)

    def error_kinds(self) -> dict[str, int]:
        """Every decode error so far, counted by kind (``protocol.errors``)."""
        with self._lock:
            return dict(self.kinds)
