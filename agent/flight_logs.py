"""Poses from what real drones record: one reader per flight-log format behind one function.

``read_pose_log(path, origin)`` reads a whole log (its format from the suffix) into a
``PoseLog``: pose samples on the log's common clock, positions through the swarm's geodetic
origin (``handover.geodesy``), altitude above the take-off point, yaw in MAVLink's sense
(rad, 0 = north, clockwise). The formats:

- ``.tlog`` (MAVLink): ``agent.telemetry`` with ``position_source="global"``; GPS time from
  SYSTEM_TIME;
- ``.bin`` (ArduPilot DataFlash, ``agent.log_dataflash``): POS (else GPS) and ATT, UTC from
  the GPS week and milliseconds;
- ``.ulg`` (PX4 ULog, ``agent.log_ulog``): vehicle_global_position and vehicle_attitude, UTC
  from vehicle_gps_position.time_utc_usec;
- ``.srt`` (DJI subtitle telemetry, ``agent.log_srt``): one block per video frame, on the
  drone's own date-time clock; ``PoseLog.video_epoch_s`` is that clock at video time 0.

``RecordedPoses(log)`` serves the samples to ``agent.pose_feed.PoseFeed`` as a telemetry
reader does. A log without a single usable pose raises ``FlightLogError`` naming the file.
"""

from __future__ import annotations

import math
import os
from collections import Counter
from dataclasses import dataclass, field

from agent.telemetry import PoseSample, ReaderParams, interpolate_pose
from handover.camera import Pose
from handover.geodesy import geodetic_to_enu

POSE_LOG_SUFFIXES = (".tlog", ".bin", ".ulg", ".srt")
_WHOLE_FLIGHT = 1_000_000  # samples kept of a .tlog: every one of the flight


class FlightLogError(Exception):
    """A flight log that cannot give poses; the message names the file and says why."""


@dataclass(frozen=True)
class PoseLog:
    """The poses of one flight log, oldest first, on its clock (see the module doc).

    ``bad_records``: records that could not be read; ``rejected_samples``: poses that were
    not valid (not airborne, non-finite) or not after the previous one. ``video_epoch_s``:
    the log's time of video time 0 where the log says it (DJI SRT), else None."""

    path: str
    samples: tuple[PoseSample, ...]
    bad_records: int = 0
    rejected_samples: int = 0
    video_epoch_s: float | None = None
    message_counts: dict[str, int] = field(default_factory=dict)


def is_pose_log(path: str) -> bool:
    """Whether ``path`` names a recorded log (read at once), not a live link."""
    return path.lower().endswith(POSE_LOG_SUFFIXES)


def read_pose_log(path: str, origin: tuple[float, float, float]) -> PoseLog:
    """The ``PoseLog`` of the log at ``path`` (see the module doc); ``FlightLogError``."""
    suffix = os.path.splitext(path)[1].lower()
    if suffix not in POSE_LOG_SUFFIXES:
        raise FlightLogError(f"{path}: not a flight log (expected a name ending in "
                             f"{', '.join(POSE_LOG_SUFFIXES)})")
    if not os.path.isfile(path):
        raise FlightLogError(f"{path}: no such flight log")
    if suffix == ".tlog":
        log = _read_tlog(path, origin)
    elif suffix == ".bin":
        from agent.log_dataflash import read_dataflash
        log = read_dataflash(path, origin)
    elif suffix == ".ulg":
        from agent.log_ulog import read_ulog
        log = read_ulog(path, origin)
    else:
        from agent.log_srt import read_srt
        log = read_srt(path, origin)
    if not log.samples:
        raise FlightLogError(f"{path}: no valid pose on a common clock in the whole log "
                             f"({log.bad_records} unreadable records, "
                             f"{log.rejected_samples} rejected poses)")
    return log


def _read_tlog(path: str, origin: tuple[float, float, float]) -> PoseLog:
    from agent.telemetry import TelemetryReader

    params = ReaderParams(history_len=_WHOLE_FLIGHT, position_source="global")
    with TelemetryReader(path, origin, params=params) as reader:
        while reader.poll():
            pass
        samples = reader.samples if reader.time_base == "system_time" else ()
        return PoseLog(path, samples, reader.bad_packets, reader.rejected_samples,
                       message_counts=dict(reader.message_counts))


class SampleList:
    """Builds a log's samples from geodetic records, counting the ones it rejects."""

    def __init__(self, origin: tuple[float, float, float]) -> None:
        self.origin = origin
        self.samples: list[PoseSample] = []
        self.rejected = 0

    def add(self, t: float, lat_deg: float, lon_deg: float, height_m: float, yaw_deg: float,
            source: str, boot_ms: int) -> None:
        """One record: time (s), position, height above take-off (m), compass yaw (deg)."""
        x, y, _ = geodetic_to_enu(lat_deg, lon_deg, 0.0, self.origin)
        yaw = math.remainder(math.radians(yaw_deg), 2.0 * math.pi)
        try:
            sample = PoseSample(t, Pose(float(x), float(y), float(height_m), yaw), source,
                                int(boot_ms))
        except (ValueError, OverflowError):  # not airborne or not finite
            self.rejected += 1
            return
        if not math.isfinite(t) or (self.samples and t <= self.samples[-1].t):
            self.rejected += 1
            return
        self.samples.append(sample)


class RecordedPoses:
    """A ``PoseLog`` served as ``agent.telemetry.TelemetryReader`` serves a read-through .tlog
    (what ``agent.pose_feed.PoseFeed`` reads)."""

    time_base = "system_time"  # every sample is on the log's common clock
    signed = False
    unsigned_packets = 0
    bad_signatures = 0
    since_last_sample_s = None

    def __init__(self, log: PoseLog, params: ReaderParams = ReaderParams()) -> None:
        self.url = log.path
        self.params = params
        self.samples = log.samples
        self.video_epoch_s = log.video_epoch_s
        self._times = [s.t for s in log.samples]
        self.bad_packets = log.bad_records
        self.rejected_samples = log.rejected_samples
        self.message_counts = Counter(log.message_counts)

    @property
    def latest(self) -> PoseSample | None:
        return self.samples[-1] if self.samples else None

    def poll(self, timeout_s: float = 0.0) -> list[PoseSample]:
        """Nothing new: the log was read whole."""
        return []

    def pose_at(self, t: float) -> Pose | None:
        return interpolate_pose(self._times, self.samples, t, self.params)

    def close(self) -> None:
        """The log was read and closed already."""
