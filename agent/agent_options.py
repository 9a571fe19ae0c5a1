"""How an agent process is paced, started and stopped: its options, checked when made."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from agent.pose_feed import PoseFeedParams


@dataclass(frozen=True)
class AgentOptions:
    """speed: replay pace, data s per wall s (None: unpaced, for live sources).
    start_at_unix_s: wall time of data time 0 (None: the first frame starts at once).
    start_file: a launcher's barrier: once ready the agent writes ``<out_dir>/ready`` and waits
    (up to ``start_wait_s``) for this file to hold the start time (unix s) instead.
    telemetry_epoch_s: telemetry time (GPS/unix s) of data time 0.
    peer_wait_s: wall s to wait at start for the neighbours' liveliness.
    pose: how the poses of the frames are taken and judged (``agent.pose_feed``).
    max_late_s: a frame due this long ago (wall s) is skipped: an agent that fell behind
    (a restart, a stall) rejoins the present instead of replaying the past in a burst
    (``inf``: every frame is processed, however late, as when a recording is worked off).
    linger_s: wall s the agent stays on the network after its final flush.
    drain: keep stepping after the last frame until pending entries resolve.
    clock_offset_s: error of this agent's data clock (s): a replay stamps frame ``t`` as
    ``t + clock_offset_s`` (fault injection: a drone without GPS time).
    clock_sync: probe the neighbours' clocks (every ``clock_probe_s`` wall s) and correct the
    times of their messages by the estimated offset.
    join_at_s: a relief drone's agent stays off the network until this data time
    (``agent.relief_handoff.wait_to_join``).
    stats_every_s: write ``<out>/stats.jsonl`` every this many wall s (``agent.agent_stats``;
    None: never).
    roads_only: the detector looks only where the road map has roads, placed in each frame
    by its pose (``perception.road_regions``; the detector spec's ``view=roads``)."""

    speed: float | None = 1.0
    start_at_unix_s: float | None = None
    start_file: Path | None = None
    start_wait_s: float = 120.0
    telemetry_epoch_s: float = 0.0
    peer_wait_s: float = 10.0
    pose: PoseFeedParams = PoseFeedParams()
    max_late_s: float = 1.0
    linger_s: float = 0.5
    drain: bool = True
    clock_offset_s: float = 0.0
    clock_sync: bool = False
    clock_probe_s: float = 0.5
    join_at_s: float | None = None
    stats_every_s: float | None = None
    roads_only: bool = False

    def __post_init__(self) -> None:
        if self.speed is not None and not (math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"agent speed must be a positive factor, got {self.speed!r}")
        if not math.isfinite(self.clock_offset_s):
            raise ValueError(f"agent clock_offset_s must be finite, got {self.clock_offset_s!r}")
        if not (math.isfinite(self.clock_probe_s) and self.clock_probe_s > 0):
            raise ValueError(f"agent clock_probe_s must be > 0 s, got {self.clock_probe_s!r}")
        for name in ("peer_wait_s", "linger_s", "start_wait_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"agent {name} must be finite and >= 0 s, got {value!r}")
        if self.stats_every_s is not None and not (
                math.isfinite(self.stats_every_s) and self.stats_every_s > 0):
            raise ValueError(f"agent stats_every_s must be > 0 s, got {self.stats_every_s!r}")
        if not self.max_late_s >= 0:  # inf allowed, NaN not
            raise ValueError(f"agent max_late_s must be >= 0 s, got {self.max_late_s!r}")
        if self.join_at_s is not None and not math.isfinite(self.join_at_s):
            raise ValueError(f"agent join_at_s must be a finite data time, got {self.join_at_s!r}")
