"""The agent's telemetry reader against the simulator's emitter: .tlog, live UDP, serial, bad
bytes, clocks; and the geodesy it relies on."""

from __future__ import annotations

import math
import os
import socket
import struct
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from agent.telemetry import PoseSample, ReaderParams, TelemetryError, TelemetryReader
from handover.camera import Pose
from handover.geodesy import enu_to_geodetic, geodetic_to_enu
from sim_fleet.drones.telemetry import MavlinkEmitter, TelemetryRates

ORIGIN = (35.1856, 33.3823, 160.0)
EPOCH_UNIX_S = 1_700_000_000.0
POS_TOL_M = 0.01
YAW_TOL_RAD = math.radians(0.1)


def truth(t: float) -> Pose:
    """A hovering drone drifting in the wind, its yaw crossing +-pi at t = 5 s."""
    return Pose(100.0 + 2.0 * math.sin(0.3 * t), -50.0 + 0.5 * t,
                110.0 + 0.2 * math.sin(t), math.pi - 0.2 + 0.04 * t)


def series(t0: float = 0.0, t1: float = 10.0, rate_hz: float = 20.0):
    times = np.arange(t0, t1 + 1e-9, 1.0 / rate_hz)
    return times, [truth(float(t)) for t in times]


def emitter(system_id: int = 3, boot_time_s: float = -30.0, **kw) -> MavlinkEmitter:
    return MavlinkEmitter(system_id, ORIGIN, epoch_unix_s=EPOCH_UNIX_S, boot_time_s=boot_time_s,
                          rng=np.random.default_rng(5), **kw)


def assert_close(pose: Pose, want: Pose, pos_tol_m: float = POS_TOL_M) -> None:
    assert math.dist((pose.x, pose.y, pose.altitude_m),
                     (want.x, want.y, want.altitude_m)) < pos_tol_m, (pose, want)
    assert abs(math.remainder(pose.yaw_rad - want.yaw_rad, 2 * math.pi)) < YAW_TOL_RAD


def write_records(path, records) -> None:
    """A .tlog from ``(unix time s, packet)`` records."""
    with open(path, "wb") as f:
        f.writelines(struct.pack(">Q", round(t * 1e6)) + buf for t, buf in records)


def unix_records(packets, shift_s: float = 0.0):
    return [(EPOCH_UNIX_S + t + shift_s, buf) for t, buf in packets]


def test_tlog_round_trip_reproduces_poses_and_gps_time(tmp_path):
    path = str(tmp_path / "uav3.tlog")
    emitter().write_tlog(path, *series())
    with TelemetryReader(path, ORIGIN) as reader:
        samples = reader.poll()
        assert reader.poll() == []  # end of file
        assert reader.time_base == "system_time"
        assert reader.system_id == 3
        assert reader.bad_packets == 0 and reader.rejected_samples == 0
        assert len(samples) == 101 and samples == list(reader.samples)
        for k, s in enumerate(samples):
            assert s.source_msg == "LOCAL_POSITION_NED"
            assert s.t == pytest.approx(EPOCH_UNIX_S + 0.1 * k, abs=1e-6)  # GPS time
            assert_close(s.pose, truth(s.t - EPOCH_UNIX_S))
        for k in range(100):  # between samples, across the yaw wrap at t = 5 s too
            t = 0.1 * k + 0.05
            assert_close(reader.pose_at(EPOCH_UNIX_S + t), truth(t))


def test_a_tlog_longer_than_one_read_chunk(tmp_path):
    path = tmp_path / "long.tlog"
    emitter().write_tlog(path, *series(0.0, 120.0, rate_hz=10.0))
    assert path.stat().st_size > 2 * 65536  # several of the reader's chunks
    reader = TelemetryReader(str(path), ORIGIN, params=ReaderParams(history_len=2000))
    samples = reader.poll()
    assert len(samples) == 1201 and reader.bad_packets == 0
    for s in samples[::7]:
        assert_close(s.pose, truth(s.t - EPOCH_UNIX_S))


def test_pose_at_holds_briefly_and_refuses_outside_or_across_gaps(tmp_path):
    path = str(tmp_path / "gap.tlog")
    packets = emitter().packets(*series())
    write_records(path, [r for r in unix_records(packets) if not 4.0 < r[0] - EPOCH_UNIX_S < 6.0])
    reader = TelemetryReader(path, ORIGIN, params=ReaderParams(max_gap_s=1.0, max_hold_s=0.5))
    assert reader.pose_at(EPOCH_UNIX_S) is None and reader.latest is None
    reader.poll()
    assert reader.pose_at(EPOCH_UNIX_S - 0.01) is None
    assert reader.pose_at(EPOCH_UNIX_S + 5.0) is None  # inside the 2 s gap
    assert reader.pose_at(EPOCH_UNIX_S + 3.95) is not None
    assert reader.pose_at(EPOCH_UNIX_S + 10.4) == reader.latest.pose
    assert reader.pose_at(EPOCH_UNIX_S + 10.6) is None


def test_history_is_bounded(tmp_path):
    path = str(tmp_path / "long.tlog")
    emitter().write_tlog(path, *series())
    reader = TelemetryReader(path, ORIGIN, params=ReaderParams(history_len=20))
    assert len(reader.poll()) == 101
    assert len(reader.samples) == 20
    assert reader.samples[0].t == pytest.approx(EPOCH_UNIX_S + 8.1, abs=1e-6)


def test_global_position_alone_goes_through_the_origin(tmp_path):
    path = str(tmp_path / "global.tlog")
    emitter(rates=TelemetryRates(local_position_hz=0.0)).write_tlog(path, *series())
    reader = TelemetryReader(path, ORIGIN)
    samples = reader.poll()
    assert len(samples) == 51
    for s in samples:
        assert s.source_msg == "GLOBAL_POSITION_INT"
        assert_close(s.pose, truth(s.t - EPOCH_UNIX_S), pos_tol_m=0.015)  # 1e-7 deg steps
    # Without an origin the global position cannot be placed on the ground.
    assert TelemetryReader(path).poll() == []


def test_position_source_global_ignores_the_local_frame(tmp_path):
    path = str(tmp_path / "both.tlog")
    emitter().write_tlog(path, *series())
    reader = TelemetryReader(path, ORIGIN, params=ReaderParams(position_source="global"))
    samples = reader.poll()
    assert {s.source_msg for s in samples} == {"GLOBAL_POSITION_INT"} and len(samples) == 51
    local = TelemetryReader(path, ORIGIN, params=ReaderParams(position_source="local")).poll()
    assert {s.source_msg for s in local} == {"LOCAL_POSITION_NED"}
    with pytest.raises(ValueError, match="origin"):
        TelemetryReader(path, None, params=ReaderParams(position_source="global"))


def test_before_system_time_samples_use_receive_time_then_move_to_gps_time(tmp_path):
    path = str(tmp_path / "late_gps.tlog")
    packets = emitter(attitude_noise_rad=0.0).packets(*series(0.0, 3.0))
    # The first SYSTEM_TIME is lost; the recording clock is 100 s off GPS time.
    first_time = next(i for i, (_, b) in enumerate(packets) if b[7] == 2)  # msgid 2
    records = unix_records(packets[:first_time] + packets[first_time + 1:], shift_s=100.0)
    write_records(path, [r for r in records if r[0] < EPOCH_UNIX_S + 100.95])  # no SYSTEM_TIME
    reader = TelemetryReader(path, ORIGIN)
    early = reader.poll()
    assert reader.time_base == "receive" and len(early) == 10
    for k, s in enumerate(early):
        assert s.t == pytest.approx(EPOCH_UNIX_S + 100.0 + 0.1 * k, abs=1e-5)
    write_records(path, records)
    reader = TelemetryReader(path, ORIGIN)
    samples = reader.poll()
    assert reader.time_base == "system_time" and len(samples) == 31
    assert [s.t for s in reader.samples] == pytest.approx(
        [EPOCH_UNIX_S + 0.1 * k for k in range(31)], abs=1e-5)


def test_readers_pick_their_drone_by_system_id(tmp_path):
    path = str(tmp_path / "two.tlog")
    times, poses = series(0.0, 2.0)
    far = [Pose(p.x + 300.0, p.y, p.altitude_m, p.yaw_rad) for p in poses]
    mixed = sorted(unix_records(emitter(1).packets(times, poses))
                   + unix_records(emitter(2).packets(times, far)), key=lambda r: r[0])
    write_records(path, mixed)
    first = TelemetryReader(path, ORIGIN)
    second = TelemetryReader(path, ORIGIN, system_id=2)
    assert {round(s.pose.x - truth(s.t - EPOCH_UNIX_S).x) for s in first.poll()} == {0}
    assert {round(s.pose.x - truth(s.t - EPOCH_UNIX_S).x) for s in second.poll()} == {300}
    assert first.system_id == 1 and len(first.samples) == len(second.samples) == 21


def test_an_autopilot_reboot_restarts_history_and_clock(tmp_path):
    path = str(tmp_path / "reboot.tlog")
    before = emitter(boot_time_s=-30.0).packets(*series(0.0, 5.0))
    after = emitter(boot_time_s=5.5).packets(*series(6.0, 8.0))
    write_records(path, unix_records(before) + unix_records(after))
    reader = TelemetryReader(path, ORIGIN)
    reader.poll()
    assert reader.reboots == 1 and reader.time_base == "system_time"
    assert [s.t for s in reader.samples] == pytest.approx(
        [EPOCH_UNIX_S + 6.0 + 0.1 * k for k in range(21)], abs=1e-5)


def corrupted_tlog(path):
    """A .tlog with bad CRCs, garbage records, junk between records and a truncated tail.
    Returns (bad packets to count, message types of the records that survive)."""
    records = unix_records(emitter(attitude_noise_rad=0.0).packets(*series()))
    out, kept = bytearray(), Counter()
    junk = bytes(range(40, 90))  # no MAVLink start byte in it
    for i, (t, buf) in enumerate(records):
        record = bytearray(struct.pack(">Q", round(t * 1e6)) + buf)
        if i in (10, 50, 90):
            record[8 + 12] ^= 0x5A  # a payload byte: bad CRC
        elif i in (30, 130):
            record[8:] = junk[:len(buf)]  # timestamp, then garbage
        else:
            kept[buf[7] | buf[8] << 8 | buf[9] << 16] += 1
        if i in (70, 200):
            out += junk  # bytes with no timestamp at all
        out += record
    out += struct.pack(">Q", round((records[-1][0] + 0.1) * 1e6)) + records[0][1][:9]
    with open(path, "wb") as f:
        f.write(out)
    return 3 + 2 + 2 + 1, kept


def test_garbage_and_corrupted_packets_are_counted_and_good_ones_still_read(tmp_path):
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # message ids only

    path = str(tmp_path / "bad.tlog")
    n_bad, kept = corrupted_tlog(path)
    reader = TelemetryReader(path, ORIGIN)
    samples = reader.poll()
    assert reader.bad_packets == n_bad
    want = Counter({mavlink2.mavlink_map[i].msgname: n for i, n in kept.items()})
    assert reader.message_counts == want
    assert len(samples) == want["LOCAL_POSITION_NED"] > 90
    for s in samples:
        assert_close(s.pose, truth(s.t - EPOCH_UNIX_S))


def test_random_bytes_never_raise(tmp_path):
    rng = np.random.default_rng(11)
    path = tmp_path / "noisy.tlog"
    emitter().write_tlog(path, *series(0.0, 60.0, rate_hz=10.0))
    data = bytearray(path.read_bytes())
    for i in rng.integers(0, len(data), 300):
        data[i] = int(rng.integers(0, 256))
    data += rng.integers(0, 256, 5000, dtype=np.uint8).tobytes()
    path.write_bytes(data)
    reader = TelemetryReader(str(path), ORIGIN)
    assert len(reader.poll()) > 300 and reader.bad_packets > 0
    live = TelemetryReader("udpin:127.0.0.1:0", ORIGIN)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        for _ in range(50):
            size = int(rng.integers(1, 300))
            sock.sendto(b"\xfd" + rng.integers(0, 256, size, dtype=np.uint8).tobytes(),
                        ("127.0.0.1", live.local_port))
    time.sleep(0.05)
    assert live.poll(timeout_s=0.2) == [] and live.bad_packets >= 50
    live.close()


def test_live_udp_between_an_emitter_thread_and_a_reader():
    reader = TelemetryReader("udpin:127.0.0.1:0", ORIGIN)
    port = reader.local_port
    assert port and port > 0
    times, poses = series(0.0, 2.0)
    sender = threading.Thread(target=emitter().send_udp,
                              args=(f"udpout:127.0.0.1:{port}", times, poses),
                              kwargs={"realtime": True, "speed": 4.0})
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    junk.sendto(b"\xfd\x09garbage that is no packet", ("127.0.0.1", port))
    got = receive_while_sending(reader, sender, timeout_s=3.0)
    junk.close()
    reader.close()
    assert reader.bad_packets >= 1
    assert reader.time_base == "system_time"
    assert len(got) >= 18  # 21 sent over loopback
    for s in got:
        assert_close(s.pose, truth(s.t - EPOCH_UNIX_S))


def test_live_receive_time_keeps_the_autopilot_spacing():
    reader = TelemetryReader("udpin:127.0.0.1:0", ORIGIN, clock=lambda: 1000.0)
    times, poses = series(0.0, 1.0)
    rates = TelemetryRates(system_time_hz=0.0)
    emitter(rates=rates).send_udp(f"udpout:127.0.0.1:{reader.local_port}", times, poses,
                                  realtime=False)
    time.sleep(0.05)
    samples = reader.poll(timeout_s=0.5)
    reader.close()
    assert reader.time_base == "receive"
    assert [s.t for s in samples] == pytest.approx([999.0 + 0.1 * k for k in range(11)])


def test_serial_link_through_a_pty():
    pytest.importorskip("serial", reason="pyserial is not installed: serial links untested")
    master, slave = os.openpty()
    try:
        reader = TelemetryReader(os.ttyname(slave) + ",57600", ORIGIN)
        for _, buf in emitter().packets(*series(0.0, 1.0)):
            os.write(master, buf)
        got = []
        deadline = time.monotonic() + 2.0
        while len(got) < 11 and time.monotonic() < deadline:
            got += reader.poll(timeout_s=0.05)
        reader.close()
    finally:
        os.close(master)
        os.close(slave)
    assert len(got) == 11 and reader.time_base == "system_time"
    for s in got:
        assert_close(s.pose, truth(s.t - EPOCH_UNIX_S))


def test_unusable_sources_raise_telemetry_error(tmp_path):
    with pytest.raises(TelemetryError, match="missing.tlog"):
        TelemetryReader(str(tmp_path / "missing.tlog"))
    with pytest.raises(TelemetryError, match="unsupported"):
        TelemetryReader("tcp:127.0.0.1:5760")
    with pytest.raises(TelemetryError, match="baud"):
        TelemetryReader("/dev/ttyUSB0,fast")
    with pytest.raises(ValueError, match="history_len.*0"):
        ReaderParams(history_len=0)


def test_enu_geodetic_round_trip_within_a_millimetre_over_a_kilometre():
    rng = np.random.default_rng(2)
    x, y = rng.uniform(-1000.0, 1000.0, (2, 2000))
    up = rng.uniform(0.0, 150.0, 2000)
    lat, lon, alt = enu_to_geodetic(x, y, up, ORIGIN)
    x2, y2, up2 = geodetic_to_enu(lat, lon, alt, ORIGIN)
    assert np.max(np.hypot(x2 - x, y2 - y)) < 1e-3 and np.max(np.abs(up2 - up)) < 1e-3
    # A kilometre north is about 1/111 of a degree of latitude; east shrinks by cos(lat).
    lat_n, lon_n, _ = enu_to_geodetic(0.0, 1000.0, 0.0, ORIGIN)
    assert lat_n - ORIGIN[0] == pytest.approx(1000.0 / 110_950.0, rel=1e-3)
    assert lon_n == pytest.approx(ORIGIN[1], abs=1e-12)
    _, lon_e, _ = enu_to_geodetic(1000.0, 0.0, 0.0, ORIGIN)
    assert lon_e - ORIGIN[1] == pytest.approx(
        1000.0 / (111_320.0 * math.cos(math.radians(ORIGIN[0]))), rel=2e-3)
    with pytest.raises(ValueError, match="latitude.*89.5"):
        enu_to_geodetic(0.0, 0.0, 0.0, (89.5, 0.0, 0.0))


MAVPROXY = Path(sys.executable).parent / "mavproxy.py"


@pytest.mark.skipif(not MAVPROXY.is_file(),
                    reason="MAVProxy is not installed: `make test` installs it (--no-deps)")
def test_poses_read_through_mavproxy_as_a_router(tmp_path):
    # simulator --udp--> MAVProxy (--master udpin, --out udpout) --udp--> agent's reader:
    # the way a ground or companion computer shares one flight controller link.
    reader = TelemetryReader("udpin:127.0.0.1:0", ORIGIN)
    master_port = free_udp_port()
    router = subprocess.Popen(
        [sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{master_port}",
         f"--out=udpout:127.0.0.1:{reader.local_port}", "--daemon", "--non-interactive",
         f"--state-basedir={tmp_path}", "--streamrate=-1"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path)
    got: list[PoseSample] = []
    try:
        wait_for_udp_listener(master_port, router, timeout_s=30.0)
        times, poses = series(0.0, 4.0)
        sender = threading.Thread(target=emitter().send_udp,
                                  args=(f"udpout:127.0.0.1:{master_port}", times, poses),
                                  kwargs={"realtime": True, "speed": 2.0})
        got = receive_while_sending(reader, sender, timeout_s=10.0)
    finally:
        router.terminate()
        try:
            router.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            router.kill()
            router.wait()
        reader.close()
    assert reader.time_base == "system_time"
    positions_sent = 1 + round((times[-1] - times[0]) * TelemetryRates().local_position_hz)
    assert len(got) >= 0.9 * positions_sent  # loopback, through one more process
    for s in got:
        assert_close(s.pose, truth(s.t - EPOCH_UNIX_S))


def receive_while_sending(reader: TelemetryReader, sender: threading.Thread,
                          timeout_s: float) -> list[PoseSample]:
    """Start ``sender`` and poll ``reader`` until the sender is done and nothing more comes."""
    sender.start()
    deadline = time.monotonic() + timeout_s
    got: list[PoseSample] = []
    while time.monotonic() < deadline:
        done = not sender.is_alive()
        new = reader.poll(timeout_s=0.05)
        got += new
        if done and not new:
            break
    sender.join(timeout=1.0)
    return got


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_udp_listener(port: int, process: subprocess.Popen, timeout_s: float) -> None:
    """Until some process has bound ``127.0.0.1:port`` (MAVProxy takes seconds to start)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise AssertionError(f"MAVProxy exited with {process.returncode}")
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            try:
                probe.bind(("127.0.0.1", port))
            except OSError:
                return  # taken: the router is listening
        time.sleep(0.1)
    raise AssertionError(f"MAVProxy did not listen on {port} within {timeout_s:g} s")
