"""The entries an engine has yet to decide, and the order it may decide them in.

An entry waits in a group keyed ``(horizon, joint window, stage)``: stage 1 at its joint
window's end plus ``first_wait_s``; an entry left without a candidate there waits at stage 2
for a later, speed-dependent horizon. Groups are decided in horizon order, each zone apart
(an entry only ever takes an offer of its own zone, and two neighbours each waiting for the
other's watermark, one per direction, would otherwise hold each other up until
``longest_wait_s``), once every upstream the group asked is complete up to its horizon, or
``longest_wait_s`` has passed (the upstreams give up what is missing), or on ``force``. A
zone's later groups wait behind its first that may not be decided.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping

from handover.offers import UpstreamView
from handover.params import HandoverParams
from handover.pending_entry import PendingEntry

GroupKey = tuple[float, int, int]  # horizon, joint window, stage


class EntryQueue:
    def __init__(self, params: HandoverParams) -> None:
        self._params = params
        self._groups: dict[GroupKey, list[PendingEntry]] = {}

    def first(self, entry: PendingEntry) -> None:
        """Queue an entry for its first decision, at the horizon of its joint window."""
        window = math.floor(entry.t / self._params.joint_window_s)
        horizon = (window + 1) * self._params.joint_window_s + self._params.first_wait_s
        self._groups.setdefault((horizon, window, 1), []).append(entry)

    def hold(self, entries: list[PendingEntry], window: int,
             later: Callable[[PendingEntry], float | None]) -> list[PendingEntry]:
        """Of a first-stage group's ``entries``, queue each that ``later`` gives a later
        horizon for again, at the first stage of that horizon; the others, to decide now."""
        now = []
        for entry in entries:
            if (horizon := later(entry)) is None:
                now.append(entry)
            else:
                self._groups.setdefault((horizon, window, 1), []).append(entry)
        return now

    def second(self, entry: PendingEntry, horizon: float, window: int) -> None:
        """Queue an entry that found no candidate at its first horizon for ``horizon``."""
        self._groups.setdefault((horizon, window, 2), []).append(entry)

    def waiting(self) -> dict[int, PendingEntry]:
        """Every queued entry, by local track ID."""
        return {e.local_id: e for group in self._groups.values() for e in group}

    def ready(self, upstreams: Mapping[str, UpstreamView], now: float, force: bool
              ) -> Iterator[tuple[GroupKey, list[PendingEntry], list[UpstreamView]]]:
        """The groups (one zone's part of each) that may be decided now, in horizon order,
        with the upstream views they asked, taken out of the queue. Decide each before
        asking for the next: a decision may queue a stage-2 entry at a later horizon (seen
        at the next step, as the groups to visit are listed first)."""
        p = self._params
        waiting: set[str | None] = set()  # zones whose earlier group still waits
        for key in sorted(self._groups):
            horizon, window, _ = key
            if not force and now < (window + 1) * p.joint_window_s + p.entry_settle_s:
                break
            by_zone: dict[str | None, list[PendingEntry]] = {}
            for entry in self._groups.pop(key):
                by_zone.setdefault(entry.zone, []).append(entry)
            for zone, entries in by_zone.items():
                views = [upstreams[u] for u in sorted({u for e in entries for u in e.upstreams})]
                if not force and not self._allowed(zone, views, horizon, now, waiting):
                    self._groups.setdefault(key, []).extend(entries)
                    continue
                yield key, entries, views

    def _allowed(self, zone: str | None, views: list[UpstreamView], horizon: float,
                 now: float, waiting: set[str | None]) -> bool:
        """Whether a zone's group at ``horizon`` may be decided now; a group that must wait
        marks its zone ``waiting``, so that zone's later groups wait too (horizon order)."""
        if zone in waiting:
            return False
        if all(view.complete_until(horizon) for view in views):
            return True
        if now >= horizon + self._params.longest_wait_s:
            for view in views:
                view.give_up_missing()
            return True
        waiting.add(zone)
        return False
