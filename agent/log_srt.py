"""Poses from DJI subtitle telemetry (.srt beside the video): one block per video frame.

Read per block: the start time code (video time), the date-time line (``2026-12-20
10:00:00.033`` or ``2017.06.17 11:40:10``: the drone's clock, without a zone; taken as the
common clock of a survey whose drones share one, written here as if UTC), and the telemetry of
one of two forms:

- newer (Mini 3/4, Air 2S, Mavic 3): ``[latitude: 35.18] [longitude: 33.38]
  [rel_alt: 100.0 abs_alt: 260.0] [gb_yaw: 12.3 gb_pitch: -90.0 ...]``; ``[altitude: ...]``
  where ``rel_alt`` is missing;
- older (Phantom 4, Mavic Pro): ``GPS(33.38,35.18,19) BAROMETER:100.0`` (longitude first;
  height from BAROMETER, else the third GPS value).

Height is above the take-off point. Yaw is ``gb_yaw`` (the gimbal's compass heading, deg)
where the block has it, else the course over ground since the position it was last taken
from, at least 2 m back (a nadir camera fixed to a drone flying forward), else 0. A block
without a time code, a date-time or a position is counted as bad. ``PoseLog.video_epoch_s``
is the drone's clock at video time 0.
"""

from __future__ import annotations

import calendar
import math
import re

from agent.flight_logs import PoseLog, SampleList
from handover.geodesy import geodetic_to_enu

_NUMBER = r"(-?\d+(?:\.\d+)?)"
_TIMECODE = re.compile(r"(\d+):(\d{2}):(\d{2})[,.](\d{1,3})\s*-->")
_DATETIME = re.compile(r"(\d{4})[-.](\d{2})[-.](\d{2})[ T](\d{2}):(\d{2}):(\d{2}(?:[.,]\d+)?)")
_FIELDS = {name: re.compile(rf"\b{name}\s*:\s*{_NUMBER}")
           for name in ("latitude", "longitude", "rel_alt", "altitude", "gb_yaw", "BAROMETER")}
_OLD_GPS = re.compile(rf"GPS\s*\(\s*{_NUMBER}\s*,\s*{_NUMBER}\s*,\s*{_NUMBER}\s*\)")
# The course over ground is taken over at least this far (m): consecutive blocks of a 30 fps
# video are centimetres apart, and a metre of GPS noise would turn shorter steps around.
_COURSE_BASE_M = 2.0


def _field(text: str, name: str) -> float | None:
    match = _FIELDS[name].search(text)
    return None if match is None else float(match.group(1))


def parse_block(block: str) -> tuple[float, float, float, float, float, float | None] | None:
    """(video s, clock s, lat, lon, height m, gimbal yaw deg or None) of one block, or None."""
    code, clock = _TIMECODE.search(block), _DATETIME.search(block)
    if code is None or clock is None:
        return None
    h, m, s, ms = code.groups()
    video_s = int(h) * 3600 + int(m) * 60 + int(s) + int(ms.ljust(3, "0")) * 1e-3
    year, month, day, hour, minute, second = clock.groups()
    clock_s = calendar.timegm((int(year), int(month), int(day), int(hour), int(minute), 0)) \
        + float(second.replace(",", "."))
    lat, lon = _field(block, "latitude"), _field(block, "longitude")
    height = _field(block, "rel_alt")
    if height is None:
        height = _field(block, "altitude")
    if lat is None or lon is None:
        old = _OLD_GPS.search(block)
        if old is None:
            return None
        lon, lat, gps_alt = (float(g) for g in old.groups())
        barometer = _field(block, "BAROMETER")
        height = gps_alt if barometer is None else barometer
    if height is None:
        return None
    return video_s, clock_s, lat, lon, height, _field(block, "gb_yaw")


def read_srt(path: str, origin: tuple[float, float, float]) -> PoseLog:
    try:
        with open(path, encoding="utf-8-sig", errors="replace") as f:
            text = f.read()
    except OSError as e:
        return PoseLog(path, (), bad_records=1, message_counts={type(e).__name__: 1})
    blocks = [b for b in re.split(r"\n\s*\n", text.replace("\r\n", "\n")) if b.strip()]
    out = SampleList(origin)
    bad, epoch, yaw_deg, course_from = 0, None, 0.0, None
    for block in blocks:
        parsed = parse_block(block)
        if parsed is None:
            bad += 1
            continue
        video_s, clock_s, lat, lon, height, gimbal_yaw = parsed
        x, y, _ = geodetic_to_enu(lat, lon, 0.0, origin)
        if gimbal_yaw is not None:
            yaw_deg = gimbal_yaw
        elif course_from is None:
            course_from = (x, y)
        elif math.dist((x, y), course_from) >= _COURSE_BASE_M:
            yaw_deg = math.degrees(math.atan2(x - course_from[0], y - course_from[1]))
            course_from = (x, y)
        out.add(clock_s, lat, lon, height, yaw_deg, "SRT", round(video_s * 1000))
        if epoch is None:
            epoch = clock_s - video_s
    return PoseLog(path, tuple(out.samples), bad, out.rejected, video_epoch_s=epoch,
                   message_counts={"blocks": len(blocks)})
