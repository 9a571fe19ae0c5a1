"""A drone's own sightings in an overlap, by frame time, for pairing with an upstream's offers.

An offer sample may arrive seconds after the frame it describes (the upstream publishes once
the vehicle's ID is known, the network delays it), so each alignment keeps its own sightings
for ``history_s`` and pairs a sample with the frame nearest after its time minus the pairing
window (``near``).
"""

from __future__ import annotations

import bisect


class OwnSightings:
    def __init__(self, history_s: float) -> None:
        self._history_s = history_s
        self._times: list[float] = []  # frame times with sightings, ascending
        self._rows: dict[float, list[tuple]] = {}

    def add(self, now: float, rows: list[tuple]) -> None:
        """The sightings of the frame at ``now``; those older than ``history_s`` go."""
        if rows:
            if now not in self._rows:
                bisect.insort(self._times, now)
            self._rows.setdefault(now, []).extend(rows)
        while self._times and self._times[0] < now - self._history_s:
            del self._rows[self._times.pop(0)]

    def near(self, t: float, within_s: float) -> list[tuple]:
        """The sightings of the first frame at or after ``t - within_s``, if it lies within
        ``within_s`` of ``t``; none otherwise."""
        k = bisect.bisect_left(self._times, t - within_s)
        if k == len(self._times) or abs(self._times[k] - t) > within_s:
            return []
        return self._rows[self._times[k]]
