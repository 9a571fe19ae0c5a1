"""The simulator's MAVLink emitter: rates, field contents, .tlog format and live UDP pacing."""

from __future__ import annotations

import math
import os
import socket
import struct
import threading
import time
from collections import Counter

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from handover.camera import Pose
from handover.geodesy import geodetic_to_enu
from sim_fleet.drones.telemetry import MavlinkEmitter, TelemetryRates

ORIGIN = (35.1856, 33.3823, 160.0)
EPOCH_UNIX_S = 1_700_000_000.0
BOOT_S = -30.0


def truth(t: float) -> Pose:
    """A hovering drone drifting in the wind, its yaw crossing +-pi at t = 5 s."""
    return Pose(100.0 + 2.0 * math.sin(0.3 * t), -50.0 + 0.5 * t,
                110.0 + 0.2 * math.sin(t), math.pi - 0.2 + 0.04 * t)


def series(duration_s: float = 10.0, rate_hz: float = 20.0):
    times = np.arange(0.0, duration_s + 1e-9, 1.0 / rate_hz)
    return times, [truth(float(t)) for t in times]


def emitter(system_id: int = 7, origin=ORIGIN, **kw) -> MavlinkEmitter:
    return MavlinkEmitter(system_id, origin, epoch_unix_s=EPOCH_UNIX_S, boot_time_s=BOOT_S,
                          rng=np.random.default_rng(3), **kw)


def decode(packets):
    parser = mavlink2.MAVLink(None)
    out = []
    for t, buf in packets:
        msgs = parser.parse_buffer(buf)
        assert msgs is not None and len(msgs) == 1, "one packet per buffer"
        out.append((t, msgs[0]))
    return out


def test_rates_over_ten_seconds_within_one_message():
    msgs = decode(emitter().packets(*series(10.0)))
    counts = Counter(m.get_type() for _, m in msgs)
    want = {"HEARTBEAT": 10, "SYSTEM_TIME": 10, "ATTITUDE": 100, "LOCAL_POSITION_NED": 100,
            "GLOBAL_POSITION_INT": 50}
    assert set(counts) == set(want)
    for kind, n in want.items():
        assert abs(counts[kind] - n) <= 1, (kind, counts[kind])
    assert all(m.get_srcSystem() == 7 and m.get_srcComponent() == 1 for _, m in msgs)
    times = [t for t, _ in msgs]
    assert times == sorted(times) and times[0] == 0.0 and times[-1] == pytest.approx(10.0)
    # Consecutive sequence numbers: a receiver counts no loss.
    assert [m.get_seq() for _, m in msgs[:300]] == [i % 256 for i in range(min(300, len(msgs)))]


def test_rates_are_configurable_and_zero_turns_a_stream_off():
    rates = TelemetryRates(attitude_hz=25.0, global_position_hz=0.0)
    counts = Counter(m.get_type() for _, m in decode(emitter(rates=rates).packets(*series(2.0))))
    assert counts["ATTITUDE"] == 51 and "GLOBAL_POSITION_INT" not in counts
    with pytest.raises(ValueError, match="attitude_hz.*-1"):
        TelemetryRates(attitude_hz=-1)


def test_fields_carry_the_true_pose_in_mavlink_frames():
    for t, m in decode(emitter().packets(*series(10.0))):
        p = truth(t)
        kind = m.get_type()
        if kind != "HEARTBEAT":
            assert m.time_boot_ms == round((t - BOOT_S) * 1000.0)
        if kind == "HEARTBEAT":
            assert m.type == mavlink2.MAV_TYPE_QUADROTOR
            assert m.autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
        elif kind == "SYSTEM_TIME":
            assert m.time_unix_usec == round((EPOCH_UNIX_S + t) * 1e6)
        elif kind == "ATTITUDE":
            assert abs(math.remainder(m.yaw - p.yaw_rad, 2 * math.pi)) < 1e-5
            assert abs(m.yaw) <= math.pi + 1e-6  # float32
            assert abs(m.roll) < 0.06 and abs(m.pitch) < 0.06
        elif kind == "LOCAL_POSITION_NED":  # NED: north, east, down
            assert (m.x, m.y, m.z) == pytest.approx((p.y, p.x, -p.altitude_m), abs=1e-4)
            assert m.vx == pytest.approx(0.5, abs=1e-3)  # northward drift
            assert m.vy == pytest.approx(0.6 * math.cos(0.3 * t), abs=0.01)
        else:
            x, y, up = geodetic_to_enu(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, ORIGIN)
            assert math.hypot(x - p.x, y - p.y) < 0.012  # 1e-7 deg quantisation
            assert up == pytest.approx(p.altitude_m, abs=1e-3)
            assert m.relative_alt == round(p.altitude_m * 1000.0)
            assert m.vx == 50  # cm/s north
            want_hdg = math.degrees(p.yaw_rad) % 360.0 * 100.0
            assert abs((m.hdg - want_hdg + 18000) % 36000 - 18000) <= 1


def test_attitude_noise_has_its_standard_deviation_and_follows_the_rng():
    times, poses = series(10.0)
    att = [m for _, m in decode(emitter(attitude_noise_rad=0.02).packets(times, poses))
           if m.get_type() == "ATTITUDE"]
    rolls = np.array([m.roll for m in att])
    assert 0.014 < rolls.std() < 0.026
    assert emitter().packets(times, poses) == emitter().packets(times, poses)  # same seed
    quiet = [m for _, m in decode(emitter(attitude_noise_rad=0.0).packets(times, poses))
             if m.get_type() == "ATTITUDE"]
    assert all(m.roll == 0.0 and m.pitch == 0.0 for m in quiet)


def test_without_an_origin_no_global_position_is_sent():
    kinds = {m.get_type() for _, m in decode(emitter(origin=None).packets(*series(2.0)))}
    assert kinds == {"HEARTBEAT", "SYSTEM_TIME", "ATTITUDE", "LOCAL_POSITION_NED"}


def test_each_drone_has_its_own_system_id():
    a = decode(emitter(1).packets(*series(1.0)))
    b = decode(emitter(2).packets(*series(1.0)))
    assert {m.get_srcSystem() for _, m in a} == {1}
    assert {m.get_srcSystem() for _, m in b} == {2}


def test_tlog_records_are_unix_microseconds_and_replay_through_mavutil(tmp_path):
    path = tmp_path / "uav1.tlog"
    em = emitter(attitude_noise_rad=0.0)  # the same packets on every call
    times, poses = series(10.0)
    n = em.write_tlog(path, times, poses)
    data = path.read_bytes()
    packets = em.packets(times, poses)
    assert n == len(packets)
    pos = 0
    for t, buf in packets:
        (usec,) = struct.unpack(">Q", data[pos:pos + 8])
        assert abs(usec - (EPOCH_UNIX_S + t) * 1e6) <= 4
        assert data[pos + 8:pos + 8 + len(buf)] == buf
        pos += 8 + len(buf)
    assert pos == len(data)
    log = mavutil.mavlink_connection(str(path))
    replayed = Counter()
    while (m := log.recv_match(blocking=False)) is not None:
        replayed[m.get_type()] += 1
    log.close()
    assert replayed == Counter(m.get_type() for _, m in decode(packets))


def _udp_sink():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.5)
    return sock


def _drain(sock, n):
    got = []
    while len(got) < n:
        try:
            got.append(sock.recv(512))
        except TimeoutError:
            break
    return got


def test_send_udp_paces_by_the_wall_clock_at_the_speed_factor():
    sock = _udp_sink()
    url = f"udpout:127.0.0.1:{sock.getsockname()[1]}"
    em = emitter(attitude_noise_rad=0.0)  # the same packets on every call
    times, poses = series(1.0)
    packets = em.packets(times, poses)
    start = time.monotonic()
    sent = em.send_udp(url, times, poses, realtime=True, speed=5.0)
    paced_s = time.monotonic() - start
    assert sent == len(packets)
    assert _drain(sock, sent) == [buf for _, buf in packets]
    assert 0.18 <= paced_s < 0.6  # 1 s of telemetry at 5x
    start = time.monotonic()
    assert em.send_udp(url, times, poses, realtime=False) == sent
    assert time.monotonic() - start < 0.15
    assert len(_drain(sock, sent)) == sent
    sock.close()


def test_send_udp_stops_when_asked():
    sock = _udp_sink()
    stop = threading.Event()
    threading.Timer(0.2, stop.set).start()
    times, poses = series(10.0)
    start = time.monotonic()
    sent = emitter().send_udp(f"udpout:127.0.0.1:{sock.getsockname()[1]}", times, poses,
                              realtime=True, speed=1.0, stop=stop)
    assert time.monotonic() - start < 1.0
    assert 0 < sent < 30
    sock.close()


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="system_id.*0"):
        MavlinkEmitter(0, ORIGIN, epoch_unix_s=0.0, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="origin.*nan"):
        MavlinkEmitter(1, (35.0, float("nan"), 0.0), epoch_unix_s=0.0, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="increasing"):
        emitter().packets([0.0, 0.0], [truth(0.0), truth(0.0)])
    with pytest.raises(ValueError, match="before boot_time_s"):
        emitter().packets([-40.0], [truth(0.0)])
    with pytest.raises(ValueError, match="url.*tcp:"):
        emitter().send_udp("tcp:127.0.0.1:5760", *series(1.0))
    with pytest.raises(ValueError, match="speed.*0"):
        emitter().send_udp("udpout:127.0.0.1:9", *series(1.0), speed=0.0)
