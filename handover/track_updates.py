"""The live view of an agent's tracks: one ``TrackUpdate`` per ``track_update_interval_s`` of
data time, each track seen this frame with the ID it shows (provisional or final). It feeds
monitors and exports; no decision reads it."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

from handover.identity import LocalTrack
from handover.messages import MAX_SPEED_MPS, TrackState, TrackUpdate


class TrackUpdates:
    def __init__(self, agent_id: str, interval_s: float) -> None:
        self._agent = agent_id
        self._interval_s = interval_s  # 0 or less: never
        self._next = -math.inf

    def due(self, now: float, tracks: Iterable[LocalTrack],
            shown_gid: Callable[[int], tuple[str | None, bool]]) -> list[TrackUpdate]:
        """The update of the tracks seen at ``now`` if one is due, else none."""
        if self._interval_s <= 0 or now < self._next:
            return []
        self._next = now + self._interval_s
        states = tuple(
            TrackState(t.local_id, gid, o.x, o.y, min(o.speed, MAX_SPEED_MPS), o.heading,
                       o.moving, provisional or None)
            for t in tracks
            if t.last_t == now and (o := t.observation) is not None
            for gid, provisional in (shown_gid(t.local_id),)
        )
        return [TrackUpdate(self._agent, now, states)]
