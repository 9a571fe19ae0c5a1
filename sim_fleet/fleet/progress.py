"""Progress lines for the fleet's long phases (rendering, detecting, drawing the dashboard).

    counter = FrameProgress(say, "the in-process reference", total=3 * 400)
    counter.add()            # from any thread, once per frame done
    counter.done()           # the closing line

A line at most every ``every_s`` wall seconds, so a phase of a minute or more is never silent
and a fast one prints only its closing line.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

EVERY_S = 10.0


class FrameProgress:
    def __init__(self, say: Callable[[str], None], what: str, total: int,
                 every_s: float = EVERY_S, clock: Callable[[], float] = time.monotonic) -> None:
        self._say, self._what, self._total = say, what, total
        self._every_s, self._clock = every_s, clock
        self._lock = threading.Lock()
        self._count = 0
        self._start = clock()
        self._next = self._start + every_s

    def add(self, n: int = 1) -> None:
        with self._lock:
            self._count += n
            now = self._clock()
            if now < self._next:
                return
            self._next = now + self._every_s
            count, elapsed = self._count, now - self._start
        self._say(f"{self._what}: {count}/{self._total} frames, {elapsed:.0f} s")

    def done(self) -> None:
        self._say(f"{self._what}: {self._count} frames in {self._clock() - self._start:.0f} s")
