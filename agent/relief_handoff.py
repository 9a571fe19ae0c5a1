"""Both sides of a relief (docs/relief.md): when the incoming drone's agent joins the
swarm, and when the outgoing one leaves the station to it."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING

from handover.messages import Claim, PeerState
from handover.relief import RELIEF_HANDOFF_S
from handover.topology import Swarm

if TYPE_CHECKING:
    from agent.agent_options import AgentOptions

START_POLL_S = 0.02  # how often the launcher's start file is looked for


def wait_to_join(options: AgentOptions, start_at: float | None, clock: Callable[[], float],
                 stop: threading.Event) -> float | None:
    """Hold a relief drone's agent off the network until ``options.join_at_s`` (data time
    of a paced replay): its liveliness token is what tells the station's drone to hand over.
    Returns the start time (unix s of data time 0) if it had to read it from the start file."""
    if options.join_at_s is None or options.speed is None:
        return start_at
    deadline = clock() + options.start_wait_s
    while start_at is None and options.start_file is not None and not stop.is_set() \
            and clock() < deadline:
        try:
            start_at = float(options.start_file.read_text(encoding="utf-8"))
        except (OSError, ValueError):  # not there yet
            stop.wait(START_POLL_S)
    if start_at is not None:
        stop.wait(max(0.0, start_at + options.join_at_s / options.speed - clock()))
    return start_at


class ReliefHandoff:
    """The outgoing side of a relief (docs/relief.md): once the token of a drone that
    relieves this station is seen and the drone is heard working, the gids in view then are
    to be handed to it; the agent leaves when each of them still in view was claimed by it,
    or ``RELIEF_HANDOFF_S`` data s after it was first heard."""

    def __init__(self, agent: str, swarm: Swarm) -> None:
        self._mine = {r for r, station in swarm.reliefs.items() if station == agent}
        self._reliefs = set(swarm.reliefs) - {agent}
        self.incoming: str | None = None
        self._since = math.nan
        self._to_hand: set[str] | None = None  # the gids in view when the relief came
        self._handed: set[str] = set()
        self._left: set[str] = set()  # of those, still in view at the end, not handed

    @property
    def awaited_later(self) -> set[str]:
        """Neighbours not waited for at start: relief drones come when a station must land."""
        return set(self._reliefs)

    def peer(self, state: PeerState, now: float) -> None:
        if state.alive and state.agent in self._mine and self.incoming is None:
            self.incoming = state.agent

    def heard(self, sender: str, now: float) -> None:
        """A message of the relief's own (its watermark, its tracks): it is processing frames.
        The bound runs from then: a relief's start (its resync of a jam's offers) may take
        many seconds after its token is up."""
        if sender == self.incoming and math.isnan(self._since):
            self._since = now

    def claimed(self, claim: Claim) -> None:
        if claim.sender == self.incoming:
            self._handed.add(claim.gid)

    def done(self, in_view: set[str], now: float) -> bool:
        if self.incoming is None or math.isnan(self._since):
            return False
        if self._to_hand is None:
            self._to_hand = set(in_view)
        self._left = (self._to_hand & in_view) - self._handed
        return not self._left or now - self._since >= RELIEF_HANDOFF_S

    def report(self) -> str:
        handed = len(self._to_hand & self._handed) if self._to_hand else 0
        return (f"relieved by {self.incoming}: {handed} of {len(self._to_hand or ())} vehicles "
                f"in view handed over, {len(self._left)} still in view not claimed; leaving")

