"""What the MAVLink 2 signature check costs the agent's telemetry reader.

    .venv/bin/python -m bench.telemetry_signing [--duration 600] [--repeats 3]

The simulator's emitter writes ``--duration`` s of one drone's stream (ArduPilot's usual rates:
27 packets per second) as a .tlog, unsigned and signed; the reader reads each through, without
a key and with one (SHA-256 per packet, pymavlink's pure-Python check). Best of ``--repeats``,
microseconds per packet, and what that is of the stream's real time on one core.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from agent.telemetry import ReaderParams, TelemetryReader
from bench.markdown import markdown_table
from handover.camera import Pose
from sim_fleet.drones.telemetry import MavlinkEmitter

ORIGIN = (35.1856, 33.3823, 160.0)
EPOCH_UNIX_S = 1_767_225_600.0
KEY = bytes(range(32))


def write(path: Path, duration_s: float, key: bytes | None) -> int:
    times = np.arange(0.0, duration_s + 1e-9, 0.1)
    poses = [Pose(100.0 + 0.1 * t, 0.0, 110.0, 0.2) for t in times]
    emitter = MavlinkEmitter(1, ORIGIN, epoch_unix_s=EPOCH_UNIX_S, rng=np.random.default_rng(0),
                             signing_key=key)
    return emitter.write_tlog(path, times, poses)


def read_us_per_packet(path: Path, packets: int, key: bytes | None, repeats: int) -> float:
    best = float("inf")
    params = ReaderParams(history_len=1_000_000)
    for _ in range(repeats):
        t0 = time.perf_counter()
        with TelemetryReader(str(path), ORIGIN, params=params, signing_key=key) as reader:
            while reader.poll():
                pass
            assert reader.samples and reader.unsigned_packets == reader.bad_signatures == 0
        best = min(best, time.perf_counter() - t0)
    return 1e6 * best / packets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=600.0, help="stream length, s")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, written, read in (("unsigned, no key", None, None),
                                     ("signed, no key", KEY, None),
                                     ("signed, checked", KEY, KEY)):
            path = Path(tmp) / f"{label.replace(', ', '-')}.tlog"
            packets = write(path, args.duration, written)
            us = read_us_per_packet(path, packets, read, args.repeats)
            share = us * 1e-6 * packets / args.duration
            rows.append([label, f"{us:.1f}", f"{100 * share:.3f} %"])
    print(markdown_table([["stream, reader", "µs per packet", "of one core"], *rows],
                         label_column=True))


if __name__ == "__main__":
    main()
