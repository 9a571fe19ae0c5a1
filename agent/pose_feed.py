"""The pose under each frame, from the drone's telemetry, and that telemetry's health.

``PoseFeed.pose(t)`` answers one of:
- ``PoseState.OK`` with the pose at the frame's telemetry time (``telemetry_epoch_s + t``):
  interpolated, or after a short gap the newest one (``frames_without_pose`` counts those);
- ``PoseState.BEFORE``: no pose on GPS time covers the frame yet, before the first placed frame
  (``frames_before_telemetry``); a live link with none after ``first_pose_wait_s`` wall s
  raises ``TelemetryStartError`` (a .tlog without one raises it in ``check_start``);
- ``PoseState.STALE``: the newest pose is more than ``max_pose_age_s`` of data time older than
  the frame (the telemetry stopped mid-flight). The agent then holds its tracks: the frame is
  not projected, so no observation, offer or decision comes from a pose that old, and no
  position is published; the engine still steps, answering its neighbours and moving its
  watermark on (``frames_stale_pose``).

``health(sender, t)`` is a ``TelemetryHealth`` for ``<A>/telemetry`` once per
``health_interval_s`` wall s. Without a reader every frame gets the nominal pose.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

from agent.flight_logs import is_pose_log
from agent.telemetry import TelemetryReader
from handover.camera import Pose
from handover.messages import TelemetryHealth

_FRAME_TIMES_KEPT = 50  # the frame rate is over the newest frames: a few seconds at 10 Hz
_RX_AGE_DIGITS = 3
# A link silent for more than this many pose waits is in a gap, not between two samples
# (an autopilot streaming positions at 2 Hz or more).
_SILENT_WAITS = 2


class TelemetryStartError(Exception):
    """No valid pose at the start; the message names the telemetry source and says why."""


class PoseState(Enum):
    OK = "ok"
    BEFORE = "before"
    STALE = "stale"


@dataclass(frozen=True)
class PoseFeedParams:
    """pose_wait_s: wall s to wait for telemetry covering a frame before using the last pose.
    max_pose_age_s: data s past which the newest pose is stale. first_pose_wait_s: wall s
    from the first frame within which a live link must give a pose. health_interval_s: wall
    s between two ``TelemetryHealth`` messages."""

    pose_wait_s: float = 0.25
    max_pose_age_s: float = 2.0
    first_pose_wait_s: float = 10.0
    health_interval_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("pose_wait_s", "max_pose_age_s", "first_pose_wait_s", "health_interval_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float))
                                               and math.isfinite(value) and value >= 0):
                raise ValueError(f"telemetry {name} must be a finite number >= 0 s, "
                                 f"got {value!r}")


class PoseFeed:
    """Poses for the frames of one agent (see the module doc)."""

    def __init__(self, reader: TelemetryReader | None, nominal: Pose, *,
                 telemetry_epoch_s: float = 0.0, params: PoseFeedParams = PoseFeedParams(),
                 clock: Callable[[], float], log: Callable[[str], None]) -> None:
        """``clock``: wall time (s)."""
        self.reader = reader
        self.params = params
        self._nominal = nominal
        self._epoch = telemetry_epoch_s
        self._clock = clock
        self._log = log
        self._live = reader is not None and not is_pose_log(reader.url)
        self.counts = {"frames_before_telemetry": 0, "frames_without_pose": 0,
                       "frames_stale_pose": 0, "stale_spells": 0}
        self._placed = False  # a frame has had a pose
        self._first_frame_wall: float | None = None
        self._stale = False
        self._pose_age_s: float | None = None
        self._frame_walls: deque[float] = deque(maxlen=_FRAME_TIMES_KEPT)
        self._next_health = -math.inf

    def check_start(self) -> None:
        """A recorded log: ``read_recording``."""
        if self.reader is not None and not self._live:
            read_recording(self.reader)

    def pose(self, t: float) -> tuple[PoseState, Pose | None]:
        """The pose of the frame at data time ``t`` (see the module doc)."""
        self._frame_walls.append(self._clock())
        reader = self.reader
        if reader is None:
            return PoseState.OK, self._nominal
        want = self._epoch + t
        reader.poll()
        silent_s = reader.since_last_sample_s
        in_gap = silent_s is not None and silent_s > _SILENT_WAITS * self.params.pose_wait_s
        if self._live and not in_gap:
            # Wait for the sample at or after the frame, but only on GPS time: before the
            # first SYSTEM_TIME the samples cannot be placed against the frames at all. A link
            # silent for longer is in a gap: waiting on every frame would only make it late.
            deadline = self._clock() + self.params.pose_wait_s
            while (reader.time_base == "system_time" and self._clock() < deadline
                   and (reader.latest is None or reader.latest.t < want)):
                reader.poll(timeout_s=0.005)
        on_gps = reader.time_base == "system_time" and bool(reader.samples)
        if not on_gps or (not self._placed and reader.samples[0].t > want):
            if self._placed:  # off GPS time (a reboot): the newest pose, as after a gap
                return self._held(None)
            self.counts["frames_before_telemetry"] += 1
            self._await_first_pose()
            return PoseState.BEFORE, None
        self._pose_age_s = max(0.0, want - reader.latest.t)
        if self._pose_age_s > self.params.max_pose_age_s:
            return self._went_stale(t)
        self._placed = True
        if self._stale:
            self._stale = False
            self._log(f"telemetry back at data t={t:.2f} s: handing over again")
        return self._held(reader.pose_at(want))

    def _held(self, pose: Pose | None) -> tuple[PoseState, Pose]:
        """The pose, or after a short gap the newest one (else the nominal one), counted."""
        if pose is not None:
            return PoseState.OK, pose
        self.counts["frames_without_pose"] += 1
        latest = self.reader.latest
        return PoseState.OK, latest.pose if latest is not None else self._nominal

    def _went_stale(self, t: float) -> tuple[PoseState, None]:
        self.counts["frames_stale_pose"] += 1
        if not self._stale:
            self._stale = True
            self.counts["stale_spells"] += 1
            self._log(f"telemetry stale at data t={t:.2f} s: newest pose "
                      f"{self._pose_age_s:.2f} s old (bound {self.params.max_pose_age_s:g} s); "
                      "holding tracks, no handover until it is back")
        return PoseState.STALE, None

    def _await_first_pose(self) -> None:
        """A live link gets ``first_pose_wait_s`` from the first frame to give a pose."""
        now = self._clock()
        if self._first_frame_wall is None:
            self._first_frame_wall = now
        if self._live and now - self._first_frame_wall > self.params.first_pose_wait_s:
            raise TelemetryStartError(
                f"{self.reader.url}: no valid pose on GPS time within "
                f"{self.params.first_pose_wait_s:g} s of the first frame "
                f"({why_no_pose(self.reader)})")

    # -- health -----------------------------------------------------------------------

    @property
    def frame_rate_hz(self) -> float:
        walls = self._frame_walls
        span = walls[-1] - walls[0] if len(walls) > 1 else 0.0
        return (len(walls) - 1) / span if span > 0 else 0.0

    def health(self, sender: str, t: float) -> list[TelemetryHealth]:
        """The health message due now (at most one per ``health_interval_s``), as an outbox."""
        reader, now = self.reader, self._clock()
        if reader is None or now < self._next_health:
            return []
        self._next_health = now + self.params.health_interval_s
        since = reader.since_last_sample_s
        rx_age = None if since is None else round(since, _RX_AGE_DIGITS)
        return [TelemetryHealth(sender, t, self._pose_age_s, rx_age,
                                round(self.frame_rate_hz, 3), self._stale,
                                self.counts["frames_stale_pose"], reader.bad_packets,
                                reader.unsigned_packets, reader.bad_signatures)]

    def summary(self) -> dict:
        """What the agent's summary says of its telemetry."""
        r = self.reader
        if r is None:
            return {}
        return {"bad_packets": r.bad_packets, "unsigned_packets": r.unsigned_packets,
                "bad_signatures": r.bad_signatures, "signed": r.signed,
                "rejected_samples": r.rejected_samples, "time_base": r.time_base,
                "max_pose_age_s": self.params.max_pose_age_s,
                "messages": dict(r.message_counts)}


def read_recording(reader: TelemetryReader) -> None:
    """Read a .tlog through (it is there at once); without a pose on GPS time it cannot place a
    single frame, which ``TelemetryStartError`` says, naming the file."""
    while reader.poll():
        pass
    if reader.time_base != "system_time" or not reader.samples:
        raise TelemetryStartError(f"{reader.url}: no valid pose on GPS time in the whole file "
                                  f"({why_no_pose(reader)})")


def why_no_pose(r: TelemetryReader) -> str:
    """What the reader met, for the line that says it has no pose."""
    seen = sum(r.message_counts.values())
    parts = [f"{seen} messages", f"{len(r.samples)} pose samples",
             f"{r.bad_packets} bad packets"]
    if r.signed:
        parts += [f"{r.unsigned_packets} unsigned", f"{r.bad_signatures} badly signed"]
    if r.samples and r.time_base != "system_time":
        parts.append("no SYSTEM_TIME with a GPS time")
    return ", ".join(parts)
