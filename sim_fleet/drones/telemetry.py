"""MAVLink telemetry of a simulated drone: its true pose as an ArduPilot copter would stream it.

Per drone (its own MAVLink system id), from a pose time series in swarm time, the emitter makes
HEARTBEAT, SYSTEM_TIME, ATTITUDE, LOCAL_POSITION_NED and GLOBAL_POSITION_INT at fixed rates
(``TelemetryRates``), and writes them as a .tlog or sends them live over UDP.

Frames and clocks:
- Poses are ``handover.camera.Pose``: ground ENU metres, altitude above ground, MAVLink yaw.
- LOCAL_POSITION_NED is relative to the swarm origin (the simulated EKF origin is the swarm
  origin): NED x = ENU y, NED y = ENU x, z = -altitude.
- GLOBAL_POSITION_INT comes from the swarm's geodetic origin through ``handover.geodesy``;
  ``alt`` is the origin's altitude plus the pose altitude, ``relative_alt`` the pose altitude.
  Without an origin it is not sent.
- ``time_boot_ms`` counts from ``boot_time_s`` (swarm time at which the autopilot booted);
  SYSTEM_TIME's ``time_unix_usec`` is ``epoch_unix_s + t``: the GPS (unix) time of swarm time t.
  A .tlog record's timestamp is that same unix time.
- With a ``signing_key`` every packet is MAVLink 2 signed (link ``signing_link_id``), its
  signature timestamp the spec's: 10 us units since 2015-01-01 of the packet's unix time, one
  more than the previous packet's at least.

This is the only sim_fleet module that imports pymavlink.
"""

from __future__ import annotations

import math
import os
import struct
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from handover.camera import Pose
from handover.geodesy import enu_to_geodetic

os.environ["MAVLINK20"] = "1"  # before pymavlink: mavutil picks its dialect on import
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

# ArduCopter's LOITER custom mode: a hovering drone.
COPTER_MODE_LOITER = 5
_INT16_MAX = 32767
# Message kinds in the order they go out at one instant (the time reference first).
_KINDS = ("heartbeat", "system_time", "attitude", "local_position", "global_position")
_SIGNING_EPOCH_UNIX_S = 1_420_070_400  # MAVLink 2 signature timestamps count from 2015-01-01
_SIGNING_TICKS_PER_S = 100_000  # in 10 us units


@dataclass(frozen=True)
class TelemetryRates:
    """Stream rates in Hz (0 turns a stream off); ArduPilot's usual ground-station rates."""

    heartbeat_hz: float = 1.0
    system_time_hz: float = 1.0
    attitude_hz: float = 10.0
    local_position_hz: float = 10.0
    global_position_hz: float = 5.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    0.0 <= value <= 1000.0):
                raise ValueError(f"telemetry rate {f.name} must be in [0, 1000] Hz, got {value!r}")

    def period_ms(self, kind: str) -> int | None:
        """The stream's period in whole milliseconds, or None when it is off."""
        hz = getattr(self, f"{kind}_hz")
        return None if hz == 0.0 else max(1, round(1000.0 / hz))


class _LastWrite:
    """A file-like sink for ``mavlink2.MAVLink.send``: keeps the last packet written."""

    def __init__(self) -> None:
        self.buf = b""

    def write(self, buf: bytes) -> None:
        self.buf = bytes(buf)


class MavlinkEmitter:
    """One drone's telemetry stream, built from its pose time series."""

    def __init__(
        self,
        system_id: int,
        origin: tuple[float, float, float] | None,
        *,
        epoch_unix_s: float,
        rng: np.random.Generator,
        boot_time_s: float = -30.0,
        rates: TelemetryRates = TelemetryRates(),
        attitude_noise_rad: float = 0.01,
        component_id: int = mavlink2.MAV_COMP_ID_AUTOPILOT1,
        signing_key: bytes | None = None,
        signing_link_id: int = 0,
    ) -> None:
        """``epoch_unix_s``: unix time (s) of swarm time 0. ``boot_time_s``: swarm time (s) at
        which the autopilot booted. ``attitude_noise_rad``: std of the roll/pitch noise of a
        hovering copter. ``rng`` draws that noise (it advances with every call).
        ``signing_key``: 32 bytes to sign every packet with (None: unsigned)."""
        for name, value, lo, hi in (("system_id", system_id, 1, 255),
                                    ("component_id", component_id, 0, 255),
                                    ("signing_link_id", signing_link_id, 0, 255)):
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ValueError(f"MAVLink {name} must be an integer in [{lo}, {hi}], "
                                 f"got {value!r}")
        if origin is not None and not (len(origin) == 3 and all(
                isinstance(v, (int, float)) and math.isfinite(v) for v in origin)):
            raise ValueError(f"origin must be (lat_deg, lon_deg, alt_m) or None, got {origin!r}")
        if not (math.isfinite(epoch_unix_s) and epoch_unix_s >= 0.0):
            raise ValueError(f"epoch_unix_s must be finite and >= 0, got {epoch_unix_s!r}")
        if signing_key is not None and not (isinstance(signing_key, bytes)
                                            and len(signing_key) == 32):
            raise ValueError("MAVLink signing_key must be 32 bytes or None")
        if not math.isfinite(boot_time_s):
            raise ValueError(f"boot_time_s must be finite, got {boot_time_s!r}")
        if not (math.isfinite(attitude_noise_rad) and attitude_noise_rad >= 0.0):
            raise ValueError(f"attitude_noise_rad must be >= 0, got {attitude_noise_rad!r}")
        self.system_id = system_id
        self.component_id = component_id
        self.origin = None if origin is None else tuple(float(v) for v in origin)
        self.epoch_unix_s = float(epoch_unix_s)
        self.boot_time_s = float(boot_time_s)
        self.rates = rates
        self.attitude_noise_rad = float(attitude_noise_rad)
        self._rng = rng
        self.signing_key = signing_key
        self.signing_link_id = signing_link_id

    def packets(self, times: Sequence[float], poses: Sequence[Pose]) -> list[tuple[float, bytes]]:
        """``(swarm time s, MAVLink 2 packet)`` of every message over the span of the series,
        in send order. Poses between samples are interpolated (yaw on the circle)."""
        t, state = _series(times, poses)
        if t[0] < self.boot_time_s:
            raise ValueError(f"pose times start at {t[0]!r} s, before boot_time_s "
                             f"{self.boot_time_s!r}")
        start_ms = math.ceil(round((t[0] - self.boot_time_s) * 1000.0, 6))
        end_ms = math.floor(round((t[-1] - self.boot_time_s) * 1000.0, 6))
        schedule = []
        for rank, kind in enumerate(_KINDS):
            period = self.rates.period_ms(kind)
            if period is None or (kind == "global_position" and self.origin is None):
                continue
            schedule += [(ms, rank) for ms in range(start_ms, end_ms + 1, period)]
        schedule.sort()
        ms = np.array([s[0] for s in schedule], dtype=np.int64)
        at = self.boot_time_s + ms / 1000.0
        x, y, alt, yaw, vx, vy, valt, yaw_rate = (np.interp(at, t, col) for col in state)
        noise = self._rng.normal(0.0, self.attitude_noise_rad, size=(len(schedule), 2))
        sink = _LastWrite()
        mav = mavlink2.MAVLink(sink, srcSystem=self.system_id, srcComponent=self.component_id)
        if self.signing_key is not None:
            mav.signing.secret_key = self.signing_key
            mav.signing.sign_outgoing = True
            mav.signing.link_id = self.signing_link_id
        out = []
        for i, (boot_ms, rank) in enumerate(schedule):
            kind = _KINDS[rank]
            if kind == "heartbeat":
                msg = mav.heartbeat_encode(
                    mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                    mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                    | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
                    | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED,
                    COPTER_MODE_LOITER, mavlink2.MAV_STATE_ACTIVE)
            elif kind == "system_time":
                msg = mav.system_time_encode(round((self.epoch_unix_s + at[i]) * 1e6), boot_ms)
            elif kind == "attitude":
                msg = mav.attitude_encode(boot_ms, noise[i, 0], noise[i, 1], _wrap_pi(yaw[i]),
                                          0.0, 0.0, yaw_rate[i])
            elif kind == "local_position":
                msg = mav.local_position_ned_encode(boot_ms, y[i], x[i], -alt[i],
                                                    vy[i], vx[i], -valt[i])
            else:
                msg = self._global_position(mav, boot_ms, x[i], y[i], alt[i], yaw[i],
                                            (vy[i], vx[i], -valt[i]))
            if self.signing_key is not None:  # pymavlink adds 1 per packet; the time leads
                ticks = round((self.epoch_unix_s + at[i] - _SIGNING_EPOCH_UNIX_S)
                              * _SIGNING_TICKS_PER_S)
                mav.signing.timestamp = max(mav.signing.timestamp, ticks)
            mav.send(msg)
            out.append((float(at[i]), sink.buf))
        return out

    def _global_position(self, mav: mavlink2.MAVLink, boot_ms: int, x: float, y: float,
                         alt: float, yaw: float, v_ned: tuple[float, float, float]
                         ) -> mavlink2.MAVLink_global_position_int_message:
        assert self.origin is not None  # the schedule has no such message otherwise
        lat, lon, alt_msl = enu_to_geodetic(x, y, alt, self.origin)
        vx, vy, vz = (int(np.clip(round(v * 100.0), -_INT16_MAX, _INT16_MAX)) for v in v_ned)
        hdg_cdeg = round(math.degrees(yaw) * 100.0) % 36000
        return mav.global_position_int_encode(
            boot_ms, round(float(lat) * 1e7), round(float(lon) * 1e7),
            round(float(alt_msl) * 1000.0), round(alt * 1000.0), vx, vy, vz, hdg_cdeg)

    def write_tlog(self, path: str | os.PathLike[str], times: Sequence[float],
                   poses: Sequence[Pose]) -> int:
        """Write the stream as a .tlog (8-byte big-endian unix microseconds, then the packet,
        per record); returns the number of packets."""
        packets = self.packets(times, poses)
        with open(path, "wb") as f:
            for t, buf in packets:
                # pymavlink keeps a link id in the two low bits of the timestamp.
                usec = round((self.epoch_unix_s + t) * 1e6) & ~3
                f.write(struct.pack(">Q", usec) + buf)
        return len(packets)

    def send_udp(self, url: str, times: Sequence[float], poses: Sequence[Pose],
                 **pacing: Any) -> int:
        """Encode the stream and send it to ``url``; ``pacing`` as in ``send_packets``."""
        return self.send_packets(url, self.packets(times, poses), **pacing)

    def send_packets(
        self,
        url: str,
        packets: Sequence[tuple[float, bytes]],
        *,
        realtime: bool = True,
        speed: float = 1.0,
        stop: threading.Event | None = None,
        clock: Callable[[], float] = time.monotonic,
        start_at: float | None = None,
    ) -> int:
        """Send encoded ``packets`` (from ``packets``) to ``url`` (``udpout:HOST:PORT``;
        ``udpin:``/``udpbcast:`` work as in mavutil). ``realtime``: pace them by ``clock`` at
        ``speed`` times swarm time, else send at once. ``start_at``: the ``clock`` time the
        first packet is due (default now). ``stop`` ends the sending early. Returns the
        packets sent."""
        if not url.startswith(("udpout:", "udpin:", "udpbcast:")):
            raise ValueError(f"send_udp url must start with udpout:, udpin: or udpbcast:, "
                             f"got {url!r}")
        if not (math.isfinite(speed) and speed > 0.0):
            raise ValueError(f"send_udp speed must be a positive factor, got {speed!r}")
        stop = stop or threading.Event()
        conn = mavutil.mavlink_connection(url, source_system=self.system_id,
                                          source_component=self.component_id)
        sent = 0
        try:
            wall0 = clock() if start_at is None else start_at
            for t, buf in packets:
                due = wall0 + (t - packets[0][0]) / speed if realtime else wall0
                delay = due - clock()
                if delay > 0.0 and stop.wait(delay):
                    break
                if stop.is_set():
                    break
                conn.write(buf)
                sent += 1
        finally:
            conn.close()
        return sent


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _series(times: Sequence[float], poses: Sequence[Pose]) -> tuple[np.ndarray, list[np.ndarray]]:
    """Times and the columns to interpolate: x, y, alt, unwrapped yaw and their rates."""
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or t.size == 0 or t.size != len(poses):
        raise ValueError(f"need as many pose times as poses (at least one), got {t.shape} "
                         f"times for {len(poses)} poses")
    if not np.isfinite(t).all() or (t.size > 1 and not (np.diff(t) > 0.0).all()):
        raise ValueError("pose times must be finite and strictly increasing")
    if not all(isinstance(p, Pose) for p in poses):
        raise ValueError("poses must be handover.camera.Pose objects")
    cols = [np.array([p.x for p in poses]), np.array([p.y for p in poses]),
            np.array([p.altitude_m for p in poses]), np.unwrap([p.yaw_rad for p in poses])]
    rates = [np.gradient(c, t) if t.size > 1 else np.zeros(1) for c in cols]
    return t, cols + rates
