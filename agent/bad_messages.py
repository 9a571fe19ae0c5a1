"""How an agent reports the bad messages its bus dropped, without flooding its log.

    report = BadMessageReport(log, clock)
    report.poll(bus)          # each loop step: the first few one by one, then summaries
    report.close(bus)         # the last summary, if anything is left unsaid

The first ``first_lines`` decode errors are logged one line each, with their reason. After
them, every ``every_s`` wall seconds in which anything more was dropped, one line sums up
that interval per kind (``protocol.errors``: not msgpack, oversized, bad field, wrong key,
...) and counts the payloads the bus refused undecoded (over their sender's rate, or a full
queue), with the totals since the start. The counts come from the bus's own counters, which
count every payload, not from the few errors it keeps.
"""

from __future__ import annotations

from collections.abc import Callable

from protocol.errors import reason

FIRST_LINES = 20
EVERY_S = 10.0
REFUSED = ("rate_limited", "dropped")  # BusStats counters of payloads refused undecoded


class BadMessageReport:
    def __init__(self, log: Callable[[str], None], clock: Callable[[], float],
                 first_lines: int = FIRST_LINES, every_s: float = EVERY_S) -> None:
        self._log, self._clock = log, clock
        self.first_lines, self.every_s = first_lines, every_s
        self.logged = 0
        self._said: dict[str, int] = {}  # counts as of the last summary
        self._next = clock() + every_s

    def poll(self, bus) -> None:
        for exc in bus.take_errors():
            if self.logged < self.first_lines:
                self._log(f"dropped a bad message ({exc.kind}): {reason(exc)}")
                self.logged += 1
        now = self._clock()
        if now >= self._next:
            self._summarise(bus)
            self._next = now + self.every_s

    def close(self, bus) -> None:
        for exc in bus.take_errors():  # the last ones are in the totals below
            if self.logged < self.first_lines:
                self._log(f"dropped a bad message ({exc.kind}): {reason(exc)}")
                self.logged += 1
        self._summarise(bus)

    def counts(self, bus) -> dict[str, int]:
        """Every payload dropped so far: decode errors by kind, then the refused ones."""
        stats = bus.stats
        counts = dict(sorted(bus.error_kinds().items()))
        for name in REFUSED:
            if getattr(stats, name):
                counts[name.replace("_", "-")] = getattr(stats, name)
        return counts

    def _summarise(self, bus) -> None:
        counts = self.counts(bus)
        new = {k: v - self._said.get(k, 0) for k, v in counts.items() if v > self._said.get(k, 0)}
        total = sum(counts.values())
        if new and total > self.logged:  # something the one-by-one lines did not say
            parts = ", ".join(f"{n} {k}" for k, n in new.items())
            self._log(f"bad messages since the last summary: {parts}; {total} dropped in all, "
                      f"{self.logged} logged one by one")
        self._said = counts
