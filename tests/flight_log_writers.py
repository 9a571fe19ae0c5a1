"""Small flight logs of each format, written from known poses for the readers' tests.

A record is ``(utc_s, lat_deg, lon_deg, height_m, yaw_deg)``: the pose a reader must give back
(height above the take-off point at ``HOME_AMSL_M``). Each writer follows its format's
published layout, not the reader's code: DataFlash (ArduPilot's FMT-described messages),
ULog (PX4's definitions and data sections), DJI SRT (a Mini 3's subtitle blocks) and the
.tlog through the simulator's MAVLink emitter.
"""

from __future__ import annotations

import math
import struct
import time

HOME_AMSL_M = 160.0
_BOOT_S = 30.0  # the autopilot booted this long before the first record

# -- ArduPilot DataFlash ---------------------------------------------------------------------

_DF_HEAD = b"\xa3\x95"
_DF_FMT = 128


def _df_format(msg_type: int, name: str, fmt: str, columns: str, struct_fmt: str) -> bytes:
    length = 3 + struct.calcsize("<" + struct_fmt)
    return _DF_HEAD + bytes([_DF_FMT]) + struct.pack(
        "<BB4s16s64s", msg_type, length, name.encode(), fmt.encode(), columns.encode())


def write_dataflash(path, records, *, with_pos: bool = True, with_gps_time: bool = True) -> None:
    """GPS (5 Hz), POS and ATT per record; ``Lat``/``Lng`` as 1e-7 degrees (format ``L``)."""
    gps_epoch, leap = 315_964_800, 18
    out = [_df_format(129, "GPS", "QBIHLLf", "TimeUS,Status,GMS,GWk,Lat,Lng,Alt", "QBIHiif"),
           _df_format(130, "POS", "QLLff", "TimeUS,Lat,Lng,Alt,RelHomeAlt", "Qiiff"),
           _df_format(131, "ATT", "Qfff", "TimeUS,Roll,Pitch,Yaw", "Qfff")]
    t0 = records[0][0]
    for utc, lat, lon, height, yaw in records:
        us = round((utc - t0 + _BOOT_S) * 1e6)
        gps_s = utc - gps_epoch + leap
        week, week_ms = int(gps_s // 604800), round((gps_s % 604800) * 1000)
        if not with_gps_time:
            week, week_ms = 0, 0
        lat7, lon7 = round(lat * 1e7), round(lon * 1e7)
        out.append(_DF_HEAD + bytes([131]) + struct.pack("<Qfff", us, 0.0, 0.0, yaw))
        out.append(_DF_HEAD + bytes([129]) + struct.pack(
            "<QBIHiif", us, 3, week_ms, week, lat7, lon7, HOME_AMSL_M + height))
        if with_pos:
            out.append(_DF_HEAD + bytes([130]) + struct.pack(
                "<Qiiff", us, lat7, lon7, HOME_AMSL_M + height, height))
    with open(path, "wb") as f:
        f.write(b"".join(out))


# -- PX4 ULog --------------------------------------------------------------------------------

_ULOG_MAGIC = b"ULog\x01\x12\x35"


def _ulog_msg(kind: bytes, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), kind[0]) + payload


def _quaternion(yaw_deg: float) -> tuple[float, float, float, float]:
    half = math.radians(yaw_deg) / 2.0
    return math.cos(half), 0.0, 0.0, math.sin(half)


def write_ulog(path, records, *, with_utc: bool = True) -> None:
    """vehicle_global_position, vehicle_attitude, vehicle_gps_position and home_position."""
    formats = {
        "vehicle_global_position": ("uint64_t timestamp;double lat;double lon;float alt;",
                                    "<Qddf"),
        "vehicle_attitude": ("uint64_t timestamp;float[4] q;", "<Q4f"),
        "vehicle_gps_position": ("uint64_t timestamp;uint64_t time_utc_usec;", "<QQ"),
        "home_position": ("uint64_t timestamp;double lat;double lon;float alt;", "<Qddf"),
    }
    ids = {name: i for i, name in enumerate(formats)}
    out = [_ULOG_MAGIC, b"\x01", struct.pack("<Q", int(time.time() * 1e6)),
           _ulog_msg(b"B", bytes(40))]
    out += [_ulog_msg(b"F", f"{name}:{fields}".encode()) for name, (fields, _) in formats.items()]
    out += [_ulog_msg(b"A", struct.pack("<BH", 0, ids[name]) + name.encode())
            for name in formats]

    def data(name: str, *values) -> bytes:
        return _ulog_msg(b"D", struct.pack("<H", ids[name])
                         + struct.pack(formats[name][1], *values))

    t0 = records[0][0]
    first = records[0]
    out.append(data("home_position", round(_BOOT_S * 1e6) - 1000, first[1], first[2],
                    HOME_AMSL_M))
    for utc, lat, lon, height, yaw in records:
        us = round((utc - t0 + _BOOT_S) * 1e6)
        out.append(data("vehicle_attitude", us - 2000, *_quaternion(yaw)))
        out.append(data("vehicle_gps_position", us, round(utc * 1e6) if with_utc else 0))
        out.append(data("vehicle_global_position", us, lat, lon, HOME_AMSL_M + height))
    with open(path, "wb") as f:
        f.write(b"".join(out))


# -- DJI SRT ---------------------------------------------------------------------------------

def _timecode(s: float) -> str:
    ms = round(s * 1000)
    return f"{ms // 3_600_000:02d}:{ms // 60_000 % 60:02d}:{ms // 1000 % 60:02d},{ms % 1000:03d}"


def write_srt(path, records, video_start_utc: float, fps: float, *, gimbal: bool = True,
              older: bool = False) -> None:
    """One subtitle block per frame at ``fps``; ``records`` one per frame, in order."""
    blocks = []
    for i, (utc, lat, lon, height, yaw) in enumerate(records):
        video_s = utc - video_start_utc
        clock = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(int(utc)))
        clock += f".{round((utc % 1) * 1000):03d}"
        if older:
            telemetry = f"GPS({lon:.7f},{lat:.7f},18) BAROMETER:{height:.1f}"
        else:
            telemetry = (f"[iso: 100] [shutter: 1/1000.0] [fnum: 1.7] [ev: 0] "
                         f"[latitude: {lat:.7f}] [longitude: {lon:.7f}] "
                         f"[rel_alt: {height:.3f} abs_alt: {HOME_AMSL_M + height:.3f}]")
            if gimbal:
                telemetry += f" [gb_yaw: {yaw:.1f} gb_pitch: -90.0 gb_roll: 0.0]"
        blocks.append(f"{i + 1}\n{_timecode(video_s)} --> {_timecode(video_s + 1 / fps)}\n"
                      f"<font size=\"28\">FrameCnt: {i + 1}, DiffTime: {round(1000 / fps)}ms\n"
                      f"{clock}\n{telemetry} </font>\n")
    with open(path, "w", encoding="utf-8") as f:
        f.write("\n".join(blocks))
