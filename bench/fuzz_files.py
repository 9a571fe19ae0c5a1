"""The fuzz bench's file and MAVLink targets: swarm files, MOT det files, trajectory CSVs,
.tlog streams and MAVLink datagrams, each a valid sample mutated."""

from __future__ import annotations

import math
import random
import socket
import struct
import tomllib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from agent.config import ConfigError, load_swarm_file, swarm_from_mapping
from agent.frames import DetectionReplay, FrameSourceError
from agent.telemetry import ReaderParams, TelemetryReader
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from bench.fuzz_mutate import Tally, classify, mutate_bytes, mutate_obj, mutate_text_lines
from sim_fleet.evaluation.motformat import MotFormatError, MotTable, read_mot, write_mot
from sim_fleet.traffic.trajectories import (
    TrajectoryFormatError,
    TrajectoryTable,
    read_trajectory_csv,
    write_trajectory_csv,
)

ROOT = Path(__file__).resolve().parents[1]
SWARM_FILE = ROOT / "deploy" / "swarm-3.toml"

# -- files ------------------------------------------------------------------------------------

SWARM_REASONS = (
    (r"TOML syntax|not UTF-8", "not TOML"),
    (r"unknown key|unknown .*parameter|did you mean", "unknown key"),
    (r"missing", "missing key"),
    (r"\[handover\]|\[network\]", "bad parameter"),
    (r"polygon|footprint|self-intersect|area", "bad polygon"),
    (r"must be|expected|not a|got", "bad value"),
    (r"duplicate|unknown agent|unknown zone|no such|edge", "bad reference"),
)


def swarm_file_target(tmp: Path) -> Callable[[random.Random, Tally], None]:
    text = SWARM_FILE.read_text(encoding="utf-8")
    mapping = tomllib.loads(text)
    path = tmp / "swarm.toml"

    def one(rng: random.Random, tally: Tally) -> None:
        try:
            if rng.random() < 0.7:
                swarm_from_mapping(mutate_obj(rng, mapping), "swarm.toml")
            else:
                data = text.encode()
                if rng.random() < 0.5:
                    data = mutate_text_lines(rng, text, sep=rng.choice((",", " ", "="))).encode()
                path.write_bytes(mutate_bytes(rng, data) if rng.random() < 0.5 else data)
                load_swarm_file(path)
        except ConfigError as exc:
            tally.reject(classify(str(exc), SWARM_REASONS), str(exc))
            return
        tally.accepted += 1
    return one


MOT_REASONS = (
    (r"not a number|not finite|not an integer", "bad number"),
    (r"columns", "column count"),
    (r"negative", "negative size"),
    (r"frame times|frames must count|expected 'frame,t'", "bad frame times"),
    (r"UTF-8|codec can't decode|not UTF-8|not text", "not text"),
)


def mot_target(tmp: Path) -> Callable[[random.Random, Tally], None]:
    rng0 = np.random.default_rng(0)
    n = 40
    table = MotTable.build(np.repeat(np.arange(1, 11), 4), np.tile(np.arange(1, 5), 10),
                           rng0.uniform(0, 1000, n).round(2), rng0.uniform(0, 700, n).round(2),
                           rng0.uniform(5, 80, n).round(2), rng0.uniform(5, 80, n).round(2),
                           rng0.uniform(0.2, 1, n).round(3), rng0.integers(0, 4, n),
                           np.ones(n))
    (tmp / "det").mkdir(exist_ok=True)
    det, times = tmp / "det" / "det.txt", tmp / "frame_times.csv"
    write_mot(table, det)
    det_text = det.read_text()
    times_text = "frame,t\n" + "".join(f"{i},{(i - 1) * 0.1!r}\n" for i in range(1, 11))

    def one(rng: random.Random, tally: Tally) -> None:
        data = det_text
        if rng.random() < 0.8:
            data = mutate_text_lines(rng, data, sep=rng.choice((",", ",", " ")))
        raw = data.encode()
        det.write_bytes(mutate_bytes(rng, raw) if rng.random() < 0.4 else raw)
        t_data = times_text.encode()
        if rng.random() < 0.15:
            t_data = mutate_bytes(rng, mutate_text_lines(rng, times_text).encode())
        times.write_bytes(t_data)
        try:
            read_mot(det)
            tally.accepted += 1
        except MotFormatError as exc:
            tally.reject("read_mot: " + classify(str(exc), MOT_REASONS), str(exc))
        try:
            replay = DetectionReplay(det, times)
            boxes = sum(len(frame.detections) for frame in replay)
            if replay.bad_lines:
                tally.counted("replay: det lines skipped", replay.bad_lines)
            tally.accepted += boxes >= 0
        except FrameSourceError as exc:
            tally.reject("replay: " + classify(str(exc), MOT_REASONS), str(exc))
    return one


TRAJECTORY_REASONS = (
    (r"not a number|not finite|not an integer", "bad number"),
    (r"fields, header has|header", "bad header or row length"),
    (r"missing", "missing column"),
    (r"before|sorted", "unsorted time"),
    (r"duplicate", "duplicate row"),
    (r"class|#rrggbb", "bad class or colour"),
    (r"positive|must be", "bad value"),
    (r"UTF-8|NUL|not text|CSV", "not text"),
)


def trajectory_target(tmp: Path) -> Callable[[random.Random, Tally], None]:
    rng0 = np.random.default_rng(0)
    t = np.repeat(np.arange(10) * 0.5, 3)
    vid = np.tile(np.arange(1, 4), 10)
    n = len(t)
    table = TrajectoryTable.from_unsorted(
        t=t, vehicle_id=vid, x=vid * 10.0 + t * 12.0, y=rng0.uniform(-5, 5, n).round(3),
        heading=np.zeros(n), speed=np.full(n, 12.0), length=np.full(n, 4.5),
        width=np.full(n, 1.8), vehicle_class=np.array(["car", "bus", "truck"] * 10),
        lane=np.zeros(n, dtype=int), colour=np.tile([200, 10, 10], (n, 1)))
    path = tmp / "trajectories.csv"
    write_trajectory_csv(table, path)
    full = path.read_text()
    required_only = "\n".join(",".join(line.split(",")[:4]) for line in full.splitlines())

    def one(rng: random.Random, tally: Tally) -> None:
        data = full if rng.random() < 0.7 else required_only
        if rng.random() < 0.8:
            data = mutate_text_lines(rng, data)
        raw = data.encode()
        path.write_bytes(mutate_bytes(rng, raw) if rng.random() < 0.4 else raw)
        try:
            read_trajectory_csv(path)
        except TrajectoryFormatError as exc:
            tally.reject(classify(str(exc), TRAJECTORY_REASONS), str(exc))
            return
        tally.accepted += 1
    return one


# -- MAVLink ----------------------------------------------------------------------------------

_FLOATS = (0.0, -0.0, 1.0, -1e30, 1e30, math.nan, math.inf, -math.inf, 3.4e38)


def mavlink_packets(rng: random.Random) -> list[bytes]:
    """A few seconds of one drone's telemetry; some fields hostile (NaN, huge) with good CRCs."""
    mav = mavlink2.MAVLink(None, srcSystem=rng.choice((1, 1, 1, 2)), srcComponent=1)
    hostile = rng.random() < 0.3

    def f(value: float) -> float:
        return rng.choice(_FLOATS) if hostile and rng.random() < 0.2 else value

    out, boot_ms, unix_us = [], rng.randint(0, 10**6), 1_767_225_600_000_000
    for k in range(rng.randint(1, 30)):
        boot_ms += rng.choice((100, 100, 100, 0, -50, 10**7 if hostile else 100))
        boot_ms = max(0, min(boot_ms, 2**32 - 1))
        kind = rng.randrange(5)
        if kind == 0:
            msg = mavlink2.MAVLink_system_time_message(unix_us + boot_ms * 1000, boot_ms)
        elif kind == 1:
            msg = mavlink2.MAVLink_attitude_message(boot_ms, f(0.0), f(0.0), f(0.3), f(0.0),
                                                    f(0.0), f(0.01))
        elif kind == 2:
            msg = mavlink2.MAVLink_local_position_ned_message(boot_ms, f(10.0), f(100.0),
                                                              f(-110.0), f(1.0), f(0.0), f(0.0))
        elif kind == 3:
            msg = mavlink2.MAVLink_global_position_int_message(
                boot_ms, rng.choice((351856000, 2**31 - 1, -2**31)), 333823000, 270000,
                rng.choice((110000, -5, 2**31 - 1)), 0, 0, 0, rng.choice((9000, 65535, 36000)))
        else:
            msg = mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3)
        out.append(bytes(msg.pack(mav)))
    return out


def mavlink_target(tmp: Path) -> Callable[[random.Random, Tally], None]:
    path = tmp / "flight.tlog"
    origin = (35.1856, 33.3823, 160.0)

    def one(rng: random.Random, tally: Tally) -> None:
        stamp = 1_767_225_600_000_000
        records = bytearray()
        for packet in mavlink_packets(rng):
            stamp += rng.choice((100_000, 100_000, 0, -1, 2**40))
            records += struct.pack(">Q", stamp % 2**64) + packet
        data = mutate_bytes(rng, bytes(records)) if rng.random() < 0.7 else bytes(records)
        path.write_bytes(data)
        source = rng.choice(("auto", "local", "global"))
        with TelemetryReader(str(path), origin, params=ReaderParams(position_source=source)) as r:
            for _ in range(100):
                if not r.poll() and r.samples is not None and _at_end(r):
                    break
            r.pose_at(rng.uniform(1.7e9, 1.8e9))
        _count_stream(tally, r)
    return one


def _at_end(reader: TelemetryReader) -> bool:
    return getattr(reader._source, "_eof", True)  # a .tlog read through


def _count_stream(tally: Tally, reader: TelemetryReader) -> None:
    tally.accepted += len(reader.samples)
    if reader.bad_packets:
        tally.counted("bad packets", reader.bad_packets)
    if reader.rejected_samples:
        tally.counted("rejected poses", reader.rejected_samples)


def mavlink_udp_target(tmp: Path) -> Callable[[random.Random, Tally], None]:
    reader = TelemetryReader("udpin:127.0.0.1:0", (35.1856, 33.3823, 160.0))
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    address = ("127.0.0.1", reader.local_port)

    def one(rng: random.Random, tally: Tally) -> None:
        before = (len(reader.samples), reader.bad_packets, reader.rejected_samples)
        for packet in mavlink_packets(rng):
            if rng.random() < 0.5:
                packet = mutate_bytes(rng, packet)
            if packet:
                sender.sendto(packet, address)
        for _ in range(50):
            if not reader.poll(timeout_s=0.001):
                break
        tally.accepted += max(0, len(reader.samples) - before[0])  # history is bounded
        if reader.bad_packets > before[1]:
            tally.counted("bad datagrams", reader.bad_packets - before[1])
        if reader.rejected_samples > before[2]:
            tally.counted("rejected poses", reader.rejected_samples - before[2])
    return one
