"""How much an agent holds over time, for long runs: ``<out>/stats.jsonl``, a line every
``every_s`` wall seconds (``skyrelay agent --stats-every S``).

Each line: wall and data time; the process's resident memory (VmRSS, MB); the journal's
size on disk, its compactions and pending offers; the engine's live tracks (with an ID) and
its copies of the upstreams' offers; the largest inbox a step took in since the line before;
the bus's message and byte counters (rates are their differences between lines). A soak
(``bench.soak``) reads them: all of it must stay flat however long the run.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from agent.agent_process import AgentProcess

STATS_FILE = "stats.jsonl"


def rss_mb(status: Path = Path("/proc/self/status")) -> float | None:
    """Resident memory of this process (MB), None where /proc has none."""
    try:
        for line in status.read_text(encoding="utf-8").splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


class StatsLog:
    """Writes a line of an agent's sizes every ``every_s`` wall s (None: never)."""

    def __init__(self, path: Path, every_s: float | None, clock: Callable[[], float]) -> None:
        self._path = path
        self._every = every_s
        self._clock = clock
        self._next = -math.inf
        self._inbox_max = 0
        self.lines = 0

    def step(self, agent: AgentProcess, now: float, inbox: int) -> None:
        """After a step at data time ``now`` that took in ``inbox`` items."""
        if self._every is None:
            return
        self._inbox_max = max(self._inbox_max, inbox)
        wall = self._clock()
        if wall < self._next:
            return
        self._next = wall + self._every
        journal, engine = agent.journal, agent.engine
        record = {
            "wall": round(wall, 3), "t": now, "rss_mb": rss_mb(),
            "journal_bytes": journal.path.stat().st_size if journal.path.exists() else 0,
            "journal_compactions": journal.compactions, "pending_offers": journal.pending_count,
            "tracks": len(engine.last_seen()),
            "upstream_offers": sum(len(v.offers) for v in engine.upstreams.values()),
            "inbox_max": self._inbox_max, **asdict(agent.bus.stats)}
        self._inbox_max = 0
        with open(self._path, "a", encoding="utf-8") as f:
            f.write(json.dumps(record) + "\n")
        self.lines += 1
