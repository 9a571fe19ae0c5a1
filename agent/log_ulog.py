"""Poses from a PX4 ULog (.ulg), read with pyulog.

Position from vehicle_global_position (lat, lon in degrees; alt AMSL less home_position.alt,
else less the first record's: the take-off point); yaw from the nearest earlier
vehicle_attitude quaternion (NED, Hamilton w, x, y, z). Times: timestamps are microseconds
since boot, moved onto UTC by the first vehicle_gps_position (or sensor_gps) record with a
time_utc_usec; a log without one has no common clock.
"""

from __future__ import annotations

import bisect
import math

from agent.flight_logs import PoseLog, SampleList

_TOPICS = ["vehicle_global_position", "vehicle_attitude", "vehicle_gps_position", "sensor_gps",
           "home_position"]


def quaternion_yaw_deg(w: float, x: float, y: float, z: float) -> float:
    """Compass yaw (deg) of a NED attitude quaternion."""
    return math.degrees(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def read_ulog(path: str, origin: tuple[float, float, float]) -> PoseLog:
    from pyulog import ULog

    try:
        ulog = ULog(path, _TOPICS)
    except Exception as e:  # noqa: BLE001 (pyulog raises bare errors on a broken file)
        return PoseLog(path, (), bad_records=1, message_counts={type(e).__name__: 1})
    topics = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    counts = {name: len(data["timestamp"]) for name, data in topics.items()}
    offset_s = _utc_minus_boot_s(topics)
    position, attitude = topics.get("vehicle_global_position"), topics.get("vehicle_attitude")
    out = SampleList(origin)
    if offset_s is None or position is None or attitude is None:
        return PoseLog(path, (), message_counts=counts)
    home = topics.get("home_position")
    home_alt = float(home["alt"][0]) if home is not None else float(position["alt"][0])
    att_times = attitude["timestamp"].tolist()
    yaws = [quaternion_yaw_deg(*(float(attitude[f"q[{k}]"][i]) for k in range(4)))
            for i in range(len(att_times))]
    for i, stamp in enumerate(position["timestamp"].tolist()):
        j = bisect.bisect_right(att_times, stamp) - 1
        if j < 0:
            continue
        out.add(stamp * 1e-6 + offset_s, float(position["lat"][i]), float(position["lon"][i]),
                float(position["alt"][i]) - home_alt, yaws[j], "vehicle_global_position",
                stamp // 1000)
    return PoseLog(path, tuple(out.samples), rejected_samples=out.rejected,
                   message_counts=counts)


def _utc_minus_boot_s(topics: dict) -> float | None:
    for name in ("vehicle_gps_position", "sensor_gps"):
        gps = topics.get(name)
        if gps is None or "time_utc_usec" not in gps:
            continue
        for stamp, utc in zip(gps["timestamp"].tolist(), gps["time_utc_usec"].tolist()):
            if utc > 0:  # 0 until the receiver has a time
                return (utc - stamp) * 1e-6
    return None
