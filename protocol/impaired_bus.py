"""A Bus that duplicates and reorders what it publishes: fault injection on a real transport.

    bus = ImpairedBus(ZenohBus(config), Impairment(duplicate_prob=0.1, reorder_prob=0.1), rng)

Each published message is sent twice with ``duplicate_prob``; with ``reorder_prob`` it is held
back and sent after the next message published (so a watermark may overtake the offer it
covers, or an offer the one numbered before it). What is still held goes out at ``flush`` and
``close``. Everything else is the wrapped bus's. Delay and loss are the network's (a proxy,
``protocol.memory_bus``); this only does what a TCP link never does by itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

    from handover.messages import WireMessage


@dataclass(frozen=True)
class Impairment:
    duplicate_prob: float = 0.0
    reorder_prob: float = 0.0

    def __post_init__(self) -> None:
        for name in ("duplicate_prob", "reorder_prob"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not (
                    math.isfinite(value) and 0.0 <= value <= 1.0):
                raise ValueError(f"impairment {name} must be in [0, 1], got {value!r}")

    @classmethod
    def parse(cls, text: str) -> Impairment:
        """``"dup=0.1,reorder=0.2"`` (either may be left out)."""
        names = {"dup": "duplicate_prob", "reorder": "reorder_prob"}
        values: dict[str, float] = {}
        for part in filter(None, (p.strip() for p in text.split(","))):
            name, sep, value = part.partition("=")
            if not sep or name.strip() not in names:
                raise ValueError(f"impairment {part!r}: expected dup=P or reorder=P")
            try:
                values[names[name.strip()]] = float(value)
            except ValueError:
                raise ValueError(f"impairment {part!r}: {value!r} is not a number") from None
        return cls(**values)


class ImpairedBus:
    def __init__(self, bus: Any, impairment: Impairment, rng: np.random.Generator) -> None:
        self._bus = bus
        self.impairment = impairment
        self._rng = rng
        self._held: list[WireMessage] = []
        self.duplicated = 0
        self.reordered = 0

    def publish(self, msg: WireMessage) -> None:
        held, self._held = self._held, []
        if self._rng.random() < self.impairment.reorder_prob:
            self._held.append(msg)  # goes out after the next one
            self.reordered += 1
        else:
            self._send(msg)
        for late in held:
            self._send(late)

    def _send(self, msg: WireMessage) -> None:
        self._bus.publish(msg)
        if self._rng.random() < self.impairment.duplicate_prob:
            self._bus.publish(msg)
            self.duplicated += 1

    def flush(self) -> None:
        held, self._held = self._held, []
        for msg in held:
            self._send(msg)

    def close(self) -> None:
        self.flush()
        self._bus.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._bus, name)
