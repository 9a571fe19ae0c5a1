"""The live view of a run's global IDs: what each output frame showed when it was shown.

The hindsight scores give every local track the ID it had in the end, over its whole life. A
live stream shows, on each frame, the ID the engine had then: a provisional one from the
track's first frame (or from when it was guessed, ``Assignment.provisional_since``) until its
entry is decided (``Assignment.provisional``), the final one
from the decision on (``Assignment.t_decided``; a later assignment of the same track, a
flicker's new ID, from its own time), and none before a track's first assignment.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping, Sequence

from handover.records import Assignment


class ShownIds:
    """Per agent and local track, the IDs it showed and from when (data s)."""

    def __init__(self, assignments: Mapping[str, Sequence[Assignment]]) -> None:
        self._since: dict[str, dict[int, list[float]]] = {}
        self._gids: dict[str, dict[int, list[str]]] = {}
        for agent, items in assignments.items():
            since, gids = self._since.setdefault(agent, {}), self._gids.setdefault(agent, {})
            for a in items:
                times, shown = since.setdefault(a.local_id, []), gids.setdefault(a.local_id, [])
                if a.provisional is not None and not times:
                    times.append(a.t_entry if a.provisional_since is None
                                 else a.provisional_since)
                    shown.append(a.provisional)
                times.append(a.t_decided)
                shown.append(a.gid)

    def at(self, agent: str, local_id: int, t: float) -> str | None:
        """The ID track ``local_id`` of ``agent`` showed on its frame at ``t``."""
        times = self._since.get(agent, {}).get(local_id)
        if not times:
            return None
        k = bisect.bisect_right(times, t) - 1
        return self._gids[agent][local_id][k] if k >= 0 else None


def corrected_share(assignments: Mapping[str, Sequence[Assignment]],
                    gids: Mapping[str, Mapping[int, str]]) -> float:
    """Of the tracks that showed a provisional ID, the share whose final ID differs (NaN:
    none showed one)."""
    first: dict[tuple[str, int], str] = {}
    for agent, items in assignments.items():
        for a in items:
            if a.provisional is not None:
                first.setdefault((agent, a.local_id), a.provisional)
    if not first:
        return math.nan
    changed = sum(gids[agent].get(local_id) != gid for (agent, local_id), gid in first.items())
    return changed / len(first)

