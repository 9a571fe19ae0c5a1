"""The outgoing side of a relief (docs/relief.md): when to leave the station to the drone
that relieves it."""

from __future__ import annotations

import math

from handover.messages import Claim, PeerState
from handover.relief import RELIEF_HANDOFF_S
from handover.topology import Swarm


class ReliefHandoff:
    """The outgoing side of a relief (docs/relief.md): once the token of a drone that
    relieves this station is seen, the gids in view then are to be handed to it; the agent
    leaves when each of them still in view was claimed by it, or ``RELIEF_HANDOFF_S`` data s
    after the token came."""

    def __init__(self, agent: str, swarm: Swarm) -> None:
        self._mine = {r for r, station in swarm.reliefs.items() if station == agent}
        self.incoming: str | None = None
        self._since = math.nan
        self._to_hand: set[str] | None = None  # the gids in view when the relief came
        self._handed: set[str] = set()
        self._left: set[str] = set()  # of those, still in view at the end, not handed

    @property
    def awaited_later(self) -> set[str]:
        """Neighbours not waited for at start: the drones that would relieve this one."""
        return set(self._mine)

    def peer(self, state: PeerState, now: float) -> None:
        if state.alive and state.agent in self._mine and self.incoming is None:
            self.incoming, self._since = state.agent, now

    def claimed(self, claim: Claim) -> None:
        if claim.sender == self.incoming:
            self._handed.add(claim.gid)

    def done(self, in_view: set[str], now: float) -> bool:
        if self.incoming is None:
            return False
        if self._to_hand is None:
            self._to_hand = set(in_view)
        self._left = (self._to_hand & in_view) - self._handed
        return not self._left or now - self._since >= RELIEF_HANDOFF_S

    def report(self) -> str:
        handed = len(self._to_hand & self._handed) if self._to_hand else 0
        return (f"relieved by {self.incoming}: {handed} of {len(self._to_hand or ())} vehicles "
                f"in view handed over, {len(self._left)} still in view not claimed; leaving")

