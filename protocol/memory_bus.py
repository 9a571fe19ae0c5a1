"""The in-memory network: every agent's Bus endpoint in one process, on a simulated clock.

One ``InMemoryNetwork`` stands for the swarm's network; ``endpoint(agent, neighbours)`` gives
each agent its ``InMemoryBus``. The network's clock is the swarm clock, moved on by
``advance(now)``: a message published at clock time ``now`` is due at
``now + delay_s + U(0, jitter_s)`` at each receiver, where ``receive`` hands it out. Loss and
duplication apply to each copy independently. With ``reorder=False`` every sender -> receiver
link is FIFO (jitter only ever delays); with ``reorder=True`` jitter may overtake.

By default every copy is encoded at publish and decoded at receive, so the in-process run
exercises the codec exactly like the wire: the publisher gets ``EncodeError``, the receiver
counts ``decode_errors``. ``inject`` puts raw bytes on the network to test the latter.

Liveliness, as Zenoh liveliness tokens do it: when an agent comes up (``endpoint`` or
``set_alive(agent, True)``), every live endpoint that lists it as a neighbour gets
``PeerState(agent, True)``, and it gets one for each of its own live neighbours; when it goes
down (``set_alive(agent, False)`` or ``close``), they get ``PeerState(agent, False)``. PeerState
items take ``delay_s`` (no jitter, never lost). A down agent neither sends nor receives: what
it publishes and what is in flight to it are counted as undeliverable.

All randomness comes from the ``rng`` passed in, four draws per copy whatever the outcome, so
the same seed and the same calls give the same schedule.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections import Counter, deque
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

from handover.messages import InboxItem, PeerState
from protocol.bus import BusStats
from protocol.codec import decode, encode
from protocol.errors import BusClosedError, DecodeError
from protocol.keys import check_agent
from protocol.registry import MESSAGES, MessageRegistry

if TYPE_CHECKING:
    import numpy as np

    from handover.messages import WireMessage

DUE_TOLERANCE_S = 1e-9  # a delay of exactly k steps arrives on step k despite float rounding
KEPT_ERRORS = 64  # decode errors kept per endpoint for take_errors(); stats count all of them


@dataclass(frozen=True)
class LinkConditions:
    """What the simulated network does to every copy of a message.

    delay_s: fixed latency, s. jitter_s: extra latency drawn uniformly in [0, jitter_s], s.
    drop_prob: chance a copy is lost. duplicate_prob: chance a copy arrives twice (the second
    with its own jitter). reorder: whether jitter may make a later copy overtake on a link.
    """

    delay_s: float = 0.0
    jitter_s: float = 0.0
    drop_prob: float = 0.0
    duplicate_prob: float = 0.0
    reorder: bool = True

    def __post_init__(self) -> None:
        for name in ("delay_s", "jitter_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"network {name} must be finite and >= 0, got {value!r}")
        for name in ("drop_prob", "duplicate_prob"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0.0 <= value <= 1.0):
                raise ValueError(f"network {name} must be in [0, 1], got {value!r}")
        if not isinstance(self.reorder, bool):
            raise TypeError(f"network reorder must be a bool, got {self.reorder!r}")

    @property
    def random(self) -> bool:
        return self.jitter_s > 0 or self.drop_prob > 0 or self.duplicate_prob > 0


@dataclass
class _Counters:
    sent: int = 0
    delivered: int = 0
    dropped: int = 0
    duplicated: int = 0
    decode_errors: int = 0
    undeliverable: int = 0

    def snapshot(self) -> BusStats:
        return BusStats(**asdict(self))


class InMemoryNetwork:
    """The simulated network shared by the endpoints of one swarm (see the module docstring).

    ``rng`` (a ``numpy.random.Generator``) is required when jitter, loss or duplication is on.
    ``through_codec=False`` passes message objects as they are: faster, but no wire checks.
    ``registry``: the message kinds it carries (``protocol.registry``).
    """

    def __init__(
        self,
        *,
        delay_s: float = 0.0,
        jitter_s: float = 0.0,
        drop_prob: float = 0.0,
        duplicate_prob: float = 0.0,
        reorder: bool = True,
        rng: np.random.Generator | None = None,
        through_codec: bool = True,
        start_s: float = 0.0,
        registry: MessageRegistry = MESSAGES,
    ) -> None:
        self.conditions = LinkConditions(delay_s, jitter_s, drop_prob, duplicate_prob, reorder)
        if rng is None and self.conditions.random:
            raise ValueError(f"network with jitter, loss or duplication needs an rng: "
                             f"{self.conditions!r}")
        if not math.isfinite(start_s):
            raise ValueError(f"network start_s must be finite, got {start_s!r}")
        self.through_codec = through_codec
        self.registry = registry
        self._rng = rng
        self._now = float(start_s)
        self._endpoints: dict[str, InMemoryBus] = {}
        self._totals = _Counters()
        self._order = itertools.count()  # send order breaks ties between equal due times
        self._last_due: dict[tuple[str, str], float] = {}  # per link, for FIFO without reorder

    @property
    def now(self) -> float:
        """The network's clock (swarm time, s)."""
        return self._now

    @property
    def max_delay_s(self) -> float:
        """The longest a delivered copy takes (without reorder, FIFO may add queueing)."""
        return self.conditions.delay_s + self.conditions.jitter_s

    @property
    def stats(self) -> BusStats:
        """Counters summed over every endpoint this network has had."""
        return self._totals.snapshot()

    def advance(self, now: float) -> None:
        """Move the clock to ``now`` (s); it never goes back."""
        if not (math.isfinite(now) and now >= self._now):
            raise ValueError(f"network clock must move forward from {self._now!r}, got {now!r}")
        self._now = float(now)

    def endpoint(
        self, agent: str, neighbours: Iterable[str] = (), *, alive: bool = True
    ) -> InMemoryBus:
        """A new endpoint for ``agent``, receiving the broadcasts and liveliness of ``neighbours``.

        An agent has one open endpoint at a time; closing it frees the name for a restart.
        """
        check_agent(agent)
        neighbours = frozenset(neighbours)
        for peer in neighbours:
            check_agent(peer)
        if agent in neighbours:
            raise ValueError(f"agent {agent!r} cannot be its own neighbour")
        if agent in self._endpoints:
            raise ValueError(f"agent {agent!r} already has an open endpoint")
        bus = InMemoryBus(self, agent, neighbours)
        self._endpoints[agent] = bus
        if alive:
            self._come_up(bus)
        else:
            bus._alive = False
        return bus

    def set_alive(self, agent: str, alive: bool) -> None:
        """Bring an agent's endpoint up or down (liveliness and reachability); idempotent."""
        bus = self._endpoints.get(agent)
        if bus is None:
            raise ValueError(f"agent {agent!r} has no open endpoint")
        if alive and not bus._alive:
            self._come_up(bus)
        elif not alive and bus._alive:
            self._go_down(bus)

    def inject(self, receiver: str, data: bytes) -> None:
        """Deliver raw ``data`` to ``receiver`` after ``delay_s``, as if a peer had sent it."""
        bus = self._endpoints.get(receiver)
        if bus is None:
            raise ValueError(f"agent {receiver!r} has no open endpoint")
        self._push(bus, self._now + self.conditions.delay_s, bytes(data))

    # -- internals, called by InMemoryBus ---------------------------------------------------

    def _count(self, bus: InMemoryBus, name: str, n: int = 1) -> None:
        setattr(bus._counters, name, getattr(bus._counters, name) + n)
        setattr(self._totals, name, getattr(self._totals, name) + n)

    def _push(self, bus: InMemoryBus, due_s: float, item: bytes | InboxItem) -> None:
        heapq.heappush(bus._inbox, (due_s, next(self._order), item))

    def _link_due(self, sender: str, receiver: str, due_s: float) -> float:
        if self.conditions.reorder:
            return due_s
        due_s = max(due_s, self._last_due.get((sender, receiver), -math.inf))
        self._last_due[sender, receiver] = due_s
        return due_s

    def _publish(self, bus: InMemoryBus, msg: WireMessage) -> None:
        kind = self.registry.published_kind(msg)
        if msg.sender != bus.agent:
            raise ValueError(f"endpoint of {bus.agent!r} cannot publish a message from "
                             f"{msg.sender!r}")
        payload = encode(msg, self.registry) if self.through_codec else msg
        self._count(bus, "sent")
        if not bus._alive:
            self._count(bus, "undeliverable")
            return
        if kind.addressed:
            target = self._endpoints.get(msg.receiver)
            if target is None or not target._alive:
                self._count(bus, "undeliverable")
                return
            receivers = [target]
        else:
            receivers = [b for b in self._endpoints.values()
                         if b._alive and bus.agent in b.neighbours]
        for receiver in receivers:
            self._send_copy(bus, receiver, payload)

    def _send_copy(self, sender: InMemoryBus, receiver: InMemoryBus, payload: object) -> None:
        c = self.conditions
        drop_u, dup_u, jitter_u, dup_jitter_u = (
            self._rng.random(4).tolist() if self._rng is not None else (1.0, 1.0, 0.0, 0.0)
        )
        if drop_u < c.drop_prob:
            self._count(sender, "dropped")
            return
        arrivals = [jitter_u]
        if dup_u < c.duplicate_prob:
            self._count(sender, "duplicated")
            arrivals.append(dup_jitter_u)
        for u in arrivals:
            due = self._link_due(sender.agent, receiver.agent,
                                 self._now + c.delay_s + u * c.jitter_s)
            self._push(receiver, due, payload)

    def _announce(self, source: str, target: InMemoryBus, alive: bool) -> None:
        due = self._link_due(source, target.agent, self._now + self.conditions.delay_s)
        self._push(target, due, PeerState(source, alive))

    def _come_up(self, bus: InMemoryBus) -> None:
        bus._alive = True
        for other in self._endpoints.values():
            if other is bus or not other._alive:
                continue
            if bus.agent in other.neighbours:
                self._announce(bus.agent, other, True)
            if other.agent in bus.neighbours:
                self._announce(other.agent, bus, True)

    def _go_down(self, bus: InMemoryBus) -> None:
        bus._alive = False
        lost = sum(not isinstance(item, PeerState) for _, _, item in bus._inbox)
        self._count(bus, "undeliverable", lost)
        bus._inbox.clear()
        for other in self._endpoints.values():
            if other._alive and bus.agent in other.neighbours:
                self._announce(bus.agent, other, False)

    def _close(self, bus: InMemoryBus) -> None:
        if bus._alive:
            self._go_down(bus)
        del self._endpoints[bus.agent]


class InMemoryBus:
    """One agent's endpoint on an ``InMemoryNetwork`` (a ``protocol.bus.Bus``).

    Made by ``InMemoryNetwork.endpoint``. ``neighbours`` are the agents whose messages to
    every neighbour (watermarks, tracks) and liveliness this endpoint receives; messages
    addressed to it (offers, claims) arrive from anyone.
    """

    def __init__(self, network: InMemoryNetwork, agent: str, neighbours: frozenset[str]) -> None:
        self.neighbours = neighbours
        self._network = network
        self._agent = agent
        self._alive = True
        self._closed = False
        self._inbox: list[tuple[float, int, bytes | InboxItem]] = []  # heap: (due_s, order, item)
        self._counters = _Counters()
        self._errors: deque[DecodeError] = deque(maxlen=KEPT_ERRORS)
        self._kinds: Counter[str] = Counter()

    @property
    def agent(self) -> str:
        return self._agent

    @property
    def alive(self) -> bool:
        return self._alive

    @property
    def stats(self) -> BusStats:
        """This endpoint's counters: sends, losses and duplicates of what it published;
        deliveries and decode errors of what it received."""
        return self._counters.snapshot()

    def publish(self, msg: WireMessage) -> None:
        self._check_open()
        self._network._publish(self, msg)

    def receive(self, now: float) -> list[InboxItem]:
        self._check_open()
        items: list[InboxItem] = []
        while self._inbox and self._inbox[0][0] <= now + DUE_TOLERANCE_S:
            _, _, item = heapq.heappop(self._inbox)
            if isinstance(item, bytes):
                try:
                    item = decode(item, self._network.registry)
                except DecodeError as exc:
                    self._network._count(self, "decode_errors")
                    self._kinds[exc.kind] += 1
                    self._errors.append(exc)
                    continue
            if not isinstance(item, PeerState):
                self._network._count(self, "delivered")
            items.append(item)
        return items

    def take_errors(self) -> list[DecodeError]:
        taken = list(self._errors)
        self._errors.clear()
        return taken

    def error_kinds(self) -> dict[str, int]:
        return dict(self._kinds)

    def close(self) -> None:
        if not self._closed:
            self._network._close(self)
            self._closed = True

    def _check_open(self) -> None:
        if self._closed:
            raise BusClosedError(f"endpoint of {self._agent!r} is closed")
