"""Poses from an ArduPilot DataFlash log (.bin), read with pymavlink's DFReader
(``agent.mavlink_links.open_dataflash``).

Position from POS (Lat, Lng, RelHomeAlt: the EKF's, at the logging rate), else from GPS (Lat,
Lng, Alt less the first fix's: the take-off point); yaw from the latest ATT.Yaw (degrees).
Times: a message's TimeUS (microseconds since boot) moved onto UTC by the first GPS fix with a
GPS time (GWk, GMS), as pymavlink's own clock does; a log without one has no common clock.
"""

from __future__ import annotations

from collections import Counter

from agent.flight_logs import PoseLog, SampleList

# UTC of GPS week 0 (1980-01-06) and the GPS - UTC leap seconds since 2017 (pymavlink's).
_GPS_EPOCH_UNIX_S = 315_964_800
_LEAP_SECONDS = 18
_WEEK_S = 7 * 86400
_TYPES = ["GPS", "POS", "ATT"]


def gps_to_unix_s(week: int, week_ms: int) -> float:
    """UTC (unix s) of a GPS week and milliseconds into it."""
    return _GPS_EPOCH_UNIX_S + week * _WEEK_S + week_ms * 1e-3 - _LEAP_SECONDS


def read_dataflash(path: str, origin: tuple[float, float, float]) -> PoseLog:
    from agent.mavlink_links import open_dataflash

    try:
        log = open_dataflash(path)
    except Exception as e:  # noqa: BLE001 (pymavlink raises bare errors on a broken file)
        return PoseLog(path, (), bad_records=1, message_counts={type(e).__name__: 1})
    counts: Counter[str] = Counter()
    records = []  # (TimeUS, kind, message) in log order
    utc_minus_boot_s = None
    gps_home_alt = None
    have_pos = False
    while True:
        try:
            msg = log.recv_match(type=_TYPES)
        except Exception:  # noqa: BLE001 (a truncated record ends the readable log)
            counts["BAD_DATA"] += 1
            break
        if msg is None:
            break
        kind = msg.get_type()
        counts[kind] += 1
        have_pos |= kind == "POS"
        if kind == "GPS" and getattr(msg, "GWk", 0) > 0:
            if utc_minus_boot_s is None:
                utc_minus_boot_s = gps_to_unix_s(msg.GWk, msg.GMS) - msg.TimeUS * 1e-6
            if gps_home_alt is None:
                gps_home_alt = msg.Alt
        records.append((msg.TimeUS, kind, msg))
    out = SampleList(origin)
    if utc_minus_boot_s is not None:
        yaw_deg = None
        for time_us, kind, msg in records:
            if kind == "ATT":
                yaw_deg = msg.Yaw
                continue
            if yaw_deg is None or kind != ("POS" if have_pos else "GPS"):
                continue
            height = msg.RelHomeAlt if kind == "POS" else msg.Alt - gps_home_alt
            out.add(time_us * 1e-6 + utc_minus_boot_s, msg.Lat, msg.Lng, height, yaw_deg,
                    kind, time_us // 1000)
    return PoseLog(path, tuple(out.samples), counts["BAD_DATA"], out.rejected,
                   message_counts=dict(counts))
