"""Provisional IDs: the global ID a new track shows from its first frame until its entry is
decided, and the corrections where the decision gave another.

A track that enters from an upstream overlap waits for its decision (``handover.engine``);
meanwhile it shows the best candidate known on its first frame: the cheapest offer the joint
assignment could take (under ``new_id_cost``; in fifo and paper mode any that passes the
gates) that no other waiting track shows, or else the ID it would be minted. An entry with no
candidate on its first frame shows nothing for up to ``provisional_wait_s``, guessed again each
frame: most such entries are vehicles both drones first saw at once (already in the overlap
when the drones started), whose offer comes a frame or two later, once the upstream knows the
vehicle's motion and the message has crossed the network; a new ID shown at once would be
corrected to it. It is a view of
the engine's state and never an input: no offer, claim or decision reads it, so the final IDs
are those of a run without it. In the in-process run it depends on data time only; in a
fleet, on which offers had arrived by the entry's first frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from handover.matching import CandidatePool, Entry, pair_costs
from handover.messages import Correction
from handover.params import HandoverParams
from handover.road_network import RoadMap

if TYPE_CHECKING:
    from handover.ground_alignment import OfferShift


class ProvisionalIds:
    """The provisional IDs of one engine's waiting tracks, and the corrections to publish."""

    def __init__(self, agent_id: str, params: HandoverParams) -> None:
        self._agent = agent_id
        self._params = params
        self._shown: dict[int, str] = {}  # local ID -> the provisional ID it shows
        self._since: dict[int, float] = {}  # local ID -> from when (data s) it shows it
        self._following: dict[int, int] = {}  # follower -> leader still without a guess
        self._corrections: list[Correction] = []

    def guess(self, entries: Sequence[Entry], pool: CandidatePool, now: float, roads: RoadMap,
              minted: Callable[[int], str], shift: OfferShift | None = None,
              expecting: Sequence[bool] = ()) -> list[int]:
        """Give each new entry (as matching sees it) its provisional ID, from the samples up to
        ``now`` (moved through ``shift``, the ground alignment as last learnt); entries in time
        order, each skipping the IDs already shown. ``expecting[i]``: entry ``i`` may still
        wait for an offer; without a candidate it then shows nothing yet. Returns the local
        IDs left without a guess."""
        if not entries:
            return []
        costs = pair_costs(entries, pool, self._params, now, roads, shift=shift)
        # A joint decision never takes a candidate dearer than a new ID.
        worst = self._params.new_id_cost if self._params.strategy.joint else math.inf
        in_use = set(self._shown.values())
        order = sorted(range(len(entries)), key=lambda i: (entries[i].t, entries[i].local_id))
        unguessed: list[int] = []
        for i in order:
            row = costs[i]
            gid = None
            for column in np.argsort(row, kind="stable").tolist():
                if not row[column] < worst:
                    break
                candidate = pool[column].offer.gid
                if candidate not in in_use:
                    gid = candidate
                    break
            local_id = entries[i].local_id
            if gid is None and i < len(expecting) and expecting[i]:
                unguessed.append(local_id)
                continue
            self._show(local_id, gid or minted(local_id), now)
            in_use.add(self._shown[local_id])
        return unguessed

    def _show(self, local_id: int, gid: str, now: float) -> None:
        self._shown[local_id] = gid
        self._since[local_id] = now
        for follower in [f for f, leader in self._following.items() if leader == local_id]:
            del self._following[follower]
            self._show(follower, gid, now)

    def follow(self, local_id: int, leader: int) -> None:
        """A new track continues ``leader``, whose entry still waits: it shows what that shows."""
        if (gid := self._shown.get(leader)) is not None:
            self._show(local_id, gid, self._since[leader])
        else:  # its leader's guess waits for an offer: it shows the same when it comes
            self._following[local_id] = self._following.get(leader, leader)

    def shown(self, local_id: int) -> str | None:
        return self._shown.get(local_id)

    def decided(self, local_id: int, gid: str, t_entry: float, now: float
                ) -> tuple[str | None, float | None]:
        """Track ``local_id`` got its final ``gid`` at ``now``: return the provisional ID it
        showed and from when (None: it showed none); one other than ``gid`` becomes a
        correction."""
        self._following.pop(local_id, None)
        since = self._since.pop(local_id, None)
        provisional = self._shown.pop(local_id, None)
        if provisional is not None and provisional != gid:
            self._corrections.append(Correction(self._agent, now, local_id, provisional, gid,
                                                min(t_entry, now)))
        return provisional, since

    def forget(self, local_id: int) -> None:
        self._shown.pop(local_id, None)
        self._since.pop(local_id, None)
        self._following.pop(local_id, None)

    def take_corrections(self) -> list[Correction]:
        taken, self._corrections = self._corrections, []
        return taken
