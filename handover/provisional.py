"""Provisional IDs: the global ID a new track shows from its first frame until its entry is
decided, and the corrections where the decision gave another.

A track that enters from an upstream overlap waits for its decision (``handover.engine``);
meanwhile it shows the best candidate known on its first frame: the cheapest offer the joint
assignment could take (under ``new_id_cost``; in fifo and paper mode any that passes the
gates) that no other waiting track shows, or else the ID it would be minted. It is a view of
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
        self._corrections: list[Correction] = []

    def guess(self, entries: Sequence[Entry], pool: CandidatePool, now: float, roads: RoadMap,
              minted: Callable[[int], str], shift: OfferShift | None = None) -> None:
        """Give each new entry (as matching sees it) its provisional ID, from the samples up to
        ``now`` (moved through ``shift``, the ground alignment as last learnt); entries in time
        order, each skipping the IDs already shown."""
        if not entries:
            return
        costs = pair_costs(entries, pool, self._params, now, roads, shift=shift)
        # A joint decision never takes a candidate dearer than a new ID.
        worst = self._params.new_id_cost if self._params.strategy.joint else math.inf
        in_use = set(self._shown.values())
        order = sorted(range(len(entries)), key=lambda i: (entries[i].t, entries[i].local_id))
        for i in order:
            row = costs[i]
            gid = minted(entries[i].local_id)
            for column in np.argsort(row, kind="stable").tolist():
                if not row[column] < worst:
                    break
                candidate = pool[column].offer.gid
                if candidate not in in_use:
                    gid = candidate
                    break
            self._shown[entries[i].local_id] = gid
            in_use.add(gid)

    def follow(self, local_id: int, leader: int) -> None:
        """A new track continues ``leader``, whose entry still waits: it shows what that shows."""
        if (gid := self._shown.get(leader)) is not None:
            self._shown[local_id] = gid

    def shown(self, local_id: int) -> str | None:
        return self._shown.get(local_id)

    def decided(self, local_id: int, gid: str, t_entry: float, now: float) -> str | None:
        """Track ``local_id`` got its final ``gid`` at ``now``: return the provisional ID it
        showed (None: it showed none); one other than ``gid`` becomes a correction."""
        provisional = self._shown.pop(local_id, None)
        if provisional is not None and provisional != gid:
            self._corrections.append(Correction(self._agent, now, local_id, provisional, gid,
                                                min(t_entry, now)))
        return provisional

    def forget(self, local_id: int) -> None:
        self._shown.pop(local_id, None)

    def take_corrections(self) -> list[Correction]:
        taken, self._corrections = self._corrections, []
        return taken
